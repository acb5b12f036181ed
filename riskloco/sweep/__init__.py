"""Sweeps over algorithm x alpha x seed: one trial runner (:func:`run_trial`) served by a local
backend (in this process, one trial after another) or by Ray (each trial a task with
``cpus_per_trial`` CPUs, on this machine or on a cluster by address).

A trial is *finished* only when its run folder holds a ``DONE`` marker whose config hash
(:func:`riskloco.rl.config.config_hash`: every setting that shapes the result apart from its
length) equals the one asked for now and whose recorded env steps reach the ``total_steps``
asked for now. So a sweep run again after a crash, with more seeds or with more steps skips
exactly the trials that are done; a trial interrupted before its end resumes from its
``last.pt`` when the config matches. A trial that raises is retried (``max_retries``) and
reported in ``sweep.json`` while the others go on; a trial whose DONE marker matches is always
recorded as finished, whatever a try of it raised. On Ray a trial whose node is lost (the
machine gone, every process of it killed) is retried on another node (``max_retries`` counts
such failures too) and resumes from the ``last.pt`` it saved, so it ends once, with every
iteration recorded once and the same result as a local sweep
(``tests/sweep/test_cluster.py``: two ``ray start`` nodes, one killed mid-trial).

One sweep per folder: the sweep holds the folder's lock (:func:`riskloco.io.output_lock`) while
it runs, so a second sweep on the same root is refused at once instead of racing the first. A
trial folder whose records cannot be continued (no checkpoint, a damaged one, or another
config's) is never trained over: it is moved aside to ``<root>/abandoned/<name>-<time>/`` (its
history kept) and the trial starts in a fresh folder.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from datetime import datetime
from pathlib import Path
from typing import Any, Literal

from riskloco.io import (
    OutputLocked,
    atomic_write_json,
    atomic_write_text,
    check_output_dir,
    output_lock,
)
from riskloco.progress import Progress
from riskloco.rl.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from riskloco.rl.config import (
    ALGORITHMS,
    TrainConfig,
    config_from_dict,
    config_hash,
    config_to_dict,
    policy_alpha,
    warmup_iters,
)
from riskloco.rl.risk import check_alpha
from riskloco.rl.runner import RunFolderLocked, run_folder_lock, train
from riskloco.rl.runs import records

__all__ = [
    "Trial",
    "make_grid",
    "trial_config",
    "done_marker",
    "read_marker",
    "is_finished",
    "run_trial",
    "run_sweep",
    "warm_start",
    "warmup_source",
    "set_aside",
    "ABANDONED",
]

#: where a sweep keeps trial folders it could not continue (their history is never deleted)
ABANDONED = "abandoned"

MARKER = "DONE"


@dataclass(frozen=True)
class Trial:
    """One training run of a sweep."""

    algo: str
    alpha: float
    seed: int

    @property
    def name(self) -> str:
        """Run folder name: ``{algo}_a{alpha}_s{seed}`` (alpha 1 for PPO)."""
        return f"{self.algo}_a{policy_alpha(self.algo, self.alpha):g}_s{self.seed}"


def make_grid(algos: Sequence[str], alphas: Sequence[float], seeds: Sequence[int]) -> list[Trial]:
    """Every (algorithm, alpha, seed); PPO is risk neutral, so it gets one trial per seed
    whatever the alphas."""
    out: list[Trial] = []
    if not algos:
        raise ValueError("no algorithm given; valid: " + ", ".join(ALGORITHMS))
    for algo in algos:
        if algo not in ALGORITHMS:
            raise ValueError(f"unknown algorithm {algo!r}; valid: {', '.join(ALGORITHMS)}")
        for a in sorted({policy_alpha(algo, x) for x in alphas}):  # PPO: one alpha, 1
            check_alpha(a)
            for s in seeds:
                if int(s) < 0:
                    raise ValueError(f"seeds must be >= 0, got {s}")
                out.append(Trial(algo, float(a), int(s)))
    return out


def trial_config(base: TrainConfig, trial: Trial, root: str | Path) -> TrainConfig:
    """The TrainConfig of one trial: ``base`` with the trial's algo, alpha and seed, writing
    into ``root/trial.name`` (no progress bar: trials report through the sweep)."""
    return replace(
        base,
        algo=trial.algo,
        seed=trial.seed,
        risk=replace(base.risk, alpha=trial.alpha),
        runner=replace(
            base.runner, log_dir=str(root), run_name=trial.name, progress=False, resume=None
        ),
    )


def done_marker(run_dir: str | Path) -> Path:
    return Path(run_dir) / MARKER


def read_marker(run_dir: str | Path) -> dict | None:
    """The run folder's DONE marker as written by :func:`run_trial` (``config_hash``,
    ``env_steps``, ``total_steps``, ...), or None when it is missing or not such a marker."""
    try:
        m = json.loads(done_marker(run_dir).read_text())
    except (OSError, ValueError):
        return None
    return m if isinstance(m, dict) and "config_hash" in m else None


def _marker_ok(run_dir: Path, cfg: TrainConfig) -> bool:
    m = read_marker(run_dir)
    return (
        m is not None
        and m.get("config_hash") == config_hash(cfg)
        and int(m.get("env_steps", -1)) >= cfg.total_steps
    )


def is_finished(root: str | Path, trial: Trial, base: TrainConfig) -> bool:
    """Whether ``trial`` of a sweep from ``base`` is done in ``root``: a DONE marker with the
    same config hash and at least the configured env steps."""
    cfg = trial_config(base, trial, root)
    return _marker_ok(Path(root) / trial.name, cfg)


def warmup_source(cfg: TrainConfig, ppo_cfg: TrainConfig | None) -> Path | None:
    """The PPO checkpoint a CVaR-PPO trial ``cfg`` can start from (module docstring), or None.

    ``ppo_cfg`` is the sweep's PPO trial of the same seed (None: the sweep has none). The
    source is ``ppo_cfg``'s ``ckpt_{W:06d}.pt`` when ``cfg`` is CVaR-PPO with a warm-up of W
    > 0 iterations, the two configs agree on everything but the algorithm and the risk block
    (same :func:`config_hash` as PPO) and the PPO run saves a checkpoint at iteration W inside
    both runs' lengths. The file need not exist yet (the PPO trial may still be to train).
    """
    if ppo_cfg is None or cfg.algo != "cvar-ppo" or ppo_cfg.algo != "ppo":
        return None
    w = warmup_iters(cfg)
    if w <= 0 or w % ppo_cfg.runner.save_interval != 0:
        return None
    if w > min(cfg.num_iterations, ppo_cfg.num_iterations):
        return None
    if config_hash(replace(cfg, algo="ppo")) != config_hash(ppo_cfg):
        return None
    run = Path(ppo_cfg.runner.log_dir) / str(ppo_cfg.runner.run_name)
    return run / "checkpoints" / f"ckpt_{w:06d}.pt"


def warm_start(ppo_checkpoint: str | Path, cfg: TrainConfig) -> Path:
    """Start the CVaR-PPO run ``cfg`` from a PPO run's checkpoint at the end of the warm-up;
    returns the new run's ``last.pt`` (resume it to train on).

    The new checkpoint is the PPO one (weights, optimiser, normalisers, RNG, env state,
    iteration, env steps) with ``cfg`` as its config and a fresh risk state, which is the
    state a CVaR-PPO run has when its warm-up ends. The PPO run's ``metrics.csv`` rows up to
    the warm-up (they are the new run's warm-up iterations) are copied in and a
    ``WARM_START`` file names the source. Raises ValueError when the checkpoint is not that
    PPO run's at iteration W, or the run folder already holds a checkpoint.
    """
    src = Path(ppo_checkpoint)
    ck = load_checkpoint(src)
    w = warmup_iters(cfg)
    if ck.get("algo") != "ppo":
        raise ValueError(f"{src}: expected a PPO checkpoint, got algo={ck.get('algo')!r}")
    if int(ck["iteration"]) != w:
        raise ValueError(f"{src}: iteration {ck['iteration']}, the warm-up ends at {w}")
    if config_hash(config_from_dict(ck["config"])) != config_hash(replace(cfg, algo="ppo")):
        raise ValueError(f"{src}: its PPO run differs from {cfg.runner.run_name} beyond the risk")
    run = Path(cfg.runner.log_dir) / str(cfg.runner.run_name)
    last = run / "checkpoints" / "last.pt"
    if last.exists():
        raise ValueError(f"{run} already holds a run ({last})")
    ck["algo"] = cfg.algo
    ck["config"] = config_to_dict(replace(cfg, runner=replace(cfg.runner, resume=None)))
    ck["algo_state"] = {}
    ck["name"] = run.name
    rs = ck.get("runner_state") or {}
    if "algo_runtime" in rs:
        rs["algo_runtime"] = {}
    (run / "checkpoints").mkdir(parents=True, exist_ok=True)
    metrics = src.parent.parent / "metrics.csv"
    if metrics.is_file():
        lines = metrics.read_text().splitlines(keepends=True)
        keep = [
            ln
            for ln in lines[1:]
            if ln.split(",", 1)[0].isdigit() and int(ln.split(",", 1)[0]) <= w
        ]
        atomic_write_text(run / "metrics.csv", "".join(lines[:1] + keep))
    atomic_write_text(
        run / "WARM_START",
        f"warm-started from {src.resolve()} (PPO, iteration {w}, {ck['env_steps']} env steps)\n",
    )
    save_checkpoint(last, ck)
    return last


def set_aside(run_dir: str | Path) -> Path:
    """Move a trial folder the sweep cannot continue to ``<root>/abandoned/<name>-<time>/``
    (a rename: nothing is copied or lost), holding its lock so no training is writing it.
    Returns the new place. Raises RunFolderLocked when a training holds the folder."""
    run_dir = Path(run_dir)
    stamp = datetime.now().strftime("%Y%m%d-%H%M%S-%f")
    dest = run_dir.parent / ABANDONED / f"{run_dir.name}-{stamp}"
    with run_folder_lock(run_dir):
        dest.parent.mkdir(parents=True, exist_ok=True)
        os.replace(run_dir, dest)
    return dest


def run_trial(
    cfg: TrainConfig | dict, fail_marker: str | None = None, warm_from: str | None = None
) -> dict[str, Any]:
    """Train one trial to its configured steps and write its DONE marker; the body every
    backend runs. Resumes from the run folder's ``last.pt`` when it holds the same config
    (a crashed or interrupted trial goes on where it stopped); otherwise, with ``warm_from``
    (a PPO checkpoint from :func:`warmup_source`) present, starts from it (:func:`warm_start`).
    Returns ``{"run_dir", "seconds", "env_steps", "resumed", "warm_start"}``.

    ``fail_marker`` (tests): fail once, leaving that file, then succeed on the retry.
    """
    if isinstance(cfg, dict):
        cfg = config_from_dict(cfg)
    cfg.validate()
    run_dir = Path(cfg.runner.log_dir) / str(cfg.runner.run_name)
    if fail_marker is not None:
        m = Path(fail_marker)
        if not m.exists():
            atomic_write_text(m, "failed once")
            raise RuntimeError(f"injected failure (marker {m})")
    last = run_dir / "checkpoints" / "last.pt"
    resumed = False
    started_from = None
    if last.is_file():
        try:
            ck = load_checkpoint(last)
            if config_hash(config_from_dict(ck["config"])) == config_hash(cfg):
                cfg = replace(cfg, runner=replace(cfg.runner, resume=str(last)))
                resumed = True
        except CheckpointError:
            pass  # a damaged last.pt: set aside below, the trial trains again from the start
    if not resumed and records(run_dir):
        set_aside(run_dir)  # another config's run, or one that saved nothing: kept, not reused
    if not resumed and not last.exists() and warm_from is not None and Path(warm_from).is_file():
        try:
            start = warm_start(warm_from, cfg)
        except (ValueError, CheckpointError):
            pass  # not that PPO run's warm-up checkpoint (e.g. retrained since): from scratch
        else:
            cfg = replace(cfg, runner=replace(cfg.runner, resume=str(start)))
            started_from = str(warm_from)
    elif resumed and (run_dir / "WARM_START").is_file():
        started_from = (run_dir / "WARM_START").read_text().strip()
    t0 = time.time()
    run_dir = Path(train(cfg))
    secs = time.time() - t0
    ck = load_checkpoint(run_dir / "checkpoints" / "last.pt")
    steps = int(ck["env_steps"])
    if steps < cfg.total_steps:
        raise RuntimeError(
            f"{run_dir.name} stopped at {steps:,} of {cfg.total_steps:,} env steps; not marked done"
        )
    atomic_write_json(
        done_marker(run_dir),
        {
            "config_hash": config_hash(cfg),
            "env_steps": steps,
            "total_steps": cfg.total_steps,
            "iterations": int(ck["iteration"]),
            "seconds": secs,
            "warm_start": started_from,
        },
    )
    return {
        "run_dir": str(run_dir),
        "seconds": secs,
        "env_steps": steps,
        "resumed": resumed,
        "warm_start": started_from,
    }


_ANSI = re.compile(r"\x1b\[[0-9;?]*[A-Za-z]")


def _plain_error(e: BaseException) -> str:
    """One clean line for sweep.json: no terminal colour codes, no Ray banner."""
    text = _ANSI.sub("", f"{type(e).__name__}: {e}")
    lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
    # Ray wraps the cause: keep its last line (the original exception) and the first
    last = lines[-1] if lines else type(e).__name__
    first = lines[0] if lines else ""
    return (last if first == last or "ray" not in first.lower() else f"{last} ({first})")[:2000]


def run_sweep(
    base_cfg: TrainConfig,
    trials: Sequence[Trial],
    root: str | Path,
    backend: Literal["local", "ray"] = "local",
    address: str | None = None,
    cpus_per_trial: float = 1.0,
    max_retries: int = 2,
    fail_once: Sequence[str] = (),
    log: Callable[[str], Any] = print,
    progress: bool = True,
    share_warmup: bool = True,
) -> dict[str, dict]:
    """Run ``trials`` (derived from ``base_cfg`` by :func:`trial_config`) on ``backend``;
    returns ``{trial name: status}`` and writes ``sweep.json`` (atomically) in ``root``.
    Progress lines with an ETA count env steps (finished trials count as done).

    Args:
        base_cfg: the config every trial starts from (validated once, up front).
        trials: from :func:`make_grid`.
        root: the sweep folder (one run folder per trial).
        backend: 'local' (in this process) or 'ray' (local Ray, or the cluster at address).
        address: Ray cluster address (implies backend='ray').
        cpus_per_trial: CPUs Ray reserves per trial.
        max_retries: retries of a failing trial.
        fail_once: trial names that fail on their first try (tests).
        log: where messages go.
        progress: print progress lines with an ETA.
        share_warmup: start CVaR-PPO trials from their seed's PPO trial at the end of the
            warm-up (module docstring); PPO trials are then trained first.
    """
    root = Path(root)
    check_output_dir(root, "sweep folder")
    if max_retries < 0:
        raise ValueError(f"max_retries must be >= 0, got {max_retries}")
    if address is not None:
        backend = "ray"
    if backend not in ("local", "ray"):
        raise ValueError(f"backend must be 'local' or 'ray', got {backend!r}")
    cfgs = {t.name: trial_config(base_cfg, t, root) for t in trials}
    for c in cfgs.values():
        c.validate()
    if not cpus_per_trial > 0:
        raise ValueError(f"cpus_per_trial must be > 0, got {cpus_per_trial}")
    with contextlib.ExitStack() as stack:
        try:  # one sweep per folder, for the whole sweep
            stack.enter_context(
                output_lock(
                    root, "sweep folder", label="riskloco sweep", hint="give another --root"
                )
            )
        except OutputLocked as e:
            raise RunFolderLocked(str(e)) from None
        return _run_sweep(
            cfgs,
            trials,
            root,
            backend,
            address,
            cpus_per_trial,
            max_retries,
            fail_once,
            log,
            progress,
            share_warmup,
        )


def _run_sweep(
    cfgs,
    trials,
    root,
    backend,
    address,
    cpus_per_trial,
    max_retries,
    fail_once,
    log,
    progress,
    share_warmup,
) -> dict[str, dict]:
    """The body of :func:`run_sweep` once the arguments are checked and the folder locked:
    skip the finished trials, plan the shared warm-up, train the rest on ``backend`` and
    write ``sweep.json``."""
    prog = Progress(sum(c.total_steps for c in cfgs.values()), "sweep", enabled=progress)
    status, todo = _skip_finished(cfgs, trials, root, prog, log)
    marker = {
        t.name: (str(root / f".fail_once_{t.name}") if t.name in fail_once else None) for t in todo
    }
    warm: dict[str, str | None] = {t.name: None for t in todo}
    if share_warmup:
        _plan_warmup(cfgs, trials, todo, warm, log)
    finish = _finisher(cfgs, root, status, prog, progress, log)
    if todo and backend == "local":
        _run_local(todo, cfgs, root, marker, warm, max_retries, finish, log)
    elif todo:
        # with a shared warm-up the PPO trials run first, then the rest (which start from them)
        first = [t for t in todo if t.algo == "ppo"] if any(warm.values()) else todo
        rest = [t for t in todo if t not in first]
        for part in (first, rest):
            if part:
                _run_ray(
                    part, cfgs, marker, warm, address, cpus_per_trial, max_retries, finish, log
                )
    atomic_write_json(root / "sweep.json", status)
    return status


def _skip_finished(cfgs, trials, root, prog, log) -> tuple[dict[str, dict], list[Trial]]:
    """``(status, todo)``: the trials whose DONE marker matches their config, recorded as
    skipped (counted as done in ``prog``, each logged), and the others in their order."""
    status: dict[str, dict] = {}
    todo: list[Trial] = []
    for t in trials:
        if _marker_ok(root / t.name, cfgs[t.name]):
            status[t.name] = {"status": "skipped (finished)"}
            prog.skip(cfgs[t.name].total_steps, f"skip {t.name}: finished earlier")
            log(f"skip {t.name}: finished earlier (DONE marker, same config)")
        else:
            todo.append(t)
    return status, todo


def _plan_warmup(cfgs, trials, todo, warm, log) -> None:
    """Fill ``warm`` (trial name -> the PPO checkpoint it starts from, :func:`warmup_source`,
    or None) for the trials in ``todo``, sort ``todo`` so the PPO trials come first (stable)
    and log how many trials start from a PPO trial."""
    ppo_cfg = {t.seed: cfgs[t.name] for t in trials if t.algo == "ppo"}
    for t in todo:
        src = warmup_source(cfgs[t.name], ppo_cfg.get(t.seed))
        warm[t.name] = None if src is None else str(src)
    todo.sort(key=lambda t: t.algo != "ppo")  # stable: the PPO trials first
    n = sum(v is not None for v in warm.values())
    if n:
        log(f"shared warm-up: {n} CVaR-PPO trial(s) start from their seed's PPO trial")


def _finisher(cfgs, root, status, prog, progress, log) -> Callable[..., None]:
    """``finish(trial, result, error, tries)``, which records a trial's end in ``status``
    (finished, or failed with its error), counts its steps in ``prog`` and reports it.
    A trial that raised but whose DONE marker matches is recorded as finished."""

    def finish(t: Trial, res: dict | None, err: BaseException | None, tries: int) -> None:
        if err is not None and _marker_ok(root / t.name, cfgs[t.name]):
            # its DONE marker matches (another writer finished it): finished, not failed
            m = read_marker(root / t.name) or {}
            res = {
                "run_dir": str(root / t.name),
                "seconds": float(m.get("seconds", 0.0)),
                "env_steps": int(m.get("env_steps", 0)),
                "resumed": False,
                "warm_start": m.get("warm_start"),
                "note": f"finished elsewhere; this try raised {_plain_error(err)}",
            }
            err = None
        if err is None:
            status[t.name] = {"status": "finished", **res}
            if tries > 1:
                status[t.name]["retried"] = True
            prog.done += cfgs[t.name].total_steps
            msg = f"finished {t.name} in {res['seconds']:.0f}s"
            prog.finished(msg) if progress else log(msg)
        else:
            status[t.name] = {"status": "failed", "tries": tries, "error": _plain_error(err)}
            prog.done += cfgs[t.name].total_steps
            msg = f"FAILED {t.name}: {status[t.name]['error']}"
            prog.finished(msg) if progress else log(msg)

    return finish


def _run_local(todo, cfgs, root, marker, warm, max_retries, finish, log) -> None:
    """Train the trials of ``todo`` one after another in this process, each tried up to
    ``max_retries + 1`` times; every trial ends in ``finish``. A trial whose DONE marker
    matches after a failed try, or whose folder another training holds, is not retried."""
    for t in todo:
        log(f"training {t.name} ({cfgs[t.name].total_steps:,} env steps)")
        for attempt in range(1, max_retries + 2):
            try:
                res = run_trial(cfgs[t.name], marker[t.name], warm[t.name])
                if warm[t.name] and not res["warm_start"]:
                    log(f"{t.name}: no PPO checkpoint at {warm[t.name]}; trained in full")
            except (KeyboardInterrupt, SystemExit):
                raise
            except Exception as e:  # noqa: BLE001 - reported, retried, the others go on
                if _marker_ok(root / t.name, cfgs[t.name]) or isinstance(e, RunFolderLocked):
                    finish(t, None, e, attempt)  # done elsewhere, or another writer has it
                    break
                if attempt <= max_retries:
                    log(f"retry {t.name} after: {_plain_error(e)}")
                    continue
                finish(t, None, e, attempt)
            else:
                finish(t, res, None, attempt)
            break


def _run_ray(todo, cfgs, marker, warm, address, cpus_per_trial, max_retries, finish, log) -> None:
    import ray

    started_here = not ray.is_initialized()
    if started_here:
        ray.init(
            address=address, include_dashboard=False, log_to_driver=False, configure_logging=False
        )
    try:
        remote = ray.remote(
            num_cpus=cpus_per_trial, max_retries=max_retries, retry_exceptions=True
        )(run_trial)
        refs = {}
        for t in todo:
            refs[remote.remote(config_to_dict(cfgs[t.name]), marker[t.name], warm[t.name])] = t
            log(f"submitted {t.name}")
        pending = list(refs)
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            t = refs[done[0]]
            tried_once = marker[t.name] is not None and Path(marker[t.name]).exists()
            try:
                res = ray.get(done[0])
            except Exception as e:  # noqa: BLE001 - reported, the others go on
                finish(t, None, e, max_retries + 1)
            else:
                finish(t, res, None, 2 if tried_once else 1)
    finally:
        if started_here:
            ray.shutdown()
