"""The risk study's runs: the members (:class:`RunSpec`, the screen's :data:`CANDIDATES` and
training distributions), their configs, and bringing every run folder to the budget
(:func:`train_runs`: train the missing, resume the partial, skip the finished runs).

A run folder is a plain ``riskloco train`` run (``config.json``, ``metrics.csv``,
``checkpoints/last.pt``) named by :attr:`RunSpec.name`; the folder layout and the shared
warm-up are described in :mod:`riskloco.studies.risk`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import pandas as pd

from riskloco.domains import check_count
from riskloco.envs.tasks import task_of, train_dist_names
from riskloco.progress import Progress

__all__ = [
    "CANDIDATES",
    "Candidate",
    "RECORD_FILES",
    "RunSpec",
    "TRAIN_DISTS",
    "checkpoint_of",
    "copy_records",
    "parse_candidate",
    "run_specs",
    "run_state",
    "spec_config",
    "train_env",
    "train_runs",
]


@dataclass(frozen=True)
class Candidate:
    """A named training setting of the screen: the algorithm and what it overrides of the
    base config's ``risk`` and ``risk.lagrangian`` blocks (docs/risk.md 'Screen')."""

    algo: str
    risk: tuple[tuple[str, Any], ...] = ()
    lagrangian: tuple[tuple[str, Any], ...] = ()
    doc: str = ""


#: the screen's candidates (``--candidates``); 'paper' is the default of --algo cvar-ppo
CANDIDATES: dict[str, Candidate] = {
    "paper": Candidate("cvar-ppo", doc="the paper's estimator and beta (cvar-ppo's default)"),
    "piece-adv": Candidate(
        "cvar-ppo",
        (("estimator", "piece_advantage"),),
        doc="shortfall of the piece's advantage D~ - V_old(s_start), folded into A",
    ),
    "step-baseline": Candidate(
        "cvar-ppo",
        (("estimator", "step_baseline"),),
        doc="piece-adv with the per-step expected-shortfall baseline",
    ),
    "step-baseline-fixed": Candidate(
        "cvar-ppo",
        (("estimator", "step_baseline"),),
        (("beta_mode", "fixed"), ("target_margin", 0.5), ("lam_max", 1.0)),
        doc="step-baseline with a fixed target (the tail's gap 0.5 std smaller than where it "
        "started) and lam_max 1 as a cap, not the strength",
    ),
    "dppo": Candidate("dppo", doc="DPPO: quantile critic, the CVaR_alpha of it as the value"),
}
#: the training distributions (``--train-dists``), those of the tasks: 'nominal' is the
#: paper's randomisation
TRAIN_DISTS: tuple[str, ...] = train_dist_names()


def train_env(env_cfg: Any, dist: str) -> Any:
    """The env config of training distribution ``dist`` of ``env_cfg``'s task
    (:meth:`riskloco.envs.tasks.Task.train_config`; 'nominal' is ``env_cfg`` itself).
    Raises ValueError for other envs or dists."""
    if dist not in TRAIN_DISTS:
        raise ValueError(f"unknown training distribution {dist!r}; valid: {', '.join(TRAIN_DISTS)}")
    task = task_of(env_cfg)
    if dist == "nominal":
        return env_cfg
    if task is None or dist not in task.train_dists:
        raise ValueError(f"no training perturbations for {getattr(env_cfg, 'id', env_cfg)!r}")
    return task.train_config(env_cfg, dist)


def parse_candidate(token: str) -> tuple[str, str | None]:
    """``"NAME"`` or ``"NAME@DIST"`` -> (name, dist or None); ValueError naming the valid ones."""
    name, _, dist = str(token).partition("@")
    if name not in CANDIDATES:
        raise ValueError(
            f"--candidates {token!r}: unknown candidate {name!r}; valid: {', '.join(CANDIDATES)}"
        )
    if dist and dist not in TRAIN_DISTS:
        raise ValueError(
            f"--candidates {token!r}: unknown training distribution {dist!r}; valid: "
            f"{', '.join(TRAIN_DISTS)}"
        )
    return name, dist or None


