"""Sweeps over algorithm x alpha x seed with Ray: local by default, a cluster by address.

Each trial is one training run (its own process, ``cpus_per_trial`` CPUs). A trial whose run
folder already holds a ``DONE`` marker (written after training returned) is skipped, so a sweep can be run again after a crash or
with more seeds; a trial that raises is retried (``max_retries``) and reported while the
others go on.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any


@dataclass(frozen=True)
class Trial:
    algo: str
    alpha: float
    seed: int

    @property
    def name(self) -> str:
        a = "1" if self.algo == "ppo" else f"{self.alpha:g}"
        return f"{self.algo}_a{a}_s{self.seed}"


def make_grid(algos: Sequence[str], alphas: Sequence[float], seeds: Sequence[int]) -> list[Trial]:
    """PPO is risk neutral: it gets one trial per seed whatever the alphas."""
    from riskloco.rl.config import ALGORITHMS

    out: list[Trial] = []
    for algo in algos:
        if algo not in ALGORITHMS:
            raise ValueError(f"unknown algorithm {algo!r}; valid: {', '.join(ALGORITHMS)}")
        for a in [1.0] if algo == "ppo" else alphas:
            if not 0.0 < a <= 1.0:
                raise ValueError(f"alpha must be in (0, 1], got {a}")
            for s in seeds:
                out.append(Trial(algo, float(a), int(s)))
    return out


def trial_config(base, trial: Trial, root: str | Path):
    """The TrainConfig of one trial: the base config with algo, alpha, seed and run folder."""
    return replace(
        base,
        algo=trial.algo,
        seed=trial.seed,
        risk=replace(base.risk, alpha=trial.alpha if trial.algo != "ppo" else base.risk.alpha),
        runner=replace(base.runner, log_dir=str(root), run_name=trial.name, progress=False),
    )


def is_finished(root: str | Path, trial: Trial) -> bool:
    return (Path(root) / trial.name / "DONE").is_file()


def _run_trial(cfg_dict: dict, fail_marker: str | None = None) -> dict:
    """Body of one trial (runs inside a Ray worker or in-process)."""
    from riskloco.rl.config import config_from_dict
    from riskloco.rl.runner import train

    if fail_marker is not None:  # test hook: fail once, succeed on retry
        m = Path(fail_marker)
        if not m.exists():
            m.write_text("failed once")
            raise RuntimeError(f"injected failure (marker {m})")
    cfg = config_from_dict(cfg_dict)
    t0 = time.time()
    run_dir = train(cfg)
    from riskloco.studies.common import atomic_write_text

    secs = time.time() - t0
    atomic_write_text(Path(run_dir) / "DONE", json.dumps({"seconds": secs}))
    return {"run_dir": str(run_dir), "seconds": secs}


def run_sweep(
    base_cfg,
    trials: Sequence[Trial],
    root: str | Path,
    address: str | None = None,
    cpus_per_trial: float = 1.0,
    max_retries: int = 2,
    fail_once: Sequence[str] = (),
    log: Callable[[str], Any] = print,
) -> dict[str, dict]:
    """Run ``trials`` with Ray; returns ``{trial name: status dict}`` and writes
    ``sweep.json`` (atomically) in ``root``."""
    import ray

    from riskloco.rl.config import config_to_dict
    from riskloco.studies.common import atomic_write_text

    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    todo = [t for t in trials if not is_finished(root, t)]
    status: dict[str, dict] = {
        t.name: {"status": "skipped (finished)"} for t in trials if t not in todo
    }
    for name in status:
        log(f"skip {name}: finished earlier (DONE marker)")
    if todo:
        started_here = not ray.is_initialized()
        if started_here:
            ray.init(
                address=address,
                include_dashboard=False,
                log_to_driver=False,
                configure_logging=False,
            )
        remote = ray.remote(
            num_cpus=cpus_per_trial, max_retries=max_retries, retry_exceptions=True
        )(_run_trial)
        refs = {}
        for t in todo:
            marker = str(root / f".fail_once_{t.name}") if t.name in fail_once else None
            cfg = trial_config(base_cfg, t, root)
            refs[remote.remote(config_to_dict(cfg), marker)] = t
            log(f"submitted {t.name}")
        pending = list(refs)
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            t = refs[done[0]]
            try:
                res = ray.get(done[0])
                status[t.name] = {"status": "finished", **res}
                log(f"finished {t.name} in {res['seconds']:.0f}s")
            except Exception as e:  # reported, the others go on
                status[t.name] = {"status": "failed", "error": f"{type(e).__name__}: {e}"[:2000]}
                log(f"FAILED {t.name}: {e}")
        if started_here:
            ray.shutdown()
    for t in trials:
        marker = root / f".fail_once_{t.name}"
        if marker.exists() and status[t.name]["status"] == "finished":
            status[t.name]["retried"] = True
    atomic_write_text(root / "sweep.json", json.dumps(status, indent=2))
    return status
