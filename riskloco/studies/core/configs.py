"""Typed configurations of the paper's studies (what ``riskloco study NAME`` parses; every
field is a flag with its docstring as help). The code that runs each study lives beside it in
:mod:`riskloco.studies` (training, robustness, hardware, bandit_study)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated, Literal

from riskloco.domains import Checked, Each, Int, Real, Text

__all__ = ["TrainingStudy", "RobustnessStudy", "HardwareStudy", "BanditStudy"]

Protocol = Literal["paper", "local", "smoke", "demo", "long"]
Variant = Literal["fast", "accurate"]
#: a CVaR level (0, 1]; a bandit's confidence (0, 1)
_ALPHA = Real(0.0, 1.0, lo_open=True)
_CONFIDENCE = Real(0.0, 1.0, lo_open=True, hi_open=True)
#: counts of runs, trials, steps
_SEEDS = Int(1, 10_000)
_TRIALS = Int(1, 100_000)
_STEPS = Int(1, 10**13)
_WORKERS = Int(1, 1024)
_ENVS = Int(1, 1 << 16)
_TEXT = Text()


@dataclass(frozen=True)
class TrainingStudy(Checked):
    """The training comparison at one alpha: PPO, CVaR-PPO, CPPO, capped PPO, DPPO, trained
    under one setup for several seeds; learning curves with a band over seeds."""

    algos: Annotated[str, _TEXT] = "ppo,cvar-ppo,cppo,capped-ppo,dppo"
    """comma-separated algorithms to compare."""
    alpha: Annotated[float, _ALPHA] = 0.25
    """CVaR level of the risk-aware algorithms, in (0, 1]."""
    seeds: Annotated[int, _SEEDS] = 3
    """seeds per algorithm (runs 0 .. seeds-1)."""
    steps: Annotated[int, _STEPS] = 2_000_000
    """env steps per run."""
    num_envs: Annotated[int, _ENVS] = 1024
    """parallel Go2 worlds per run."""
    workers: Annotated[int, _WORKERS] = 1
    """runs trained in parallel (Ray) when > 1."""
    out: Annotated[str, _TEXT] = "results/training"
    """folder for the curves CSV, the figure and training.md."""
    runs: Annotated[str, _TEXT] = "runs/training_study"
    """folder for the training runs (a finished run is skipped when the study is rerun)."""


@dataclass(frozen=True)
class RobustnessStudy(Checked):
    """The robustness study: a family evaluated in the nominal world and the paper's eight
    perturbed ones; mean and CVaR of return with intervals."""

    checkpoints: Annotated[tuple[str, ...], Each(_TEXT, min_len=0)] = ()
    """checkpoints of the family; empty = the shipped family."""
    scenarios: Annotated[str, _TEXT] = "all"
    """'all' (nominal + the paper's eight), 'paper', 'hardware' or a comma list."""
    protocol: Protocol = "local"
    """'paper' = 1000 worlds x 6000 steps, reset every 100; 'local' = 128 x 1000; 'smoke',
    'demo' are shorter."""
    cvar_alpha: Annotated[float, _ALPHA] = 0.25
    """CVaR level of the reported tail, in (0, 1]."""
    variant: Variant = "fast"
    """contact model to evaluate on."""
    out: Annotated[str, _TEXT] = "results/robustness"
    """output folder."""


@dataclass(frozen=True)
class HardwareStudy(Checked):
    """The hardware study as sim-to-sim scenes: flat ground, a ramp, grass with hidden cones;
    success, time and falls per policy and scene."""

    checkpoints: Annotated[tuple[str, ...], Each(_TEXT, min_len=0)] = ()
    """checkpoints; empty = the shipped family."""
    scenes: Annotated[str, _TEXT] = "flat,ramp,grass"
    """comma-separated scenes."""
    trials: Annotated[int, _TRIALS] = 15
    """trials per policy and scene."""
    variant: Variant = "fast"
    """contact model."""
    out: Annotated[str, _TEXT] = "results/hardware"
    """output folder."""


@dataclass(frozen=True)
class BanditStudy(Checked):
    """The bandit study: online selection among K policies (Algorithm 2), several trials per
    scene; selection probability over time and regret."""

    checkpoints: Annotated[tuple[str, ...], Each(_TEXT, min_len=0)] = ()
    """checkpoints of the arms; empty = the paper's arms of the shipped family (CVaR-PPO at
    alpha 0.05 and 0.25, and PPO)."""
    scenes: Annotated[str, _TEXT] = "flat,ramp,grass"
    """comma-separated scenes."""
    trials: Annotated[int, _TRIALS] = 7
    """independent trials (worlds) per scene."""
    block_steps: Annotated[int, Int(1, 10**6)] = 10
    """control steps per bandit decision (the paper's T)."""
    total_steps: Annotated[int, Int(1, 10**9)] = 5000
    """control steps per trial."""
    bandit: Annotated[str, _TEXT] = "eb-ucb"
    """selection rule (eb-ucb, ucb1, thompson, sw-eb-ucb, cvar-ucb)."""
    confidence: Annotated[float, _CONFIDENCE] = 0.05
    """the bandit's delta, in (0, 1)."""
    reward_range: Annotated[str, _TEXT] = "auto"
    """the range R of block returns: 'auto' (q95 - q05 of every arm's block returns run
    alone), 'online' (the bandit's running max - min) or a number."""
    prob_window: Annotated[int, Int(1, 10**9)] = 500
    """control steps over which selection probabilities are averaged (the blocks ending in
    (s - window, s])."""
    variant: Variant = "fast"
    """contact model."""
    out: Annotated[str, _TEXT] = "results/bandit"
    """output folder."""
