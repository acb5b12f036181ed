"""``riskloco reproduce --scale {smoke,local,paper}``: the paper end to end, one report.

Steps, each skipped when it finished in an earlier run (so a crashed run resumes where it
stopped; a training trial is skipped only when its DONE marker matches the config):

1. the policy family: CVaR-PPO at each alpha plus PPO, ``seeds`` seeds each (a Ray sweep when
   ``address`` is given or ``workers`` > 1, else in this process), or an existing family
   (``family="shipped"`` or a folder of checkpoints) to skip training;
2. the training comparison at alpha = 0.25 (PPO, CVaR-PPO, CPPO, capped PPO, DPPO);
3. the robustness study (nominal + the paper's eight scenarios);
4. the hardware-like study (flat, ramp, grass), on the fast and the accurate contacts;
5. the bandit study (EB-UCB over the family, 7 trials per scene);
6. ``REPORT.md``: every table and figure, with the paper's numbers beside this project's.

Progress lines give an ETA over the whole pipeline, counting simulated world-steps (training
steps weigh :data:`TRAIN_STEP_COST` evaluation steps: they also pay for the update).

Scales: ``smoke`` runs in a few minutes (what the test exercises, on tiny budgets); ``local``
fits a 2-core machine in a few hours; ``paper`` is the paper's scale (10 seeds, 2048 envs,
about 61M steps per policy) and is meant for a cluster.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from riskloco.envs.scenarios import parse_scenarios
from riskloco.io import atomic_write_json, check_output_dir, is_temporary
from riskloco.policies import shipped_family
from riskloco.rl.config import Go2EnvConfig, PolicyConfig, PPOConfig, RunnerConfig, TrainConfig
from riskloco.studies.bandit_study import paper_arms, run_bandit_study
from riskloco.studies.configs import TrainingStudy
from riskloco.studies.evaluate import get_protocol
from riskloco.studies.hardware import TASKS, run_hardware
from riskloco.progress import Progress
from riskloco.studies.report import write_report
from riskloco.studies.robustness import run_robustness
from riskloco.studies.training import run_training_study
from riskloco.sweep import make_grid, run_sweep

__all__ = ["Scale", "SCALES", "TRAIN_STEP_COST", "family_checkpoints", "run_reproduce"]

#: a training env step costs about this many evaluation env steps (collection plus update,
#: measured ratio of the Go2 training and evaluation throughputs on 2 cores; ETA only)
TRAIN_STEP_COST = 2.0
CONTROL_DT = 0.02


@dataclass(frozen=True)
class Scale:
    """The budgets of one reproduction scale."""

    name: str
    """the scale's name (smoke, local, paper)."""
    alphas: tuple[float, ...]
    """CVaR levels of the family."""
    seeds: int
    """seeds per family member."""
    num_envs: int
    """parallel worlds of each family run."""
    family_steps: int
    """env steps per family run."""
    study_seeds: int
    """seeds per algorithm in the training comparison."""
    study_steps: int
    """env steps per run of the training comparison."""
    study_envs: int
    """parallel worlds per run of the training comparison."""
    protocol: str
    """evaluation protocol of the robustness study."""
    hardware_trials: int
    """trials per policy and scene in the hardware study."""
    hardware_limit_scale: float
    """factor on every hardware task's time limit."""
    bandit_trials: int
    """trials per scene in the bandit study."""
    bandit_steps: int
    """control steps per bandit trial."""
    bandit_reference_steps: int
    """control steps of the per-policy reference runs of the bandit study."""
    scenarios: str = "all"
    """scenarios of the robustness study."""
    tiny_net: bool = False
    """(32, 32) networks and one epoch: the smoke scale's stand-in for training."""