@dataclass(frozen=True)
class RunSpec:
    """One run of the study: algorithm, risk level (1.0 for PPO) and seed; the screen's
    candidate (:data:`CANDIDATES`), training distribution and lam_max (None: the base's)."""

    algo: str
    alpha: float
    seed: int
    candidate: str = "paper"
    dist: str = "nominal"
    lam_max: float | None = None

    @property
    def name(self) -> str:
        d = "" if self.dist == "nominal" else f"_{self.dist}"
        if self.algo == "ppo":
            return f"ppo{d}_s{self.seed}"
        prefix = self.algo if self.candidate == "paper" else self.candidate
        lam = "" if self.lam_max is None else f"_lam{self.lam_max:g}"
        return f"{prefix}_a{self.alpha:g}{lam}{d}_s{self.seed}"

    @property
    def family(self) -> str:
        """What the member is apart from alpha: '' for the default grid, else the candidate,
        lam_max and training distribution ('step-baseline [perturbed]')."""
        parts = [] if self.candidate == "paper" or self.algo == "ppo" else [self.candidate]
        if self.lam_max is not None and self.algo != "ppo":
            parts.append(f"lam_max={self.lam_max:g}")
        if self.dist != "nominal":
            parts.append(f"[{self.dist}]")
        return " ".join(parts)

    @property
    def label(self) -> str:
        head = "PPO" if self.algo == "ppo" else f"alpha={self.alpha:g}"
        return f"{head} {self.family}" if self.family else head


def run_specs(
    alphas: Sequence[float],
    seeds: int,
    candidates: Sequence[str] = ("paper",),
    train_dists: Sequence[str] = ("nominal",),
    lam_maxes: Sequence[float] = (),
) -> list[RunSpec]:
    """PPO and each candidate at each alpha (and lam_max), seeds ``0 .. seeds-1``, on each
    training distribution; PPO first per seed and distribution (its warm-up is shared). A
    candidate ``NAME@DIST`` is trained on DIST only (which must be in ``train_dists``).

    Raises:
        ValueError: an alpha outside (0, 1), repeated alphas, ``seeds < 1``, an unknown or
        repeated candidate or distribution, a lam_max <= 0.
    """
    check_count("--seeds", seeds)
    if not alphas:
        raise ValueError("--alphas needs at least one CVaR level in (0, 1)")
    for a in alphas:
        if not (isinstance(a, int | float) and 0.0 < float(a) < 1.0):
            raise ValueError(f"--alphas {a!r}: each CVaR level must lie in (0, 1)")
    if len(set(map(float, alphas))) != len(alphas):
        raise ValueError(f"--alphas has repeated levels: {tuple(alphas)}")
    if not train_dists:
        raise ValueError(f"--train-dists needs at least one of {', '.join(TRAIN_DISTS)}")
    for d in train_dists:
        if d not in TRAIN_DISTS:
            raise ValueError(
                f"--train-dists {d!r}: unknown training distribution; valid: "
                f"{', '.join(TRAIN_DISTS)}"
            )
    if len(set(train_dists)) != len(train_dists):
        raise ValueError(f"--train-dists has repeats: {tuple(train_dists)}")
    if not candidates:
        raise ValueError(f"--candidates needs at least one of {', '.join(CANDIDATES)}")
    parsed = [parse_candidate(c) for c in candidates]
    if len({n for n, _ in parsed}) != len(parsed):
        raise ValueError(f"--candidates has repeats: {tuple(candidates)}")
    for (_, only), tok in zip(parsed, candidates):
        if only is not None and only not in train_dists:
            raise ValueError(f"--candidates {tok!r}: {only!r} is not in --train-dists")
    for lm in lam_maxes:
        if not (isinstance(lm, int | float) and float(lm) > 0.0):
            raise ValueError(f"--lam-maxes {lm!r}: each lam_max must be > 0")
    lams: list[float | None] = [float(x) for x in dict.fromkeys(lam_maxes)] or [None]
    out = []
    for s in range(seeds):
        for dist in train_dists:
            out.append(RunSpec("ppo", 1.0, s, dist=dist))
            for name, only in parsed:
                if only is not None and only != dist:
                    continue
                algo = CANDIDATES[name].algo
                for a in sorted(map(float, alphas)):
                    for lm in lams if algo != "dppo" else [None]:
                        out.append(RunSpec(algo, a, s, candidate=name, dist=dist, lam_max=lm))
    return out


