"""Typed configurations of the studies (what ``riskloco study NAME`` parses; every field is a
flag with its docstring as help). Each study's ``run(cfg) -> paths`` lives in its module of
:mod:`riskloco.studies` (training, robustness, hardware, bandit_study, risk, alpha_study), and
:data:`riskloco.studies.registry.STUDIES` names them. A field typed ``tyro.conf.Suppress`` is
not a flag: the pipeline (:mod:`riskloco.studies.pipeline`) sets it, e.g. the TrainConfig a
study's runs start from."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated, Any, Literal

import tyro

from riskloco.domains import SEED, Checked, Each, Int, Maybe, Real, Text
from riskloco.paths import Checkpoint, OutputDir
from riskloco.rl.risk import ALPHA

__all__ = ["TrainingStudy", "RobustnessStudy", "HardwareStudy", "BanditStudy", "RiskStudy"]

Protocol = Literal["paper", "local", "smoke", "demo", "long"]
Variant = Literal["fast", "accurate"]
#: a CVaR level (0, 1]; a bandit's confidence (0, 1)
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
    alpha: Annotated[float, ALPHA] = 0.25
    """CVaR level of the risk-aware algorithms, in (0, 1]."""
    seeds: Annotated[int, _SEEDS] = 3
    """seeds per algorithm (runs 0 .. seeds-1)."""
    steps: Annotated[int, _STEPS] = 2_000_000
    """env steps per run."""
    num_envs: Annotated[int, _ENVS] = 1024
    """parallel Go2 worlds per run."""
    workers: Annotated[int, _WORKERS] = 1
    """runs trained in parallel (Ray) when > 1."""
    out: Annotated[str, OutputDir()] = "results/training"
    """folder for the curves CSV, the figure and training.md."""
    runs: Annotated[str, OutputDir()] = "runs/training_study"
    """folder for the training runs (a finished run is skipped when the study is rerun)."""
    base: tyro.conf.Suppress[Any] = None
    """not a flag: the TrainConfig every run starts from (its algo, alpha, seed and run
    folder are set per run); None: the Go2 task at num_envs worlds, the rest at its
    defaults."""


@dataclass(frozen=True)
class RobustnessStudy(Checked):
    """The robustness study: a family evaluated in the nominal world and the paper's eight
    perturbed ones; mean and CVaR of return with intervals."""

    checkpoints: Annotated[tuple[str, ...], Each(Checkpoint(), min_len=0)] = ()
    """checkpoints of the family; empty = the shipped family."""
    scenarios: Annotated[str, _TEXT] = "all"
    """'all' (nominal + the paper's eight), 'paper', 'hardware' or a comma list."""
    protocol: Protocol = "local"
    """'paper' = 1000 worlds x 6000 steps, reset every 100; 'local' = 128 x 1000; 'smoke',
    'demo' are shorter."""
    cvar_alpha: Annotated[float, ALPHA] = 0.25
    """CVaR level of the reported tail, in (0, 1]."""
    variant: Variant = "fast"
    """contact model to evaluate on."""
    out: Annotated[str, OutputDir()] = "results/robustness"
    """output folder."""
    reuse: bool = True
    """reuse the policies' evaluations cached in the output folder by an earlier run with the
    same settings (--no-reuse: evaluate every policy again)."""


@dataclass(frozen=True)
class HardwareStudy(Checked):
    """The hardware study as sim-to-sim scenes: flat ground, a ramp, grass with hidden cones;
    success, time and falls per policy and scene."""

    checkpoints: Annotated[tuple[str, ...], Each(Checkpoint(), min_len=0)] = ()
    """checkpoints; empty = the shipped family."""
    scenes: Annotated[str, _TEXT] = "flat,ramp,grass"
    """comma-separated scenes."""
    trials: Annotated[int, _TRIALS] = 15
    """trials per policy and scene."""
    variant: Variant = "fast"
    """contact model."""
    out: Annotated[str, OutputDir()] = "results/hardware"
    """output folder."""
    time_limit_scale: Annotated[float, Real(0.0, 100.0, lo_open=True)] = 1.0
    """factor on every scene's time limit (below 1: shorter trials, e.g. a smoke run)."""


@dataclass(frozen=True)
class BanditStudy(Checked):
    """The bandit study: online selection among K policies (Algorithm 2), several trials per
    scene; selection probability over time and regret."""

    checkpoints: Annotated[tuple[str, ...], Each(Checkpoint(), min_len=0)] = ()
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
    reference_steps: Annotated[int | None, Maybe(Int(1, 10**9))] = None
    """control steps of each arm's reference run alone (the arm means and the regret's best
    arm); none: total_steps."""
    variant: Variant = "fast"
    """contact model."""
    out: Annotated[str, OutputDir()] = "results/bandit"
    """output folder."""


@dataclass(frozen=True)
class RiskStudy(Checked):
    """The dose-response study: PPO and CVaR-PPO at several alphas, equal
    budgets, the same worlds; does the lower tail order with alpha?"""

    out: Annotated[str, OutputDir()] = "runs/risk_study"
    """study folder: runs/<algo>_a<alpha>_s<seed>/ (PPO: runs/ppo_s<seed>/) and the report."""
    runs: Annotated[str | None, Maybe(OutputDir())] = None
    """the folder of the study's runs (none: <out>/runs): another study folder scores the
    same runs, e.g. under a second protocol with --no-train."""
    alphas: Annotated[tuple[float, ...], Each(Real(0.0, 1.0, lo_open=True, hi_open=True))] = (
        0.05,
        0.25,
    )
    """CVaR levels of the CVaR-PPO members, each in (0, 1)."""
    seeds: Annotated[int, Int(1, 10_000)] = 2
    """seeds per member (runs 0 .. seeds-1), >= 1 (>= 2 for intervals across seeds)."""
    steps: Annotated[int, Int(1, 10**13)] = 8_000_000
    """env steps of every run (the same budget for all)."""
    num_envs: Annotated[int, Int(1, 1 << 16)] = 1024
    """parallel Go2 worlds per run (used only for runs the study trains itself)."""
    protocol: Literal["paper", "local", "smoke", "demo", "long"] = "local"
    """evaluation protocol of the final policies: worlds x steps, reset every 100 steps; 'long':
    one episode per world of up to 1000 steps (20 s, one spawn each)."""
    variant: Literal["fast", "accurate"] = "fast"
    """contact model of the evaluation."""
    eval_seed: Annotated[int, SEED] = 0
    """seed of the evaluation worlds (the same worlds for every policy)."""
    train: bool = True
    """train missing or unfinished runs; with --no-train they are an error (see
    --unfinished)."""
    unfinished: Literal["error", "skip"] = "error"
    """with --no-train, a run that is not finished: 'error', or 'skip': left out of the
    evaluation and listed in the report as not run (an interim report of a study that is
    still training)."""
    n_boot: Annotated[int, Int(1, 10**7)] = 2000
    """bootstrap replicates of the paired intervals."""
    candidates: Annotated[tuple[str, ...], Each(Text())] = ("paper",)
    """the risk-aware members (the screen, docs/risk.md): names of CANDIDATES (paper, piece-adv,
    step-baseline, step-baseline-fixed, dppo), each trained at every alpha; NAME@DIST trains
    it on that training distribution only (e.g. step-baseline@perturbed)."""
    train_dists: Annotated[tuple[str, ...], Each(Text())] = ("nominal",)
    """training distributions: 'nominal' (the paper's randomisation) and/or 'perturbed' (plus
    training-time pushes, action delay and friction, each milder than its evaluation world);
    PPO is trained on each, as the baseline of the members trained on it."""
    lam_maxes: Annotated[tuple[float, ...], Each(Real(0.0, 1e3, lo_open=True), min_len=0)] = ()
    """lam_max values of the Lagrangian members (empty: the base config's); each gives its own
    runs (_lam<x> in the name). DPPO has no multiplier and is trained once."""
    screen: bool = False
    """score every member against the PPO of its training distribution (docs/risk.md
    'Screen'): risk_screen.csv and a 'Screen' section; on the Go2 the ramp and grass scenes
    are evaluated too."""
    spawn_steps: Annotated[int, Int(1, 10**6)] = 50
    """control steps after a reset that count as the spawn (50 = 1 s at 50 Hz): a fall within
    them is a spawn fall (the screen's guard)."""
    records: Annotated[str | None, Maybe(OutputDir())] = None
    """folder that receives each finished run's small records (config.json, metrics.csv, DONE,
    WARM_START) as <records>/<run>/ as soon as the run is finished, for committing while a long
    study goes on (checkpoints stay out); none: no copies."""
    base: tyro.conf.Suppress[Any] = None
    """not a flag: the TrainConfig the missing runs start from (its algo, alpha, seed, budget
    and run folder are set per run); None: the Go2 task at num_envs worlds, the rest at its
    defaults."""


@dataclass(frozen=True)
class AlphaStudy(Checked):
    """The alpha study (issue 31, docs/risk.md): PPO and alpha-DPPO on the 'robust'
    distribution, paired by seed; the knob (alpha 0.05 against 1 within each run) and
    alpha-DPPO at 0.25 against PPO, on the fall rate over the ten shifted worlds."""

    out: Annotated[str, Text()] = "runs/alpha_study"
    """study folder: runs/, eval_parts/ (one cached part per policy), the CSVs and alpha.md."""
    seeds: Annotated[int, Int(1, 10_000)] = 5
    """seeds per arm (runs 0 .. seeds-1), paired by seed (>= 2 for the tests)."""
    steps: Annotated[int, Int(1, 10**13)] = 25_000_000
    """env steps of every run (the pilot's plateau, at least 20M: docs/risk.md)."""
    num_envs: Annotated[int, Int(1, 1 << 16)] = 1024
    """parallel Go2 worlds per training run."""
    alphas: Annotated[tuple[float, ...], Each(Real(0.0, 1.0, lo_open=True))] = (0.05, 0.25, 1.0)
    """risk levels at which every alpha-DPPO run is evaluated (the tests need 0.05, 0.25, 1)."""
    nominal_worlds: Annotated[int, Int(1, 1 << 16)] = 512
    """nominal evaluation worlds (one 20 s episode each)."""
    shifted_worlds: Annotated[int, Int(1, 1 << 16)] = 128
    """worlds in each of the ten shifted worlds (one 20 s episode each)."""
    variant: Literal["fast", "accurate"] = "fast"
    """contact model of the evaluation."""
    eval_seed: Annotated[int, SEED] = 0
    """seed of the evaluation worlds (the same worlds for every policy)."""
    train: bool = True
    """train missing or unfinished runs; with --no-train only finished runs are evaluated."""
    records: Annotated[str | None, Maybe(Text())] = None
    """folder that receives each finished run's config.json, metrics.csv, DONE and policy.pt
    (weights and normalisers, no optimiser) as <records>/<run>/, for committing."""
    spawn_steps: Annotated[int, Int(1, 10**6)] = 50
    """control steps after the spawn in which a fall is a spawn fall (1 s)."""
    noninferiority: Annotated[float, Real(0.0, 1.0)] = 0.05
    """the nominal-return margin, a share of PPO's nominal mean."""
    walk_metrics: bool = True
    """also measure speed and tracking error of every policy (64 worlds, 20 s)."""
    progress: bool = True
    """progress lines while training and evaluating."""

    def cross_checks(self, flag) -> None:
        missing = [a for a in (0.05, 0.25, 1.0) if not any(abs(a - b) < 1e-9 for b in self.alphas)]
        if missing:
            raise ValueError(
                f"{flag('alphas')} must hold 0.05, 0.25 and 1 (the pre-registered tests); "
                f"missing {missing}"
            )


@dataclass(frozen=True)
class ConvergenceStudy(Checked):
    """A run's numbered checkpoints on the nominal worlds: where does its return stop rising
    (the alpha study's budget, docs/risk.md)?"""

    run: Annotated[str, Text()] = "runs/pilot/ppo_robust_s0"
    """the run folder (its checkpoints/ckpt_*.pt)."""
    out: Annotated[str, Text()] = "results/alpha_study/pilot"
    """folder of convergence.csv, convergence.png, convergence.md and the cached parts."""
    every: Annotated[int, Int(1, 10_000)] = 1
    """evaluate every k-th numbered checkpoint."""
    worlds: Annotated[int, Int(1, 1 << 16)] = 256
    """nominal worlds per checkpoint (one 20 s episode each)."""
    window: Annotated[float, Real(1e5, 1e12)] = 5_000_000.0
    """env steps over which the slope is fitted."""
    threshold: Annotated[float, Real(0.0, 1.0)] = 0.005
    """plateau: the slope below this share of the return per million steps."""
    alpha: Annotated[float | None, Maybe(Real(0.0, 1.0, lo_open=True))] = None
    """risk level of an alpha-conditioned run (None for any other)."""
    eval_seed: Annotated[int, SEED] = 0
    """seed of the evaluation worlds."""


@dataclass(frozen=True)
class ScreenReread(Checked):
    """The risk screen re-read with paired statistics from its committed per-seed CSVs."""

    per_seed: Annotated[tuple[str, ...], Each(Text())] = (
        "results/risk_study/screen/risk_per_seed.csv",
        "results/risk_study/dppo_followup/risk_per_seed.csv",
    )
    """the studies' risk_per_seed.csv files (a run in several is read once)."""
    out: Annotated[str, Text()] = "results/risk_study/reread"
    """folder of screen_reread.csv and screen_reread.md."""