SCALES: dict[str, Scale] = {
    "smoke": Scale(
        name="smoke",
        alphas=(0.05, 0.25),
        seeds=1,
        num_envs=32,
        family_steps=32 * 24 * 2,
        study_seeds=1,
        study_steps=32 * 24 * 10,
        study_envs=32,
        protocol="smoke",
        hardware_trials=2,
        hardware_limit_scale=0.1,
        bandit_trials=2,
        bandit_steps=100,
        bandit_reference_steps=100,
        scenarios="nominal,push",
        tiny_net=True,
    ),
    "local": Scale(
        name="local",
        alphas=(0.05, 0.1, 0.25, 0.5, 0.75),
        seeds=3,
        num_envs=1024,
        family_steps=10_000_000,
        study_seeds=3,
        study_steps=500_000,
        study_envs=512,
        protocol="local",
        hardware_trials=15,
        hardware_limit_scale=1.0,
        bandit_trials=7,
        bandit_steps=5000,
        bandit_reference_steps=2000,
    ),
    "paper": Scale(
        name="paper",
        alphas=(0.05, 0.1, 0.25, 0.5, 0.75),
        seeds=10,
        num_envs=2048,
        family_steps=61_440_000,
        study_seeds=10,
        study_steps=61_440_000,
        study_envs=2048,
        protocol="paper",
        hardware_trials=15,
        hardware_limit_scale=1.0,
        bandit_trials=7,
        bandit_steps=5000,
        bandit_reference_steps=5000,
    ),
}


def train_config(scale: Scale, num_envs: int, steps: int) -> TrainConfig:
    """The TrainConfig every run of ``scale`` starts from."""
    cfg = TrainConfig(
        env=Go2EnvConfig(num_envs=num_envs),
        total_steps=steps,
        runner=RunnerConfig(save_interval=50, tensorboard=not scale.tiny_net),
    )
    if scale.tiny_net:
        cfg = replace(
            cfg,
            policy=PolicyConfig(hidden_dims=(32, 32)),
            ppo=PPOConfig(num_steps=24, num_epochs=1, num_minibatches=1),
        )
    return cfg


def training_setup(sc: Scale, out: Path, workers: int = 1) -> tuple[TrainingStudy, TrainConfig]:
    """The training comparison of ``sc``: the study and the TrainConfig its runs start from.

    The comparison runs the algorithms as the paper prints them, without lambda's warm-up
    (``lam_warmup_iters = 0``): at the local scale's 500k steps (41 iterations) the Go2's
    default 150-iteration warm-up would hold lambda at 0 for the whole run and make CVaR-PPO
    and CPPO PPO itself. The family keeps the default warm-up (docs/risk.md)."""
    study = TrainingStudy(
        seeds=sc.study_seeds,
        steps=sc.study_steps,
        num_envs=sc.study_envs,
        workers=workers,
        out=str(out / "training"),
        runs=str(out / "runs" / "training_study"),
    )
    if sc.tiny_net:
        study = replace(study, algos="ppo,cvar-ppo")
    base = train_config(sc, sc.study_envs, sc.study_steps)
    lag = replace(base.risk.lagrangian, lam_warmup_iters=0)
    return study, replace(base, risk=replace(base.risk, lagrangian=lag))


def _family_folder(spec: str) -> list[str]:
    p = Path(spec)
    if not p.is_dir():
        raise ValueError(f"--family {spec}: not 'shipped' and not a folder of checkpoints")
    found = sorted(
        str(x)
        for x in p.rglob("*.pt")
        if not is_temporary(x) and (x.name == "last.pt" or x.parent == p)
    )
    if not found:
        raise ValueError(f"--family {spec}: no checkpoints (*.pt) in it")
    return found


def family_checkpoints(
    spec: str | None,
    root: Path,
    scale: Scale,
    address: str | None,
    workers: int,
    log: Callable[[str], Any] = print,
) -> list[str]:
    """Train (or find) the family; returns checkpoints in family order."""
    if spec == "shipped":
        return shipped_family()
    if spec:
        return _family_folder(spec)
    trials = make_grid(["cvar-ppo", "ppo"], scale.alphas, range(scale.seeds))
    base = train_config(scale, scale.num_envs, scale.family_steps)
    fam = root / "family"
    run_sweep(
        base,
        trials,
        fam,
        backend="ray" if (address or workers > 1) else "local",
        address=address,
        cpus_per_trial=max(1.0, 2.0 / max(workers, 1)),
        log=log,
    )
    return [str(fam / t.name / "checkpoints" / "last.pt") for t in trials]