def spec_config(base: Any, spec: RunSpec) -> Any:
    """``base`` with the spec's algorithm, seed, alpha, candidate settings, lam_max and
    training distribution (runner block untouched)."""
    cand = CANDIDATES[spec.candidate]
    risk = base.risk
    if spec.algo != "ppo":
        lag = replace(risk.lagrangian, **dict(cand.lagrangian))
        if spec.lam_max is not None:
            lag = replace(lag, lam_max=float(spec.lam_max))
        risk = replace(risk, alpha=spec.alpha, lagrangian=lag, **dict(cand.risk))
    return replace(
        base, algo=spec.algo, seed=spec.seed, risk=risk, env=train_env(base.env, spec.dist)
    )


def _spec_mismatch(cfg: Any, spec: RunSpec) -> str | None:
    """What of the candidate, lam_max and training distribution a run's config contradicts
    (None: nothing). The training distribution is read from the perturbations a Go2 run
    trained with (other envs: from the folder name only)."""
    from riskloco.envs.config import PerturbationConfig, VelocityEnvConfig

    if spec.algo == "cvar-ppo":
        cand = CANDIDATES[spec.candidate]
        for k, v in {"estimator": "paper", **dict(cand.risk)}.items():
            if getattr(cfg.risk, k, None) != v:
                return f"risk.{k}={getattr(cfg.risk, k, None)!r}"
        want = {"beta_mode": "var_ema", **dict(cand.lagrangian)}
        if spec.lam_max is not None:
            want["lam_max"] = float(spec.lam_max)
        for k, v in want.items():
            got = getattr(cfg.risk.lagrangian, k, None)
            same = math.isclose(got, v) if isinstance(v, float) and got is not None else got == v
            if not same:
                return f"risk.lagrangian.{k}={got!r}"
    if isinstance(cfg.env, VelocityEnvConfig):
        bare = replace(cfg.env, perturbations=PerturbationConfig())
        want_env = train_env(bare, spec.dist or "nominal")
        if cfg.env.perturbations != want_env.perturbations:
            return f"the training perturbations are not those of {spec.dist or 'nominal'!r}"
    return None


def checkpoint_of(run_dir: Path) -> Path:
    return run_dir / "checkpoints" / "last.pt"


def run_state(
    run_dir: Path, spec: RunSpec, steps: int, expect_hash: str | None = None
) -> tuple[str, int]:
    """``("finished" | "partial" | "missing", env_steps)`` of a run folder.

    Finished: a ``DONE`` file, or ``last.pt`` at ``steps`` env steps or more (within one
    batch). A folder whose config is another algorithm, alpha or seed than its name says is
    refused (``ValueError`` naming it): its results would be filed under the wrong member.
    With ``expect_hash`` (the screen) a run whose :func:`~riskloco.rl.config.config_hash`
    differs from it is refused too: every member must be the study's config.
    """
    from riskloco.rl.checkpoint import load_checkpoint
    from riskloco.rl.config import config_from_dict, config_hash

    ck = checkpoint_of(run_dir)
    if not ck.is_file():
        if (run_dir / "DONE").is_file():
            raise ValueError(f"{run_dir} has a DONE marker but no checkpoints/last.pt")
        return "missing", 0
    ckpt = load_checkpoint(ck)
    cfg = config_from_dict(ckpt["config"])
    if (
        cfg.algo != spec.algo
        or cfg.seed != spec.seed
        or (spec.algo != "ppo" and not math.isclose(cfg.risk.alpha, spec.alpha))
    ):
        raise ValueError(
            f"{run_dir}: its checkpoint is {cfg.algo} alpha={cfg.alpha:g} seed {cfg.seed}, "
            f"but the folder name says {spec.algo} alpha={spec.alpha:g} seed {spec.seed}"
        )
    bad = _spec_mismatch(cfg, spec)
    if bad is not None:
        raise ValueError(
            f"{run_dir}: its checkpoint was trained with {bad}, which is not member "
            f"{spec.label!r} of the study"
        )
    if expect_hash is not None and config_hash(cfg) != expect_hash:
        raise ValueError(
            f"{run_dir}: its checkpoint's config (hash {config_hash(cfg)}) is not the study's "
            f"config for {spec.label!r} ({expect_hash}): another base config trained it; move "
            "the folder away or run the study with that config"
        )
    env_steps = int(ckpt.get("env_steps", 0))
    batch = max(1, int(cfg.batch_size))
    if (run_dir / "DONE").is_file() or env_steps + batch > steps:
        return "finished", env_steps
    return "partial", env_steps


