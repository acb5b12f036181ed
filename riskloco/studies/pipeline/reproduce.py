"""``riskloco reproduce --scale {smoke,local,paper} [--only STEP]``: the paper end to end,
one report.

Steps (:data:`STEPS`), each skipped when it finished in an earlier run (so a crashed run
resumes where it stopped; a training trial is skipped only when its DONE marker matches the
config):

1. ``family``: CVaR-PPO at each alpha plus PPO, ``seeds`` seeds each (a Ray sweep when
   ``address`` is given or ``workers`` > 1, else in this process), or an existing family
   (``family="shipped"`` or a folder of checkpoints) to skip training;
2. ``training``: the training comparison at alpha = 0.25 (PPO, CVaR-PPO, CPPO, capped PPO,
   DPPO);
3. ``robustness``: the robustness study (nominal + the paper's eight scenarios);
4. ``hardware_fast``, ``hardware_accurate``: the hardware-like study (flat, ramp, grass), on
   the fast and the accurate contacts;
5. ``bandit``: the bandit study (EB-UCB over the paper's arms, 7 trials per scene);
6. ``risk``: the dose-response study (``riskloco study risk``: PPO and CVaR-PPO at two
   alphas on equal budgets, evaluated on the same worlds), in ``risk/``;
7. ``report``: ``REPORT.md``, every table and figure with the paper's numbers beside this
   project's.

``only`` runs one step alone (a step that uses the family then needs it trained already, or
given with ``family``). Progress lines give an ETA over the steps run, counting simulated
world-steps (training steps weigh :data:`TRAIN_STEP_COST` evaluation steps: they also pay for
the update).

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

from riskloco.domains import check_count
from riskloco.envs.scenarios import parse_scenarios
from riskloco.io import atomic_write_json, check_output_dir, is_temporary
from riskloco.paper import (
    PAPER_ALPHAS,
    PAPER_BANDIT_STEPS,
    PAPER_BANDIT_TRIALS,
    PAPER_ENV_STEPS,
    PAPER_HARDWARE_TRIALS,
    PAPER_NUM_ENVS,
    PAPER_SEEDS,
)
from riskloco.policies import shipped_family
from riskloco.progress import Progress
from riskloco.rl.config import Go2EnvConfig, PolicyConfig, PPOConfig, RunnerConfig, TrainConfig
from riskloco.studies.bandit_study import paper_arms
from riskloco.studies.core.configs import (
    BanditStudy,
    HardwareStudy,
    RiskStudy,
    RobustnessStudy,
    TrainingStudy,
)
from riskloco.studies.core.evaluate import get_protocol
from riskloco.studies.hardware import TASKS
from riskloco.studies.pipeline.report import write_report
from riskloco.studies.registry import run_study
from riskloco.studies.risk import run_specs
from riskloco.sweep import is_finished, make_grid, run_sweep

__all__ = [
    "Scale",
    "SCALES",
    "STEPS",
    "TRAIN_STEP_COST",
    "family_checkpoints",
    "risk_setup",
    "run_reproduce",
]

#: the steps of a reproduction, in the order they run (module docstring)
STEPS = (
    "family",
    "training",
    "robustness",
    "hardware_fast",
    "hardware_accurate",
    "bandit",
    "risk",
    "report",
)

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
    risk_alphas: tuple[float, ...]
    """CVaR levels of the dose-response study's CVaR-PPO members."""
    risk_seeds: int
    """seeds per member of the dose-response study."""
    risk_steps: int
    """env steps per run of the dose-response study."""
    risk_envs: int
    """parallel worlds per run of the dose-response study."""
    risk_protocol: str
    """evaluation protocol of the dose-response study's final policies."""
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
        risk_alphas=(0.05,),
        risk_seeds=1,
        risk_steps=32 * 24 * 2,
        risk_envs=32,
        risk_protocol="smoke",
        scenarios="nominal,push",
        tiny_net=True,
    ),
    "local": Scale(
        name="local",
        alphas=PAPER_ALPHAS,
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
        risk_alphas=(0.05, 0.25),
        risk_seeds=2,
        risk_steps=8_000_000,
        risk_envs=1024,
        risk_protocol="local",
    ),
    "paper": Scale(
        name="paper",
        alphas=PAPER_ALPHAS,
        seeds=PAPER_SEEDS,
        num_envs=PAPER_NUM_ENVS,
        family_steps=PAPER_ENV_STEPS,
        study_seeds=PAPER_SEEDS,
        study_steps=PAPER_ENV_STEPS,
        study_envs=PAPER_NUM_ENVS,
        protocol="paper",
        hardware_trials=PAPER_HARDWARE_TRIALS,
        hardware_limit_scale=1.0,
        bandit_trials=PAPER_BANDIT_TRIALS,
        bandit_steps=PAPER_BANDIT_STEPS,
        bandit_reference_steps=PAPER_BANDIT_STEPS,
        risk_alphas=(0.05, 0.25),
        risk_seeds=PAPER_SEEDS,
        risk_steps=PAPER_ENV_STEPS,
        risk_envs=PAPER_NUM_ENVS,
        risk_protocol="paper",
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


def risk_setup(sc: Scale, out: Path) -> tuple[RiskStudy, TrainConfig]:
    """The dose-response study of ``sc`` (``riskloco study risk`` with the scale's budgets,
    into ``out/risk``) and the TrainConfig its runs start from. At the local scale it is the
    study of ``results/risk_study`` (``riskloco study risk``'s defaults)."""
    study = RiskStudy(
        out=str(out / "risk"),
        alphas=sc.risk_alphas,
        seeds=sc.risk_seeds,
        steps=sc.risk_steps,
        num_envs=sc.risk_envs,
        protocol=sc.risk_protocol,
    )
    return study, train_config(sc, sc.risk_envs, sc.risk_steps)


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
    train: bool = True,
) -> list[str]:
    """Train (or find) the family; returns checkpoints in family order. ``train=False``: the
    family of ``root/family`` as it is, every run finished (else a ``ValueError`` naming the
    unfinished runs)."""
    if spec == "shipped":
        return shipped_family()
    if spec:
        return _family_folder(spec)
    trials = make_grid(["cvar-ppo", "ppo"], scale.alphas, range(scale.seeds))
    base = train_config(scale, scale.num_envs, scale.family_steps)
    fam = root / "family"
    if not train:
        todo = [t.name for t in trials if not is_finished(fam, t, base)]
        if todo:
            raise ValueError(
                f"the family in {fam} is not trained ({len(todo)} of {len(trials)} runs "
                f"unfinished: {', '.join(todo)}): run --only family first, or give --family"
            )
    else:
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


