"""Typed configurations of the paper's studies (what ``riskloco study NAME`` parses; every
field is a flag with its docstring as help). The code that runs each study lives beside it in
:mod:`riskloco.studies` (training, robustness, hardware, bandit_study)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

__all__ = ["TrainingStudy", "RobustnessStudy", "HardwareStudy", "BanditStudy"]

Protocol = Literal["paper", "local", "smoke", "demo"]
Variant = Literal["fast", "accurate"]


@dataclass(frozen=True)
class TrainingStudy:
    """The training comparison at one alpha: PPO, CVaR-PPO, CPPO, capped PPO, DPPO, trained
    under one setup for several seeds; learning curves with a band over seeds."""

    algos: str = "ppo,cvar-ppo,cppo,capped-ppo,dppo"
    """comma-separated algorithms to compare."""
    alpha: float = 0.25
    """CVaR level of the risk-aware algorithms, in (0, 1]."""
    seeds: int = 3
    """seeds per algorithm (runs 0 .. seeds-1)."""
    steps: int = 2_000_000
    """env steps per run."""
    num_envs: int = 1024
    """parallel Go2 worlds per run."""
    workers: int = 1
    """runs trained in parallel (Ray) when > 1."""
    out: str = "results/training"
    """folder for the curves CSV, the figure and training.md."""
    runs: str = "runs/training_study"
    """folder for the training runs (a finished run is skipped when the study is rerun)."""


@dataclass(frozen=True)
class RobustnessStudy:
    """The robustness study: a family evaluated in the nominal world and the paper's eight
    perturbed ones; mean and CVaR of return with intervals."""

    checkpoints: tuple[str, ...] = ()
    """checkpoints of the family; empty = the shipped family."""
    scenarios: str = "all"
    """'all' (nominal + the paper's eight), 'paper', 'hardware' or a comma list."""
    protocol: Protocol = "local"
    """'paper' = 1000 worlds x 6000 steps, reset every 100; 'local' = 128 x 1000; 'smoke',
    'demo' are shorter."""
    cvar_alpha: float = 0.25
    """CVaR level of the reported tail, in (0, 1]."""
    variant: Variant = "fast"
    """contact model to evaluate on."""
    out: str = "results/robustness"
    """output folder."""


@dataclass(frozen=True)
class HardwareStudy:
    """The hardware study as sim-to-sim scenes: flat ground, a ramp, grass with hidden cones;
    success, time and falls per policy and scene."""

    checkpoints: tuple[str, ...] = ()
    """checkpoints; empty = the shipped family."""
    scenes: str = "flat,ramp,grass"
    """comma-separated scenes."""
    trials: int = 15
    """trials per policy and scene."""
    variant: Variant = "fast"
    """contact model."""
    out: str = "results/hardware"
    """output folder."""


@dataclass(frozen=True)
class BanditStudy:
    """The bandit study: online selection among K policies (Algorithm 2), several trials per
    scene; selection probability over time and regret."""

    checkpoints: tuple[str, ...] = ()
    """checkpoints of the arms; empty = the paper's arms of the shipped family (CVaR-PPO at
    alpha 0.05 and 0.25, and PPO)."""
    scenes: str = "flat,ramp,grass"
    """comma-separated scenes."""
    trials: int = 7
    """independent trials (worlds) per scene."""
    block_steps: int = 10
    """control steps per bandit decision (the paper's T)."""
    total_steps: int = 5000
    """control steps per trial."""
    bandit: str = "eb-ucb"
    """selection rule (eb-ucb, ucb1, thompson, sw-eb-ucb, cvar-ucb)."""
    confidence: float = 0.05
    """the bandit's delta, in (0, 1)."""
    reward_range: str = "auto"
    """the range R of block returns: 'auto' (q95 - q05 of every arm's block returns run
    alone), 'online' (the bandit's running max - min) or a number."""
    prob_window: int = 500
    """control steps over which selection probabilities are averaged (the blocks ending in
    (s - window, s])."""
    variant: Variant = "fast"
    """contact model."""
    out: str = "results/bandit"
    """output folder."""