def _train_config(base: Any, spec: RunSpec, runs_dir: Path, steps: int, progress: bool) -> Any:
    return replace(
        spec_config(base, spec),
        total_steps=int(steps),
        runner=replace(
            base.runner, log_dir=str(runs_dir), run_name=spec.name, resume=None, progress=progress
        ),
    )


def _resume_config(run_dir: Path, steps: int, progress: bool) -> Any:
    """The run's own config (from its last.pt), continued up to ``steps`` (its folder's
    ``last.pt`` holds that config, so :func:`riskloco.sweep.run_trial` resumes it)."""
    from riskloco.rl.checkpoint import load_checkpoint
    from riskloco.rl.config import config_from_dict

    ck = checkpoint_of(run_dir)
    saved = config_from_dict(load_checkpoint(ck)["config"])
    return replace(
        saved,
        total_steps=int(steps),
        runner=replace(
            saved.runner,
            log_dir=str(run_dir.parent),
            run_name=run_dir.name,
            resume=None,
            progress=progress,
        ),
    )


def train_runs(
    specs: Sequence[RunSpec],
    runs_dir: Path,
    steps: int,
    base: Any,
    *,
    train: bool = True,
    progress: bool = True,
    strict: bool = False,
    records: Path | None = None,
    skip_unfinished: bool = False,
) -> pd.DataFrame:
    """Bring every run to ``steps`` env steps (``strict``: a run found trained with another
    config than the study's is refused, :func:`run_state`): train the missing ones from ``base`` (its
    algorithm, alpha, seed, budget and run folder replaced), resume the partial ones with
    their own config, skip the finished ones, all with :func:`riskloco.sweep.run_trial` (its
    DONE marker records the config hash); a missing CVaR-PPO run starts from its seed's PPO
    run at the end of the warm-up when that run is in ``specs`` and saved a checkpoint there.
    Returns one row per run: ``run``, ``member``, ``algo``, ``alpha``, ``seed``, ``before``
    (state found), ``env_steps`` (at the end), and beyond the default grid ``family``
    (:attr:`RunSpec.family`) and ``train_dist``. With ``records``, every finished run's
    small records go to ``records/<run>/`` as soon as it is finished (:func:`copy_records`).

    With ``train=False`` and ``skip_unfinished`` the runs not finished are left out of the
    table instead.

    Raises:
        ValueError: a run folder for another member; with ``train=False``, runs not finished
        (unless ``skip_unfinished``).
    """
    from riskloco.rl.config import config_hash

    def expect(s: RunSpec) -> str | None:
        return config_hash(_train_config(base, s, runs_dir, steps, False)) if strict else None

    found = [(s, *run_state(runs_dir / s.name, s, steps, expect(s))) for s in specs]
    # each seed's PPO run on each training distribution, the source of the shared warm-up of
    # the CVaR-PPO runs trained on the same distribution (riskloco.sweep)
    ppo_cfg = {
        (s.seed, s.dist): _train_config(base, s, runs_dir, steps, progress)
        for s in specs
        if s.algo == "ppo"
    }
    found, todo = _to_train(found, train, skip_unfinished, runs_dir)
    rows = []
    bar = Progress(len(todo) or 1, "risk study: training", enabled=progress and bool(todo))
    for spec, state, env_steps in found:
        if state != "finished":
            env_steps = _train_one(spec, state, env_steps, runs_dir, steps, base, progress,
                                   ppo_cfg.get((spec.seed, spec.dist)), bar)  # fmt: skip
        if records is not None:
            copy_records(runs_dir / spec.name, records / spec.name)
        rows.append(_run_row(spec, state, env_steps))
    df = pd.DataFrame(rows)
    if df.empty:
        return df
    if not (df["family"] != "").any():  # the default grid: the table of before the screen
        df = df.drop(columns=["family", "train_dist"])
    return df