def _work(sc: Scale, n_family: int, n_policies: int, n_algos: int, n_risk: int) -> dict[str, float]:
    """World-steps each step simulates (the ETA's unit)."""
    proto = get_protocol(sc.protocol)
    risk_proto = get_protocol(sc.risk_protocol)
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
        # training, then the nominal and the perturbed worlds
        "risk": n_risk
        * (TRAIN_STEP_COST * sc.risk_steps + 2.0 * risk_proto.num_envs * risk_proto.num_steps),
        "report": 0.0,
    }


#: the steps that use the policy family
_USES_FAMILY = ("family", "robustness", "hardware_fast", "hardware_accurate", "bandit")


class _Steps:
    """Runs steps by name, each skipped when ``steps_done.json`` records it (its paths are
    then returned from there), advancing the progress by the step's work."""

    def __init__(self, done_file: Path, prog: Progress, work: dict[str, float]) -> None:
        self.done_file = done_file
        self.state = json.loads(done_file.read_text()) if done_file.exists() else {}
        self.prog = prog
        self.work = work

    def run(self, name: str, fn: Callable[[], dict]) -> dict:
        if self.state.get(name):
            self.prog.skip(self.work[name], f"skip {name}: done earlier")
            return self.state[name]
        print(f"\n== {name} ==", flush=True)
        res = {k: str(v) for k, v in fn().items()}
        self.state[name] = res
        atomic_write_json(self.done_file, self.state)
        self.prog.done += self.work[name]
        self.prog.finished(f"{name} done")
        return res