def _work(sc: Scale, n_family: int, n_policies: int, n_algos: int) -> dict[str, float]:
    """World-steps each step simulates (the ETA's unit)."""
    proto = get_protocol(sc.protocol)
    hw = sum(t.time_limit_s * sc.hardware_limit_scale / CONTROL_DT for t in TASKS.values())
    return {
        "family": TRAIN_STEP_COST * n_family * sc.family_steps,
        "training": TRAIN_STEP_COST * n_algos * sc.study_seeds * sc.study_steps,
        "robustness": float(
            n_policies * len(parse_scenarios(sc.scenarios)) * proto.num_envs * proto.num_steps
        ),
        "hardware_fast": n_policies * sc.hardware_trials * hw,
        "hardware_accurate": n_policies * sc.hardware_trials * hw,
        "bandit": 3.0 * sc.bandit_trials * sc.bandit_steps
        + 3.0 * 64 * sc.bandit_reference_steps * min(n_policies, 3),
    }


def run_reproduce(
    scale_name: str,
    out: str | Path,
    family: str | None = None,
    address: str | None = None,
    workers: int = 1,
    progress: bool = True,
) -> Path:
    """Run every step of the reproduction at ``scale_name`` into ``out``; returns the report.

    Args:
        scale_name: a key of :data:`SCALES`.
        out: output folder (runs/, one folder per study, steps_done.json, REPORT.md).
        family: 'shipped', a folder of checkpoints, or None to train the family.
        address: Ray cluster address for the training runs.
        workers: parallel training runs on this machine (Ray) when > 1.
        progress: print progress lines with an ETA.
    """
    if scale_name not in SCALES:
        raise ValueError(f"unknown scale {scale_name!r}; valid: {', '.join(SCALES)}")
    if workers < 1:
        raise ValueError(f"--workers must be >= 1, got {workers}")
    o = Path(out)
    check_output_dir(o)
    if family not in (None, "shipped"):
        _family_folder(family)
    sc = SCALES[scale_name]
    runs = o / "runs"
    n_family = len(make_grid(["cvar-ppo", "ppo"], sc.alphas, range(sc.seeds)))
    study, study_base = training_setup(sc, o, workers)
    n_algos = len(study.algos.split(","))
    n_pol = len(shipped_family()) if family == "shipped" else n_family
    work = _work(sc, 0 if family else n_family, n_pol, n_algos)
    prog = Progress(sum(work.values()), f"reproduce {sc.name}", enabled=progress)
    print(f"reproduce --scale {sc.name}: output in {o}")
    done_file = o / "steps_done.json"
    state = json.loads(done_file.read_text()) if done_file.exists() else {}

    t_fam = prog.elapsed
    ckpts = family_checkpoints(family, runs, sc, address, workers)
    prog.done += work["family"]
    prog.finished(f"family: {len(ckpts)} policies ({prog.elapsed - t_fam:.0f}s)")

    def step(name: str, fn: Callable[[], dict]) -> dict:
        if state.get(name):
            prog.skip(work[name], f"skip {name}: done earlier")
            return state[name]
        print(f"\n== {name} ==", flush=True)
        res = {k: str(v) for k, v in fn().items()}
        state[name] = res
        atomic_write_json(done_file, state)
        prog.done += work[name]
        prog.finished(f"{name} done")
        return res

    step(
        "training",
        lambda: run_training_study(study, base_cfg=study_base),
    )
    step(
        "robustness",
        lambda: run_robustness(
            ckpts, parse_scenarios(sc.scenarios), o / "robustness", protocol=sc.protocol
        ),
    )
    tasks = {
        k: replace(v, time_limit_s=v.time_limit_s * sc.hardware_limit_scale)
        for k, v in TASKS.items()
    }
    for variant in ("fast", "accurate"):
        step(
            f"hardware_{variant}",
            lambda v=variant: run_hardware(
                ckpts, o / "hardware", trials=sc.hardware_trials, variant=v, tasks=tasks
            ),
        )
    arms = paper_arms(ckpts)
    step(
        "bandit",
        lambda: run_bandit_study(
            arms,
            o / "bandit",
            trials=sc.bandit_trials,
            total_steps=sc.bandit_steps,
            reference_steps=sc.bandit_reference_steps,
        ),
    )
    path = write_report(o, sc)
    print(f"\nreport: {path}")
    return path