def _run_row(spec: RunSpec, state: str, env_steps: int) -> dict[str, Any]:
    """One row of :func:`train_runs`' table."""
    return {
        "run": spec.name,
        "member": spec.label,
        "algo": spec.algo,
        "alpha": spec.alpha,
        "seed": spec.seed,
        "before": state,
        "env_steps": env_steps,
        "family": spec.family,
        "train_dist": spec.dist,
    }


def _to_train(
    found: list, train: bool, skip_unfinished: bool, runs_dir: Path
) -> tuple[list, list[tuple[RunSpec, str]]]:
    """(the runs to report, the runs to train) from :func:`run_state`'s ``found`` rows:
    without ``train`` none is trained, and a run not finished is an error, or left out
    with ``skip_unfinished``."""
    todo = [(s, st) for s, st, _ in found if st != "finished"]
    if todo and not train and skip_unfinished:
        return [f for f in found if f[1] == "finished"], []
    if todo and not train:
        raise ValueError(
            "runs not finished (and --no-train): "
            + ", ".join(f"{s.name} ({st})" for s, st in todo)
            + f"; train them into {runs_dir}, drop --no-train, or leave them out with "
            "--unfinished skip"
        )
    return found, todo


#: the files of a finished run that are small enough to commit (checkpoints stay out)
RECORD_FILES = ("config.json", "metrics.csv", "DONE", "WARM_START")


def copy_records(run_dir: Path, dst: Path) -> list[Path]:
    """Copy a finished run's :data:`RECORD_FILES` (those it has) to ``dst``, each atomically;
    returns the files written. A run without a DONE marker is not finished: nothing is
    copied."""
    from riskloco.io import atomic_write_bytes

    if not (run_dir / "DONE").is_file():
        return []
    return [
        atomic_write_bytes(dst / name, (run_dir / name).read_bytes())
        for name in RECORD_FILES
        if (run_dir / name).is_file()
    ]


def _train_one(
    spec: RunSpec,
    state: str,
    env_steps: int,
    runs_dir: Path,
    steps: int,
    base: Any,
    progress: bool,
    ppo_cfg: Any | None,
    bar: Progress,
) -> int:
    """Train a missing run (from the shared warm-up of its seed's PPO run ``ppo_cfg`` where
    there is one) or resume a partial one; returns its env steps at the end."""
    from riskloco.sweep import run_trial, warmup_source

    run_dir = runs_dir / spec.name
    bar.finished(
        f"{'resuming' if state == 'partial' else 'training'} {spec.name} "
        f"({env_steps:,} -> {steps:,} env steps)"
    )
    if state == "partial":  # continued with its own config (run_trial resumes it)
        cfg = _resume_config(run_dir, steps, progress)
        warm = None
    else:
        cfg = _train_config(base, spec, runs_dir, steps, progress)
        src = warmup_source(cfg, ppo_cfg)
        warm = None if src is None else str(src)
    res = run_trial(cfg, warm_from=warm)  # writes the sweep's DONE marker
    _, env_steps = run_state(run_dir, spec, steps)
    how = (
        f" (warm-up from {Path(res['warm_start']).parent.parent.name})"
        if warm and res["warm_start"]
        else ""
    )
    bar.advance(1, f"{spec.name} done{how}")
    return env_steps