def _study_steps(
    sc: Scale, o: Path, ckpts: list[str], workers: int
) -> dict[str, Callable[[], dict]]:
    """The study steps of :data:`STEPS` (all but ``family`` and ``report``), by name, each
    one study's ``run(cfg)`` (:func:`run_study`) with its typed config at the scale's
    budgets, built when the step runs."""
    study, study_base = training_setup(sc, o, workers)
    risk, risk_base = risk_setup(sc, o)
    family = tuple(ckpts)

    def hardware(variant: str) -> dict:
        cfg = HardwareStudy(
            checkpoints=family,
            trials=sc.hardware_trials,
            variant=variant,
            out=str(o / "hardware"),
            time_limit_scale=sc.hardware_limit_scale,
        )
        return run_study("hardware", cfg)

    def robustness() -> dict:
        cfg = RobustnessStudy(
            checkpoints=family,
            scenarios=sc.scenarios,
            protocol=sc.protocol,
            out=str(o / "robustness"),
        )
        return run_study("robustness", cfg)

    def bandit() -> dict:
        cfg = BanditStudy(
            checkpoints=tuple(paper_arms(ckpts)),
            trials=sc.bandit_trials,
            total_steps=sc.bandit_steps,
            reference_steps=sc.bandit_reference_steps,
            out=str(o / "bandit"),
        )
        return run_study("bandit", cfg)

    return {
        "training": lambda: run_study("training", replace(study, base=study_base)),
        "robustness": robustness,
        "hardware_fast": lambda: hardware("fast"),
        "hardware_accurate": lambda: hardware("accurate"),
        "bandit": bandit,
        "risk": lambda: run_study("risk", replace(risk, base=risk_base)),
    }


def run_reproduce(
    scale_name: str,
    out: str | Path,
    family: str | None = None,
    address: str | None = None,
    workers: int = 1,
    progress: bool = True,
    only: str | None = None,
) -> Path:
    """Run every step of the reproduction at ``scale_name`` into ``out`` (or the one step
    ``only``); returns the report (``REPORT.md``), or ``out`` when ``only`` is another step.

    Args:
        scale_name: a key of :data:`SCALES`.
        out: output folder (runs/, one folder per study, steps_done.json, REPORT.md).
        family: 'shipped', a folder of checkpoints, or None to train the family.
        address: Ray cluster address for the training runs.
        workers: parallel training runs on this machine (Ray) when > 1.
        progress: print progress lines with an ETA.
        only: one step of :data:`STEPS` to run alone (None: all of them).
    """
    if scale_name not in SCALES:
        raise ValueError(f"unknown scale {scale_name!r}; valid: {', '.join(SCALES)}")
    if only is not None and only not in STEPS:
        raise ValueError(f"--only {only!r}: not a step; valid: {', '.join(STEPS)}")
    check_count("--workers", workers)
    o = Path(out)
    check_output_dir(o)
    if family not in (None, "shipped"):
        _family_folder(family)
    sc = SCALES[scale_name]
    wanted = STEPS if only is None else (only,)
    n_family = len(make_grid(["cvar-ppo", "ppo"], sc.alphas, range(sc.seeds)))
    n_algos = len(training_setup(sc, o, workers)[0].algos.split(","))
    n_pol = len(shipped_family()) if family == "shipped" else n_family
    n_risk = len(run_specs(sc.risk_alphas, sc.risk_seeds))
    work = _work(sc, 0 if family else n_family, n_pol, n_algos, n_risk)
    work = {k: v for k, v in work.items() if k in wanted}
    prog = Progress(sum(work.values()), f"reproduce {sc.name}", enabled=progress)
    print(f"reproduce --scale {sc.name}{f' --only {only}' if only else ''}: output in {o}")
    steps = _Steps(o / "steps_done.json", prog, work)

    ckpts: list[str] = []
    if any(s in wanted for s in _USES_FAMILY):
        t_fam = prog.elapsed
        ckpts = family_checkpoints(
            family, o / "runs", sc, address, workers, train="family" in wanted
        )
        prog.done += work.get("family", 0.0)
        prog.finished(f"family: {len(ckpts)} policies ({prog.elapsed - t_fam:.0f}s)")
    for name, fn in _study_steps(sc, o, ckpts, workers).items():
        if name in wanted:
            steps.run(name, fn)
    if "report" not in wanted:
        return o
    path = write_report(o, sc)
    print(f"\nreport: {path}")
    return path
