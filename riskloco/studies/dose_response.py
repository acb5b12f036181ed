"""The dose-response study of the CVaR constraint: ``riskloco study risk``.

Does the risk level alpha shape the policy? PPO and CVaR-PPO at each alpha (default 0.05 and
0.25), ``seeds`` seeds each, all with the same budget of env steps and otherwise the same
training config, then every final policy evaluated on the same worlds.

Layout under ``out``: ``runs/<algo>_a<alpha>_s<seed>/`` (PPO: ``runs/ppo_s<seed>/``), each a
plain ``riskloco train`` run folder (``config.json``, ``metrics.csv``,
``checkpoints/last.pt``), so the runs can be trained beforehand with ``riskloco train
--runner.log-dir <out>/runs --runner.run-name <name>``. The study trains the runs that are
missing, resumes those with a ``last.pt`` short of the budget, and skips finished ones (a
``DONE`` file, or a ``last.pt`` at the budget), each through the sweep's trial runner
(:func:`riskloco.sweep.run_trial`, whose DONE marker records the config hash); a missing
CVaR-PPO run starts from its seed's PPO run at the end of lambda's warm-up, as a sweep's do
(:func:`riskloco.sweep.warmup_source`, docs/risk.md).

Reported, in ``risk.md`` with its CSVs and a figure:

* **over training**: CVaR_0.05 and CVaR_0.25 of D~ (the per-step return estimate the CVaR
  constraint acts on) from each run's ``metrics.csv`` (columns ``dtilde_cvar_0.05``,
  ``dtilde_cvar_0.25``, or ``risk/...``), mean over seeds with a Student t interval; the
  final value (last 10% of iterations) compared with PPO by a Welch interval over seeds
  (trainings share no worlds). Absent columns are reported as absent;
* **final policies**, on nominal-with-randomisation worlds (the training MDP at full
  command range) and on a mix of the perturbation worlds (the paper's eight scenarios, an
  equal share of the worlds each): mean episode return, CVaR_0.1 of episode return, fall
  rate, with paired intervals (the same worlds resampled jointly for every policy, a seed
  term across seeds: :mod:`riskloco.studies.core.stats`), and the paired differences between
  members;
* **the finding**: whether the lower tail orders with alpha (CVaR_0.1 of return: smaller
  alpha at least as good, strictly beyond the intervals for "orders"); if not, that is the
  finding, reported with the risk mechanism's logs (lambda, eta, share of D~ <= eta, the
  Lagrangian-to-surrogate gradient-norm ratio) that show why.

On the tiny env (``riskloco/Tiny-v0``, smoke runs) the perturbation mix is the tiny env with
a weaker and a stronger actuator and a smaller arena (:data:`TINY_PERTURBATIONS`); other envs
have no perturbation worlds (reported as n/a).

**The screen (docs/risk.md 'Screen')** adds three axes: ``candidates`` (named
estimator / multiplier settings, :data:`CANDIDATES`; ``NAME@DIST`` trains one on that
training distribution only), ``train_dists`` (``nominal``: the paper's randomisation;
``perturbed``: plus :data:`riskloco.envs.config.TRAINING_PERTURBATIONS`, PPO trained on each)
and ``lam_maxes``. Run folders of the default grid keep their names; the others add the
candidate, ``_lam<x>`` and ``_<dist>`` (``step-baseline_a0.05_perturbed_s0``,
``ppo_perturbed_s0``). With ``screen`` on the report scores every member against the PPO of its
own training distribution by the number stated in advance (:func:`screen_scores`), on the
perturbed worlds and, on the Go2, the ramp and grass scenes.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from riskloco.domains import check_count
from riskloco.envs.tasks import TINY_ENV_ID, get_task, task_of, train_dist_names
from riskloco.io import check_output_dir, output_lock
from riskloco.progress import Progress
from riskloco.studies.core.common import (
    atomic_write_csv,
    atomic_write_text,
    check_out_dir,
    family_order,
    load_part,
    markdown_table,
    save_figure,
    store_part,
)
from riskloco.studies.core.configs import RiskStudy
from riskloco.studies.core.evaluate import (
    EPISODE_COLUMNS,
    EvalProtocol,
    check_policy_fits,
    get_protocol,
    rollout_returns,
)
from riskloco.studies.core.stats import SHARES, fmt_ci, replicate, t_interval, welch_interval

__all__ = [
    "CANDIDATES",
    "Candidate",
    "TRAIN_DISTS",
    "RunSpec",
    "screen_decision",
    "screen_scores",
    "screen_frontier",
    "spec_config",
    "train_env",
    "TINY_PERTURBATIONS",
    "run_specs",
    "run_state",
    "train_runs",
    "eval_conditions",
    "evaluate_runs",
    "dtilde_curves",
    "tail_order",
    "run",
    "run_risk_study",
]

#: metrics of the final policies
METRICS = ("mean", "cvar_0.1", "fall_rate", "spawn_fall_rate", "walk_fall_rate")
#: the tail the finding is about
TAIL = "cvar_0.1"
#: CVaR levels of D~ read from metrics.csv
DTILDE_LEVELS = (0.05, 0.25)
#: the mechanism's per-iteration logs shown when the tail does not order
MECHANISM_COLUMNS = ("lambda", "eta", "share_below_eta", "grad_norm_ratio")
#: the hardware study's scenes evaluated as scenarios by the screen (Go2)
SCREEN_SCENES: tuple[str, ...] = ("ramp", "grass")
#: the tiny env's stand-ins for the perturbation scenarios: its task's evaluation worlds
TINY_PERTURBATIONS: tuple[str, ...] = get_task(TINY_ENV_ID).world_names()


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


def _checkpoint(run_dir: Path) -> Path:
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

    ck = _checkpoint(run_dir)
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

    ck = _checkpoint(run_dir)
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
        rows.append(
            {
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
        )
    df = pd.DataFrame(rows)
    if df.empty:
        return df
    if not (df["family"] != "").any():  # the default grid: the table of before the screen
        df = df.drop(columns=["family", "train_dist"])
    return df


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


# ------------------------------------------------------------------------- evaluation


def eval_conditions(
    env_cfg: Any, proto: EvalProtocol, variant: str, seed: int, scenes: bool = False
) -> dict[str, list[tuple[str, Callable[[], Any], int]]]:
    """The evaluation worlds: ``{"nominal": [(part, make_env, worlds)], "perturbed": [...]}``.

    Go2: nominal = the training MDP with its randomisation at full command range; perturbed
    = the paper's eight scenarios, ``max(1, num_envs // 8)`` worlds each; with ``scenes``
    also "scenes" = the hardware study's ramp and grass as scenarios, as many worlds each.
    Tiny env: nominal = the run's env; perturbed = :data:`TINY_PERTURBATIONS`,
    ``max(1, num_envs // 3)`` worlds each. Any other env: nominal only. Every part is rebuilt
    from ``seed`` for every policy (the same worlds for all)."""
    from riskloco.rl.config import Go2EnvConfig, TinyEnvConfig

    n = proto.num_envs
    if isinstance(env_cfg, Go2EnvConfig) or getattr(env_cfg, "id", "") == "riskloco/Go2Velocity-v0":
        from riskloco.envs.scenarios import PAPER_SCENARIOS
        from riskloco.envs.velocity import VelocityEnv
        from riskloco.studies.core.evaluate import eval_env_config

        per = proto.per_part(max(1, n // len(PAPER_SCENARIOS)))

        def go2(scen: str, p: EvalProtocol) -> Callable[[], Any]:
            return lambda: VelocityEnv(eval_env_config(scen, p, variant, seed))

        conds = {
            "nominal": [("nominal", go2("nominal", proto), n)],
            "perturbed": [(s, go2(s, per), per.num_envs) for s in PAPER_SCENARIOS],
        }
        if scenes:
            conds["scenes"] = [(s, go2(s, per), per.num_envs) for s in SCREEN_SCENES]
        return conds
    base = replace(env_cfg, num_envs=n)
    out: dict[str, list[tuple[str, Callable[[], Any], int]]] = {
        "nominal": [("nominal", lambda: base.make(seed), n)]
    }
    if isinstance(env_cfg, TinyEnvConfig):
        k = max(1, n // len(TINY_PERTURBATIONS))
        parts = []
        for name in TINY_PERTURBATIONS:
            cfg = get_task(TINY_ENV_ID).world_config(replace(env_cfg, num_envs=k), name)
            parts.append((name, lambda c=cfg: c.make(seed), k))
        out["perturbed"] = parts
    return out


def evaluate_runs(
    runs: pd.DataFrame,
    runs_dir: Path,
    proto: EvalProtocol,
    variant: str,
    seed: int,
    progress: bool = True,
    env_cfg: Any | None = None,
    scenes: bool = False,
    parts_dir: Path | None = None,
) -> pd.DataFrame:
    """Every run's final policy (``last.pt``) in every condition: one row per ended episode
    with :data:`~riskloco.studies.core.evaluate.EPISODE_COLUMNS` and ``condition``, ``part`` (the
    scenario within the condition), ``run``; ``policy`` is the run's member (so members
    that share an algorithm and alpha stay apart). World ids are unique within a condition
    and the same for every policy. ``env_cfg``: the nominal env the worlds derive from
    (default: the first run's training env); ``scenes``: :func:`eval_conditions`'.

    ``parts_dir``: each run's episodes are stored there as ``<run>.csv`` beside
    ``<run>.json``, what they depend on (:func:`eval_part_key`: the checkpoint's bytes, the
    protocol, the variant, the seed, the worlds and the env), as soon as the run is
    evaluated, and reused while all of it matches; so an evaluation stopped part-way
    resumes at the next run, and adding runs to a study evaluates only those. A part is
    keyed by the checkpoint's bytes, not its path: it stays valid where the run folder moves
    (its ``checkpoint`` column is the path of this evaluation)."""
    from riskloco.rl.checkpoint import load_policy

    pols = []
    for r in runs.itertuples():
        ck = _checkpoint(runs_dir / r.run)
        pols.append((r, load_policy(ck), str(ck)))
    env_cfg = pols[0][1].config.env if env_cfg is None else env_cfg
    conds = eval_conditions(env_cfg, proto, variant, seed, scenes=scenes)
    # every policy must fit the env it is judged on (one env built to read the sizes)
    probe = conds["nominal"][0][1]()
    try:
        sizes = (int(probe.num_obs), int(probe.num_actions))
    finally:
        if hasattr(probe, "close"):
            probe.close()
    for _r, pol, src in pols:
        check_policy_fits(pol, src, env_cfg.id, *sizes)
    steps_per_policy = sum(proto.num_steps * k for parts in conds.values() for *_, k in parts)
    bar = Progress(len(pols) * steps_per_policy, "risk study: evaluation", enabled=progress)
    frames = []
    for r, pol, src in pols:
        key = (
            None if parts_dir is None else eval_part_key(src, proto, variant, seed, conds, env_cfg)
        )
        df = None if key is None else _stored_part(parts_dir, r.run, key)
        if df is not None:
            df["checkpoint"] = src  # the part holds the bytes' digest, not where they lie
            bar.skip(steps_per_policy, f"{r.run}: reused {parts_dir / (r.run + '.csv')}")
        else:
            df = _evaluate_run(r, pol, src, conds, proto, bar)
            if key is not None:
                store_part(parts_dir / f"{r.run}.csv", parts_dir / f"{r.run}.json", key, df)
        frames.append(df)
    return pd.concat(frames, ignore_index=True)


def eval_part_key(
    checkpoint: str, proto: EvalProtocol, variant: str, seed: int, conds: dict, env_cfg: Any
) -> dict[str, Any]:
    """What one run's evaluation depends on, JSON-ready: the checkpoint's sha256 (its
    bytes, not its path or time), the protocol, the contact variant, the world seed, every
    condition's parts and world counts, and the nominal env config."""
    import hashlib
    from dataclasses import asdict, is_dataclass

    digest = hashlib.sha256(Path(checkpoint).read_bytes()).hexdigest()
    env = asdict(env_cfg) if is_dataclass(env_cfg) else repr(env_cfg)
    return json.loads(
        json.dumps(
            {
                "format": 1,
                "checkpoint_sha256": digest,
                "protocol": asdict(proto),
                "variant": variant,
                "seed": int(seed),
                "conditions": {
                    c: [[p, int(k)] for p, _m, k in parts] for c, parts in conds.items()
                },
                "env": env,
            },
            default=repr,
        )
    )


def _stored_part(parts_dir: Path, run: str, key: dict[str, Any]) -> pd.DataFrame | None:
    """The run's stored episodes when its key file matches ``key``; None otherwise (no
    part, another key, an unreadable file)."""
    cols = ("policy", "algo", "checkpoint", "condition", "part", "run")
    return load_part(parts_dir / f"{run}.csv", parts_dir / f"{run}.json", key, cols)


def _evaluate_run(
    r: Any, pol: Any, src: str, conds: dict, proto: EvalProtocol, bar: Progress
) -> pd.DataFrame:
    """One run's final policy in every condition (:func:`evaluate_runs`' rows)."""
    frames = []
    for cond, parts in conds.items():
        offset = 0
        for part, make, _k in parts:
            env = make()
            try:
                df = rollout_returns(
                    pol,
                    env,
                    proto.num_steps,
                    on_step=lambda k, w=f"{r.run} | {part}": bar.advance(k, w),
                    first_only=proto.first_only,
                )
                n_worlds = int(env.num_envs)
            finally:
                if hasattr(env, "close"):
                    env.close()
            df["world"] = df["world"] + offset
            offset += n_worlds
            df.insert(0, "scenario", cond)
            df.insert(0, "seed", int(r.seed))
            df.insert(0, "alpha", float(r.alpha))
            df.insert(0, "algo", r.algo)
            df.insert(0, "policy", str(r.member))
            df["checkpoint"] = src
            df = df.loc[:, list(EPISODE_COLUMNS)]
            df["part"] = part
            df["run"] = r.run
            frames.append(df)
        bar.finished(f"{r.run} | {cond}: done")
    return pd.concat(frames, ignore_index=True).rename(columns={"scenario": "condition"})


def summarize_conditions(
    eps: pd.DataFrame, n_boot: int, seed: int = 0, spawn_steps: int = 50
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Per member and condition the metrics with paired intervals, and every pair of
    members compared (paired by world, seed term across seeds); ``spawn_steps``: the
    spawn of the spawn-split fall shares."""
    rows, comps = [], []
    for cond, g in eps.groupby("condition", sort=False):
        reps = replicate(
            g.drop(columns=["condition"]),
            METRICS,
            n_boot=n_boot,
            seed=seed,
            spawn_steps=spawn_steps,
        )
        for p in reps.policies:
            row = {"condition": cond, "member": p, "seeds": reps.seeds[p], "worlds": reps.worlds}
            for m in METRICS:
                lo, hi = reps.interval(m, p)
                if m in SHARES:  # a share: the seed term must not leave [0, 1]
                    lo, hi = max(lo, 0.0), min(hi, 1.0)
                row[m], row[f"{m}_lo"], row[f"{m}_hi"] = reps.value(m, p), lo, hi
            rows.append(row)
        order = family_order(reps.policies)
        for i, a in enumerate(order):
            for b in order[i + 1 :]:
                for m in METRICS:
                    c = reps.compare(m, a, b)
                    comps.append(
                        {
                            "condition": cond,
                            "a": a,
                            "b": b,
                            "metric": m,
                            "difference": c.estimate,
                            "lo": c.lo,
                            "hi": c.hi,
                            "sign": c.sign,
                            "note": c.note,
                        }
                    )
    return pd.DataFrame(rows), pd.DataFrame(comps)


def tail_order(comps: pd.DataFrame, members: Sequence[str], metric: str = TAIL) -> pd.DataFrame:
    """Per condition: does ``metric`` order with alpha (smaller alpha better)? ``members``
    in family order (alpha ascending, PPO last). Verdict ``orders`` (every adjacent pair
    strictly, beyond the intervals), ``orders partly`` (some pairs ordered, the others tied),
    ``no order detected (all tied)``, ``does not order`` (some pair reversed: a larger alpha
    or PPO ahead beyond the interval)."""
    rows = []
    cols = ["condition", "verdict", "adjacent differences"]
    if comps.empty:  # one member: nothing to order
        return pd.DataFrame(columns=cols)
    for cond, g in comps[comps["metric"] == metric].groupby("condition", sort=False):
        signs = []
        for a, b in zip(members[:-1], members[1:]):
            r = g[(g["a"] == a) & (g["b"] == b)]
            if len(r):
                signs.append((a, b, int(r.iloc[0]["sign"]), r.iloc[0]))
        if not signs:
            continue
        if all(s == 1 for _, _, s, _ in signs):
            v = "orders"
        elif any(s == -1 for _, _, s, _ in signs):
            v = "does not order"
        elif all(s == 0 for _, _, s, _ in signs):
            v = "no order detected (all tied)"
        else:
            v = "orders partly"
        detail = "; ".join(
            f"{a} - {b} {fmt_ci(r['difference'], r['lo'], r['hi'])}" for a, b, _, r in signs
        )
        rows.append({"condition": cond, "verdict": v, "adjacent differences": detail})
    return pd.DataFrame(rows, columns=cols)


def family_members(specs: Sequence[RunSpec]) -> dict[str, list[str]]:
    """The families the lower tail is ordered within: each non-PPO family (its members by
    alpha ascending) with the PPO of its training distribution last. The default grid is
    one family, ``""``: alpha=0.05, alpha=0.25, PPO."""
    ppo = {s.dist: s.label for s in specs if s.algo == "ppo"}
    fams: dict[str, list[str]] = {}
    for s in specs:
        if s.algo != "ppo":
            fams.setdefault(s.family, [])
            if s.label not in fams[s.family]:
                fams[s.family].append(s.label)
    out = {}
    for fam, members in fams.items():
        dist = next(s.dist for s in specs if s.algo != "ppo" and s.family == fam)
        tail = [ppo[dist]] if dist in ppo else []
        out[fam] = family_order(members) + tail
    return out


def family_tail_order(comps: pd.DataFrame, specs: Sequence[RunSpec]) -> pd.DataFrame:
    """:func:`tail_order` within each family (:func:`family_members`); a ``family`` column
    first when there is more than one."""
    fams = family_members(specs)
    if len(fams) <= 1:
        members = next(iter(fams.values()), [])
        return tail_order(comps, members)
    frames = []
    for fam, members in fams.items():
        t = tail_order(comps, members)
        if len(t):
            t.insert(0, "family", fam)
            frames.append(t)
    return pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()


#: the screen's rule, stated before it runs (docs/risk.md 'Screen')
SCREEN_METRIC = "cvar_0.1"
SCREEN_NOMINAL_SHARE = 0.10  # the nominal mean within 10% of PPO's
SCREEN_SPAWN_POINTS = 0.01  # spawn falls within 1 point (of episodes) of PPO's


def screen_scores(
    eps: pd.DataFrame,
    specs: Sequence[RunSpec],
    n_boot: int,
    spawn_steps: int,
    seed: int = 0,
    world_reps: dict | None = None,
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """The screen's score of every member against the PPO of its own training distribution
    (and of PPO on a perturbed distribution against PPO on the nominal one: what the
    randomisation alone buys).

    Score: the mean over the worlds (every part of every condition but 'nominal': the
    paper's eight and, with scenes, ramp and grass) of the paired CVaR_0.1 difference of
    episode return, member - reference, with a 95% interval from the same bootstrap
    replicates averaged over the worlds. Guards, on the nominal worlds: the mean return at
    least (1 - 0.10) x the reference's (|.| for a negative one), and the share of episodes that
    fell within ``spawn_steps`` of a reset at most 0.01 above the reference's. ``eligible`` =
    both guards hold; the winner is the eligible member with the highest score.

    Args: eps: :func:`evaluate_runs`' episodes; specs; n_boot; spawn_steps; seed;
    world_reps: :func:`world_replicates` of ``eps`` (computed here when None).
    Returns: (scores: one row per member, best first; worlds: one row per member and world).
    """
    spec_of = {sp.label: sp for sp in specs}
    pairs = _screen_pairs(specs)
    if world_reps is None:
        world_reps = world_replicates(eps, n_boot, seed, spawn_steps)
    pw, reps_diff = _screen_world_differences(world_reps, pairs)
    nom = eps[eps["condition"] == "nominal"]
    mean = nom.groupby("policy")["return"].mean()
    spawn = (
        (nom["terminated"].astype(bool) & (nom["length"] <= spawn_steps))
        .groupby(nom["policy"])
        .mean()
    )
    rows = []
    for a, b in pairs:
        d = pw[(pw["member"] == a) & (pw["reference"] == b)] if len(pw) else pw
        if reps_diff[(a, b)]:
            avg = np.nanmean(np.stack(reps_diff[(a, b)]), axis=0)
            lo, hi = np.nanpercentile(avg, [2.5, 97.5])
        else:
            lo = hi = float("nan")
        m_a, m_b = float(mean.get(a, np.nan)), float(mean.get(b, np.nan))
        s_a, s_b = float(spawn.get(a, np.nan)), float(spawn.get(b, np.nan))
        nominal_ok = bool(m_a >= m_b - SCREEN_NOMINAL_SHARE * abs(m_b))
        spawn_ok = bool(s_a <= s_b + SCREEN_SPAWN_POINTS)
        rows.append(
            {
                "member": a,
                "family": spec_of[a].family if a in spec_of else "",
                "alpha": spec_of[a].alpha if a in spec_of else float("nan"),
                "reference": b,
                "score": float(d["difference"].mean()) if len(d) else float("nan"),
                "lo": float(lo),
                "hi": float(hi),
                "worlds": int(len(d)),
                "nominal_mean": m_a,
                "reference_nominal_mean": m_b,
                "spawn_fall_share": s_a,
                "reference_spawn_fall_share": s_b,
                "nominal_ok": nominal_ok,
                "spawn_ok": spawn_ok,
                "eligible": nominal_ok and spawn_ok,
            }
        )
    scores = pd.DataFrame(rows)
    if len(scores):
        scores = scores.sort_values(
            ["eligible", "score"], ascending=[False, False], kind="stable"
        ).reset_index(drop=True)
    return scores, pw


def _screen_pairs(specs: Sequence[RunSpec]) -> list[tuple[str, str]]:
    """(member, reference) pairs: each member against the PPO of its training distribution,
    and PPO on another distribution against PPO on the nominal one."""
    ppo = {s.dist: s.label for s in specs if s.algo == "ppo"}
    pairs: list[tuple[str, str]] = []
    for sp in specs:
        if sp.algo == "ppo":
            ref = ppo.get("nominal") if sp.dist != "nominal" else None
        else:
            ref = ppo.get(sp.dist)
        if ref is not None and (sp.label, ref) not in pairs:
            pairs.append((sp.label, ref))
    return pairs


def world_replicates(eps: pd.DataFrame, n_boot: int, seed: int, spawn_steps: int) -> dict:
    """``{(condition, part): Replicates}``: every world's bootstrap replicates of the
    :data:`FRONTIER_METRICS` (which hold the score's :data:`SCREEN_METRIC`), drawn once for
    the score and the frontier (the resampling does not depend on the metrics asked for, so
    CVaR_0.1's replicates are those of a call that asks for it alone). Each world draws from a
    stream of its own (``seed`` + its index): with one stream for all, every world got the
    same multinomial weights and seed-term draws, and the score's interval summed correlated
    terms (issue 31; the screen's committed intervals predate this)."""
    out = {}
    parts = eps[["condition", "part"]].drop_duplicates().itertuples(index=False)
    for i, (cond, part) in enumerate(parts):
        g = eps[(eps["condition"] == cond) & (eps["part"] == part)]
        out[(cond, part)] = replicate(
            g.drop(columns=["condition"]),
            FRONTIER_METRICS,
            n_boot=n_boot,
            seed=seed + i,
            spawn_steps=spawn_steps,
        )
    return out


def _screen_world_differences(
    world_reps: dict, pairs: list[tuple[str, str]]
) -> tuple[pd.DataFrame, dict[tuple[str, str], list[np.ndarray]]]:
    """Per world (every part of every condition but 'nominal'), each pair's paired
    difference of :data:`SCREEN_METRIC` (one row per pair and world) and its bootstrap
    replicates ``{pair: [[n_boot] per world]}``."""
    per_world, reps_diff = [], {pair: [] for pair in pairs}
    for (cond, part), reps in world_reps.items():
        if cond == "nominal":
            continue
        for a, b in pairs:
            if a not in reps.policies or b not in reps.policies:
                continue
            c = reps.compare(SCREEN_METRIC, a, b)
            r = reps.reps[SCREEN_METRIC]
            reps_diff[(a, b)].append(r[:, reps.policies.index(a)] - r[:, reps.policies.index(b)])
            per_world.append(
                {"member": a, "reference": b, "condition": cond, "world": part,
                 "difference": c.estimate, "lo": c.lo, "hi": c.hi}
            )  # fmt: skip
    return pd.DataFrame(per_world), reps_diff


#: what the frontier reports per world: the return's mean and tail, and the falls, split
FRONTIER_METRICS = ("mean", "cvar_0.1", "fall_rate", "spawn_fall_rate", "walk_fall_rate")
#: metrics where lower is better (the falls: the shares)
_LOWER_BETTER = SHARES


def screen_frontier(
    eps: pd.DataFrame,
    specs: Sequence[RunSpec],
    n_boot: int,
    spawn_steps: int,
    seed: int = 0,
    world_reps: dict | None = None,
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """What each screened member costs at nominal and buys in the shifted worlds, against
    the PPO of its training distribution (the pairs of :func:`screen_scores`): the frontier
    the screen reports beside its decision.

    Per world (the nominal one too) and metric of :data:`FRONTIER_METRICS`: the paired
    difference member - reference with its 95% interval, ``better``/``worse`` when the
    interval excludes 0 in the member's favour / against it (falls: lower is better).
    Per member: the nominal mean's difference and its share of the reference's, the mean
    over the shifted worlds of the fall-rate differences (all falls, spawn falls, falls
    once walking; intervals from the worlds' replicates averaged like the score), and how
    many of the paper's eight worlds and of the scenes the member is better / worse in,
    by CVaR_0.1 or fall rate beyond the interval.

    ``world_reps``: :func:`world_replicates` of ``eps`` (computed here when None).

    Returns: (frontier: one row per member; per_world: one row per member, world, metric).
    """
    pairs = _screen_pairs(specs)
    if world_reps is None:
        world_reps = world_replicates(eps, n_boot, seed, spawn_steps)
    rows, reps_of = [], {(pair, m): [] for pair in pairs for m in _LOWER_BETTER}
    for (cond, part), reps in world_reps.items():
        for a, b in pairs:
            if a not in reps.policies or b not in reps.policies:
                continue
            for m in FRONTIER_METRICS:
                c = reps.compare(m, a, b)
                up, down = bool(c.lo > 0), bool(c.hi < 0)  # beyond the interval
                better, worse = (down, up) if m in _LOWER_BETTER else (up, down)
                rows.append(
                    {"member": a, "reference": b, "condition": cond, "world": part,
                     "metric": m, "difference": c.estimate, "lo": c.lo, "hi": c.hi,
                     "better": better, "worse": worse}
                )  # fmt: skip
                if cond != "nominal" and m in _LOWER_BETTER:
                    r = reps.reps[m]
                    i, j = reps.policies.index(a), reps.policies.index(b)
                    reps_of[((a, b), m)].append(r[:, i] - r[:, j])
    pw = pd.DataFrame(rows)
    front = _frontier_rows(pw, pairs, reps_of)
    if len(front):
        by_seed = _frontier_by_seed(eps, pairs)
        front = front.merge(by_seed, on=["member", "reference"], how="left")
    return front, pw


def _frontier_by_seed(eps: pd.DataFrame, pairs: list[tuple[str, str]]) -> pd.DataFrame:
    """Per pair, each training seed's point estimates (member seed k - reference seed k):
    the nominal mean return and the shifted worlds' mean fall-rate difference, as text
    (``"s0 -0.61, s1 -4.05"``): with two seeds the pooled interval's seed term is wide, and
    whether the seeds agree in direction is what a reader can still see."""
    g = eps.groupby(["policy", "seed", "condition", "part"], sort=False)
    cell = g.agg(mean=("return", "mean"), fall=("terminated", "mean")).reset_index()
    rows = []
    for a, b in pairs:
        ca, cb = cell[cell["policy"] == a], cell[cell["policy"] == b]
        both = ca.merge(cb, on=["seed", "condition", "part"], suffixes=("_a", "_b"))
        nom, nfall = [], []
        for sd, x in both.groupby("seed", sort=True):
            n = x[x["condition"] == "nominal"]
            sh = x[x["condition"] != "nominal"]
            if len(n):
                nom.append(f"s{sd} {float(n['mean_a'].iloc[0] - n['mean_b'].iloc[0]):+.2f}")
            if len(sh):
                nfall.append(f"s{sd} {100 * float((sh['fall_a'] - sh['fall_b']).mean()):+.1f}")
        rows.append(
            {"member": a, "reference": b, "nominal_mean_diff_by_seed": ", ".join(nom),
             "fall_points_by_seed": ", ".join(nfall)}
        )  # fmt: skip
    return pd.DataFrame(rows)


def _frontier_rows(pw: pd.DataFrame, pairs: list[tuple[str, str]], reps_of: dict) -> pd.DataFrame:
    """:func:`screen_frontier`'s per-member table from its per-world rows."""
    out = []
    for a, b in pairs:
        d = pw[(pw["member"] == a) & (pw["reference"] == b)] if len(pw) else pw
        if d.empty:
            continue
        nom = d[(d["condition"] == "nominal") & (d["metric"] == "mean")]
        row: dict[str, Any] = {"member": a, "reference": b}
        if len(nom):
            n = nom.iloc[0]
            row.update(nominal_mean_diff=n["difference"], nominal_lo=n["lo"], nominal_hi=n["hi"])
        shifted = d[d["condition"] != "nominal"]
        for m in _LOWER_BETTER:
            x = shifted[shifted["metric"] == m]["difference"]
            reps = reps_of.get(((a, b), m)) or []
            lo = hi = float("nan")
            if reps:  # a share's difference lies in [-1, 1] (the seed term can overshoot)
                lo, hi = np.nanpercentile(np.nanmean(np.stack(reps), axis=0), [2.5, 97.5])
                lo, hi = max(float(lo), -1.0), min(float(hi), 1.0)
            row.update({f"{m}_diff": float(x.mean()), f"{m}_lo": float(lo), f"{m}_hi": float(hi)})
        for label, cond in (("paper_worlds", "perturbed"), ("scenes", "scenes")):
            w = d[(d["condition"] == cond) & d["metric"].isin(["cvar_0.1", "fall_rate"])]
            row[f"{label}_better"] = int(w[w["better"]]["world"].nunique())
            row[f"{label}_worse"] = int(w[w["worse"]]["world"].nunique())
        out.append(row)
    return pd.DataFrame(out)


def screen_decision(scores: pd.DataFrame) -> tuple[str | None, str]:
    """The screen's decision (docs/risk.md 'Screen') on :func:`screen_scores`' table:
    ``(winning family or None, the reason in words)``.

    A risk-aware family (a candidate on a training distribution) qualifies when its best
    member is eligible with a score whose interval lies above 0 and every other member of it
    is eligible with a score not below 0 beyond its interval (hi >= 0). The winner is the
    qualifying family whose best member scores highest."""
    if scores.empty:
        return None, "no member was scored"
    risky = scores[~scores["member"].str.startswith("PPO")]
    best: tuple[float, str] | None = None
    for fam, g in risky.groupby("family", sort=False):
        g = g.sort_values("score", ascending=False)
        top, rest = g.iloc[0], g.iloc[1:]
        ok = bool(top["eligible"]) and top["lo"] > 0
        ok = ok and bool(rest["eligible"].all()) and bool((rest["hi"] >= 0).all())
        if ok and (best is None or top["score"] > best[0]):
            best = (float(top["score"]), str(fam))
    if best is None:
        return None, (
            "no candidate qualifies (an eligible member with a score above 0 beyond its "
            "interval, and its other alphas eligible and not below 0): the default stays the "
            "paper's estimator"
        )
    fam = best[1] or "paper"
    return best[1], f"{fam} (best member's score {best[0]:.3f})"


def _screen_section(scores: pd.DataFrame, pw: pd.DataFrame, study: RiskStudy) -> list[str]:
    lines = [
        "## Screen (issue #21): the score stated in advance",
        "",
        f"Score = the mean over the worlds of the paired CVaR_0.1 difference of episode return, "
        f"member - the PPO of its own training distribution (PPO on a perturbed distribution: "
        f"against PPO on the nominal one, the randomisation's share). A member is eligible when "
        f"its nominal mean return is at least {1 - SCREEN_NOMINAL_SHARE:.0%} of the reference's "
        f"and its share of spawn falls (a fall within {study.spawn_steps} control steps of a "
        f"reset) at most {SCREEN_SPAWN_POINTS:.0%} above the reference's. A candidate wins when "
        "its best member is eligible with an interval above 0 and its other alphas are eligible "
        "and not below 0 (docs/risk.md 'Screen'); every member is listed, the losers included.",
        "",
    ]
    if scores.empty:
        return lines + ["_(no member has a reference PPO on its training distribution)_", ""]
    t = scores.assign(
        score=[fmt_ci(v, lo, hi) for v, lo, hi in zip(scores["score"], scores["lo"], scores["hi"])]
    ).drop(columns=["lo", "hi"])
    lines += [markdown_table(t), ""]
    winner, why = screen_decision(scores)
    lines += [f"**Winner: {why}.**" if winner is not None else f"**No winner: {why}.**", ""]
    if len(pw):
        d = pw.assign(
            difference=[
                fmt_ci(v, lo, hi) for v, lo, hi in zip(pw["difference"], pw["lo"], pw["hi"])
            ]
        ).drop(columns=["lo", "hi"])
        lines += ["Per world (`risk_screen_worlds.csv`):", "", markdown_table(d), ""]
    return lines


def _frontier_section(front: pd.DataFrame) -> list[str]:
    """The frontier: each member's nominal cost against what it buys in the shifted worlds."""
    lines = [
        "### Frontier: the nominal cost against the tail and the falls",
        "",
        "Member - the PPO of its training distribution, 95% paired intervals: the nominal mean "
        "return; over the ten shifted worlds (eight + ramp + grass) the mean difference of the "
        "fall rate, of the spawn falls (within 1 s of the episode's start) and of the falls "
        "once walking; and in how many of the eight worlds and of the two scenes the member is "
        "better / worse beyond the interval in CVaR_0.1 or fall rate (`risk_screen_frontier.csv`, "
        "per world and metric: `risk_screen_frontier_worlds.csv`; figure "
        "`risk_screen_frontier.png`). Per seed: each training seed's point estimates "
        "(member seed k - its PPO seed k), which show whether the seeds agree in direction "
        "where the pooled interval's seed term is wide.",
        "",
    ]
    if front.empty:
        return lines + ["_(no member has a reference)_", ""]

    def ci(col: str, pct: bool = False) -> list[str]:
        k = 100.0 if pct else 1.0
        v, lo, hi = (front[f"{col}_{x}"] for x in ("diff", "lo", "hi"))
        return [fmt_ci(k * a, k * b, k * c) for a, b, c in zip(v, lo, hi)]

    t = pd.DataFrame(
        {
            "member": front["member"],
            "reference": front["reference"],
            "nominal mean": [
                fmt_ci(v, lo, hi)
                for v, lo, hi in zip(
                    front["nominal_mean_diff"], front["nominal_lo"], front["nominal_hi"]
                )
            ],
            "falls (points)": ci("fall_rate", True),
            "spawn falls (points)": ci("spawn_fall_rate", True),
            "falls once walking (points)": ci("walk_fall_rate", True),
            "nominal mean, per seed": front.get("nominal_mean_diff_by_seed", ""),
            "falls (points), per seed": front.get("fall_points_by_seed", ""),
            "8 worlds better / worse": [
                f"{b} / {w}"
                for b, w in zip(front["paper_worlds_better"], front["paper_worlds_worse"])
            ],
            "scenes better / worse": [
                f"{b} / {w}" for b, w in zip(front["scenes_better"], front["scenes_worse"])
            ],
        }
    )
    return lines + [markdown_table(t), ""]


def plot_frontier(scores: pd.DataFrame, front: pd.DataFrame, stem: Path) -> list[Path]:
    """Each screened member: the nominal mean's difference to its PPO (x) against the score
    (left) and the shifted worlds' fall-rate difference (right), 95% intervals."""
    from matplotlib import colormaps
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    f = front.merge(scores[["member", "score", "lo", "hi"]], on="member", how="left")
    fig = Figure(figsize=(11.0, 4.2))
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, 2)
    cmap = colormaps["tab20"]
    x = f["nominal_mean_diff"].to_numpy(float)
    xerr = np.vstack([x - f["nominal_lo"].to_numpy(float), f["nominal_hi"].to_numpy(float) - x])
    for ax, (col, lo, hi, k, title) in zip(
        axes,
        (
            ("score", "lo", "hi", 1.0, "score: mean paired CVaR$_{0.1}$ difference"),
            (
                "fall_rate_diff",
                "fall_rate_lo",
                "fall_rate_hi",
                100.0,
                "fall-rate difference (points)",
            ),
        ),
    ):
        y = k * f[col].to_numpy(float)
        yerr = np.vstack([y - k * f[lo].to_numpy(float), k * f[hi].to_numpy(float) - y])
        for i, m in enumerate(f["member"]):
            ax.errorbar(x[i], y[i], xerr=np.nan_to_num(xerr[:, i : i + 1]),
                        yerr=np.nan_to_num(yerr[:, i : i + 1]), marker="os^Dv<>P"[i % 8],
                        capsize=3, color=cmap(i % 20), label=m.replace("alpha=", "α="))  # fmt: skip
        ax.axhline(0.0, color="k", lw=0.8)
        ax.axvline(0.0, color="k", lw=0.8)
        ax.set_xlabel("nominal mean return: member - its PPO")
        ax.set_title(title, fontsize=10)
        ax.grid(alpha=0.3)
    axes[1].legend(fontsize=6, loc="center left", bbox_to_anchor=(1.02, 0.5))
    fig.suptitle(
        "Screen frontier: what each member costs at nominal and buys when the world shifts"
    )
    fig.tight_layout()
    return save_figure(fig, stem)


# --------------------------------------------------------------------------- training


def _dtilde_col(df: pd.DataFrame, a: float) -> str | None:
    for c in (f"dtilde_cvar_{a:g}", f"risk/dtilde_cvar_{a:g}"):
        if c in df.columns and df[c].notna().any():
            return c
    return None


def dtilde_curves(
    runs: pd.DataFrame, runs_dir: Path, points: int = 40
) -> tuple[pd.DataFrame, pd.DataFrame, list[str]]:
    """CVaR of D~ over training from each run's metrics.csv: the curve per member (mean
    over seeds and a t interval on a common env-step grid), the final value per run (mean
    over the last 10% of iterations), and notes on what was absent."""
    notes: list[str] = []
    finals, series = [], []
    for r in runs.itertuples():
        f = runs_dir / r.run / "metrics.csv"
        if not f.is_file():
            notes.append(f"{r.run}: no metrics.csv")
            continue
        m = pd.read_csv(f)
        row = {"run": r.run, "member": r.member, "seed": r.seed}
        for a in DTILDE_LEVELS:
            col = _dtilde_col(m, a)
            key = f"dtilde_cvar_{a:g}"
            if col is None:
                notes.append(f"{r.run}: metrics.csv has no {key} column (or only NaN)")
                row[key] = float("nan")
                continue
            s = m[["env_steps", col]].dropna()
            k = max(1, int(len(s) * 0.1))
            row[key] = float(s[col].iloc[-k:].mean())
            series.append(
                s.assign(member=r.member, seed=r.seed, level=key).rename(columns={col: "value"})
            )
        for c in MECHANISM_COLUMNS:
            if c in m.columns and m[c].notna().any():
                k = max(1, int(m[c].notna().sum() * 0.1))
                row[c] = float(m[c].dropna().iloc[-k:].mean())
        finals.append(row)
    curves = []
    if series:
        allser = pd.concat(series, ignore_index=True)
        for (member, level), g in allser.groupby(["member", "level"], sort=False):
            hi = g.groupby("seed")["env_steps"].max().min()
            grid = np.linspace(0, hi, points)
            ys = [
                np.interp(grid, s["env_steps"], s["value"].rolling(5, min_periods=1).mean())
                for _, s in g.groupby("seed")
            ]
            y = np.stack(ys)
            for i, x in enumerate(grid):
                mval, lo, hi_ = t_interval(y[:, i])
                curves.append(
                    {
                        "member": member,
                        "level": level,
                        "env_steps": x,
                        "mean": mval,
                        "lo": lo,
                        "hi": hi_,
                        "seeds": len(ys),
                    }
                )
    return pd.DataFrame(curves), pd.DataFrame(finals), notes


def _dtilde_comparisons(finals: pd.DataFrame) -> pd.DataFrame:
    rows = []
    if finals.empty:
        return pd.DataFrame()
    members = family_order(finals["member"])
    for level in (f"dtilde_cvar_{a:g}" for a in DTILDE_LEVELS):
        if level not in finals.columns:
            continue
        for m in members:
            if m == "PPO":
                continue
            a = finals.loc[finals["member"] == m, level].dropna().to_numpy()
            b = finals.loc[finals["member"] == "PPO", level].dropna().to_numpy()
            est, lo, hi, _ = welch_interval(a, b)
            rows.append(
                {"level": level, "member": m, "vs": "PPO", "difference": est, "lo": lo, "hi": hi}
            )
    return pd.DataFrame(rows)


# ----------------------------------------------------------------------------- report


def _alpha_of(member: str) -> float:
    return 1.0 if member == "PPO" else float(member.split("=", 1)[1])


def plot_tail(summary: pd.DataFrame, finals: pd.DataFrame, stem: Path) -> list[Path]:
    """The lower tail against alpha: CVaR_0.1 and mean of episode return per condition
    (95% paired intervals) and the final CVaR of D~ over training (t over seeds)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    has_d = not finals.empty and any(
        f"dtilde_cvar_{a:g}" in finals.columns and finals[f"dtilde_cvar_{a:g}"].notna().any()
        for a in DTILDE_LEVELS
    )
    ncol = 3 if has_d else 2
    fig = Figure(figsize=(4.3 * ncol, 3.4))
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, ncol, squeeze=False)[0]
    members = family_order(summary["member"])
    xs = {m: i for i, m in enumerate(members)}
    labels = [m.replace("alpha=", "α=") + (" (α=1)" if m == "PPO" else "") for m in members]
    for ax, metric, title in (
        (axes[0], TAIL, "CVaR$_{0.1}$ of episode return"),
        (axes[1], "mean", "mean episode return"),
    ):
        for j, (cond, g) in enumerate(summary.groupby("condition", sort=False)):
            g = g.set_index("member").reindex(members)
            x = np.array([xs[m] for m in members]) + (j - 0.5) * 0.12
            y = g[metric].to_numpy(dtype=float)
            err = np.vstack(
                [y - g[f"{metric}_lo"].to_numpy(float), g[f"{metric}_hi"].to_numpy(float) - y]
            )
            ax.errorbar(x, y, yerr=np.nan_to_num(err), marker="o", capsize=3, label=cond)
        ax.set_xticks(range(len(members)))
        ax.set_xticklabels(labels, fontsize=8)
        ax.set_xlabel("risk level (smaller = more risk-averse)")
        ax.set_title(title, fontsize=10)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    if has_d:
        ax = axes[2]
        for a in DTILDE_LEVELS:
            key = f"dtilde_cvar_{a:g}"
            if key not in finals.columns:
                continue
            ys, los, his = [], [], []
            for m in members:
                v = finals.loc[finals["member"] == m, key].dropna().to_numpy()
                mv, lo, hi = t_interval(v)
                ys.append(mv)
                los.append(mv - lo if np.isfinite(lo) else 0.0)
                his.append(hi - mv if np.isfinite(hi) else 0.0)
            ax.errorbar(
                range(len(members)),
                ys,
                yerr=[los, his],
                marker="s",
                capsize=3,
                label=f"CVaR$_{{{a:g}}}$ of D~",
            )
        ax.set_xticks(range(len(members)))
        ax.set_xticklabels(labels, fontsize=8)
        ax.set_title("D~ at the end of training (t over seeds)", fontsize=10)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle("Dose response: the lower tail against alpha (95% intervals)")
    fig.tight_layout()
    return save_figure(fig, stem)


def _report(
    study: RiskStudy,
    runs: pd.DataFrame,
    proto: EvalProtocol,
    summary: pd.DataFrame,
    comps: pd.DataFrame,
    order: pd.DataFrame,
    curves: pd.DataFrame,
    finals: pd.DataFrame,
    dcomp: pd.DataFrame,
    notes: list[str],
    env_id: str,
    screen: list[str] | None = None,
    not_run: Sequence[str] = (),
) -> str:
    """The study's Markdown report, section by section."""
    members = family_order(summary["member"])
    lines = _report_header(study, runs, proto, env_id, members)
    if not_run:
        lines[2:2] = [
            f"**Interim: {len(not_run)} run(s) of the grid were not finished and are left out "
            f"(`--unfinished skip`): {', '.join(not_run)}.** Members with fewer seeds than "
            "the grid's have intervals from the seeds they have.",
            "",
        ]
    lines += _finding_section(order, finals)
    lines += screen or []
    lines += _final_policies_section(summary, members)
    lines += _comparisons_section(comps)
    lines += _dtilde_section(curves, finals, dcomp, notes)
    lines += ["![lower tail against alpha](risk_tail.png)", ""]
    return "\n".join(lines)


def _report_header(
    study: RiskStudy, runs: pd.DataFrame, proto: EvalProtocol, env_id: str, members: list[str]
) -> list[str]:
    """Title, what was trained and evaluated, the interval rule and the runs table."""
    spread = runs["env_steps"].max() - runs["env_steps"].min()
    return [
        "# Dose response: does the CVaR level shape the policy?",
        "",
        f"Members: {', '.join(members)}; {study.seeds} seed(s) each; budget {study.steps:,} env "
        f"steps per run on `{env_id}` (runs at {runs['env_steps'].min():,}"
        + (f" to {runs['env_steps'].max():,}" if spread else "")
        + " env steps). Final policies evaluated with "
        f"{proto.describe()}, contact variant `{study.variant}`, eval seed {study.eval_seed}: "
        "every policy met the same worlds.",
        "",
        "Intervals are 95%: for the final policies paired (worlds resampled jointly for every",
        "policy, with a Student t seed term across seeds); for training curves a t interval",
        "over seeds, and Welch intervals for differences at the end of training (trainings",
        "share no worlds)."
        + (
            " With one seed per member the intervals cover world-to-world variation only,"
            " not seed-to-seed: they say nothing about another training run."
            if study.seeds < 2
            else ""
        ),
        "",
        "## Runs",
        "",
        markdown_table(runs),
        "",
    ]


def _finding_section(order: pd.DataFrame, finals: pd.DataFrame) -> list[str]:
    """Whether the lower tail orders with alpha; where it does not, the mechanism's logs."""
    lines = [
        "## Finding: does the lower tail order with alpha?",
        "",
        "CVaR_0.1 of the episode return; smaller alpha should be at least as good. Verdicts:",
        "`orders` = each smaller alpha ahead of the next larger one beyond the interval,",
        "`orders partly` = some adjacent pairs ordered, the rest tied, `no order detected (all",
        "tied)`, `does not order` = a larger alpha (or PPO) ahead beyond the interval.",
        "",
        markdown_table(order) if len(order) else "_(no comparison possible: one member only)_",
        "",
    ]
    if len(order) and (order["verdict"] != "orders").any():
        lines += [
            "**The lower tail does not order with alpha in every condition: that is the",
            "finding.** The risk mechanism's logs at the end of training (mean over the last",
            "10% of iterations, per run) show what the constraint was doing:",
            "",
        ]
        cols = [c for c in ("run", "member", *MECHANISM_COLUMNS) if c in finals.columns]
        mech = finals.loc[:, cols] if len(cols) > 2 else pd.DataFrame()
        lines += [
            markdown_table(mech) if len(mech) else "_(metrics.csv has no risk-mechanism columns)_",
            "",
        ]
    return lines


def _final_policies_section(summary: pd.DataFrame, members: list[str]) -> list[str]:
    """Each condition's table of the final policies' metrics with their intervals."""
    lines = ["## Final policies", ""]
    for cond, g in summary.groupby("condition", sort=False):
        g = g.set_index("member").reindex(members).reset_index()
        t = pd.DataFrame(
            {
                "member": g["member"],
                "seeds": g["seeds"],
                **{
                    m: [fmt_ci(v, lo, hi) for v, lo, hi in zip(g[m], g[f"{m}_lo"], g[f"{m}_hi"])]
                    for m in METRICS
                },
            }
        )
        lines += [f"### {cond} ({int(g['worlds'].iloc[0])} worlds)", "", markdown_table(t), ""]
    return lines


def _comparisons_section(comps: pd.DataFrame) -> list[str]:
    """Every pair of members, each metric, with its paired interval and verdict."""
    lines = ["## Paired differences between members", ""]
    if len(comps):
        c = comps.assign(
            difference=[
                fmt_ci(d, lo, hi)
                for d, lo, hi in zip(comps["difference"], comps["lo"], comps["hi"])
            ],
            verdict=[
                "tie" if s == 0 else (f"{a} ahead" if (s > 0) != (m in SHARES) else f"{b} ahead")
                for s, a, b, m in zip(comps["sign"], comps["a"], comps["b"], comps["metric"])
            ],
        ).loc[:, ["condition", "a", "b", "metric", "difference", "verdict", "note"]]
        lines += [
            "Difference = a - b (for the fall shares lower is better; spawn_fall_rate: falls "
            "within 1 s of an episode's start, walk_fall_rate: later falls of the episodes "
            "that lived past it).",
            "",
            markdown_table(c),
            "",
        ]
    return lines


def _dtilde_section(
    curves: pd.DataFrame, finals: pd.DataFrame, dcomp: pd.DataFrame, notes: list[str]
) -> list[str]:
    """CVaR of D~ at the end of training, each member against PPO."""
    lines = ["## CVaR of D~ over training", ""]
    if curves.empty:
        return lines + ["_(absent: " + ("; ".join(notes) or "no metrics") + ")_", ""]
    want = ("run", "member", "dtilde_cvar_0.05", "dtilde_cvar_0.25")
    tab = finals.loc[:, [c for c in want if c in finals.columns]]
    lines += [
        "At the end of training (mean over the last 10% of iterations):",
        "",
        markdown_table(tab),
        "",
    ]
    if len(dcomp):
        d = dcomp.assign(
            difference=[
                fmt_ci(x, lo, hi)
                for x, lo, hi in zip(dcomp["difference"], dcomp["lo"], dcomp["hi"])
            ]
        ).loc[:, ["level", "member", "vs", "difference"]]
        lines += ["Member minus PPO (Welch over seeds):", "", markdown_table(d), ""]
    if notes:
        lines += ["Notes: " + "; ".join(notes) + ".", ""]
    lines += [
        "Curves: `risk_dtilde_curves.csv` (mean and t interval over seeds per env step).",
        "",
    ]
    return lines


def run(cfg: RiskStudy) -> dict[str, Path]:
    """The dose-response study: PPO and CVaR-PPO at several alphas on equal budgets and the
    same worlds; does the lower tail order with alpha?"""
    run_specs(cfg.alphas, cfg.seeds)  # repeated alphas: before the folder is locked
    check_output_dir(cfg.out)
    with output_lock(cfg.out, label="riskloco study risk"):
        return run_risk_study(cfg)


def run_risk_study(
    study: RiskStudy,
    base: Any | None = None,
    protocol: str | EvalProtocol | None = None,
    progress: bool = True,
) -> dict[str, Path]:
    """Run the study (module docstring): train what is missing, evaluate every final policy
    on the same worlds, write ``risk_runs.csv``, ``risk_episodes.csv``,
    ``risk_summary.csv``, ``risk_comparisons.csv``, ``risk_order.csv``,
    ``risk_dtilde_curves.csv``, ``risk_dtilde_final.csv``, ``risk_tail.png``/``.svg`` and
    ``risk.md`` into ``study.out`` (with ``screen``: ``risk_screen.csv``,
    ``risk_screen_worlds.csv``, ``risk_screen_frontier.csv``,
    ``risk_screen_frontier_worlds.csv`` and ``risk_screen_frontier.png``/``.svg`` too).
    Returns the paths by kind.

    ``base``: the TrainConfig the missing runs start from (default: the Go2 task with
    ``study.num_envs`` worlds, everything else at its defaults, as ``riskloco train`` has
    it); ``protocol`` overrides ``study.protocol`` (e.g. a tiny :class:`EvalProtocol`).
    Every input is checked before any training or simulation.
    """
    from riskloco.rl.config import Go2EnvConfig, TrainConfig

    specs = run_specs(
        study.alphas, study.seeds, study.candidates, study.train_dists, study.lam_maxes
    )
    check_count("--steps", study.steps)
    if study.n_boot < 100:
        raise ValueError(f"--n-boot must be >= 100, got {study.n_boot}")
    proto = get_protocol(protocol or study.protocol)
    out = check_out_dir(study.out)
    runs_dir = out / "runs" if study.runs is None else Path(study.runs)
    if base is None:
        base = TrainConfig(env=Go2EnvConfig(num_envs=study.num_envs), total_steps=study.steps)
    base = replace(base, total_steps=study.steps)
    base.validate()
    runs = train_runs(
        specs,
        runs_dir,
        study.steps,
        base,
        train=study.train,
        progress=progress,
        strict=study.screen,
        records=None if study.records is None else Path(study.records),
        skip_unfinished=study.unfinished == "skip",
    )
    if runs.empty:
        raise ValueError(f"no run of the study is finished in {runs_dir}: nothing to evaluate")
    not_run = [s.name for s in specs if s.name not in set(runs["run"])]
    specs = [s for s in specs if s.name in set(runs["run"])]
    paths: dict[str, Path] = {"runs": atomic_write_csv(runs, out / "risk_runs.csv")}
    eps = evaluate_runs(
        runs,
        runs_dir,
        proto,
        study.variant,
        study.eval_seed,
        progress,
        env_cfg=base.env,
        scenes=study.screen,
        parts_dir=out / "eval_parts",
    )
    paths["episodes"] = atomic_write_csv(eps, out / "risk_episodes.csv")
    written, order = _summarise_and_write(
        study, specs, runs, runs_dir, eps, proto, base, out, not_run
    )
    paths.update(written)
    if progress:
        for r in order.to_dict("records"):
            fam = f" [{r['family']}]" if r.get("family") else ""
            print(
                f"[risk study]{fam} {r['condition']}: the lower tail {r['verdict']} with alpha "
                f"({r['adjacent differences']})"
            )
        print(f"[risk study] report: {paths['report']}")
    return paths


def per_run_metrics(eps: pd.DataFrame) -> pd.DataFrame:
    """Per condition and run (one training seed of one member): episodes, mean return,
    CVaR_0.1 and fall rate, rounded to 4 digits (``risk_per_seed.csv``). The study's tables
    pool the seeds with a t term across them; this shows whether the seeds agree in
    direction."""
    import torch

    from riskloco.rl.risk import cvar

    rows = []
    for (cond, run), g in eps.groupby(["condition", "run"], sort=True):
        r = torch.tensor(g["return"].to_numpy(), dtype=torch.float64)
        rows.append(
            {
                "condition": cond,
                "run": run,
                "episodes": len(g),
                "mean": round(float(r.mean()), 4),
                "cvar_0.1": round(float(cvar(r, 0.1)), 4),
                "fall_rate": round(float(g["terminated"].mean()), 4),
            }
        )
    return pd.DataFrame(rows)


def _summarise_and_write(
    study: RiskStudy,
    specs: Sequence[RunSpec],
    runs: pd.DataFrame,
    runs_dir: Path,
    eps: pd.DataFrame,
    proto: EvalProtocol,
    base: Any,
    out: Path,
    not_run: Sequence[str] = (),
) -> tuple[dict[str, Path], pd.DataFrame]:
    """Everything :func:`run_risk_study` writes after the evaluation: the summary, the
    comparisons, the order, the screen, the D~ curves, the figure and the report; returns
    the paths and the order table."""
    paths: dict[str, Path] = {}
    summary, comps = summarize_conditions(eps, study.n_boot, spawn_steps=study.spawn_steps)
    order = family_tail_order(comps, specs)
    screen = None
    if study.screen:
        world_reps = world_replicates(eps, study.n_boot, 0, study.spawn_steps)
        scores, pw = screen_scores(
            eps, specs, study.n_boot, study.spawn_steps, world_reps=world_reps
        )
        paths["screen"] = atomic_write_csv(scores, out / "risk_screen.csv")
        paths["screen_worlds"] = atomic_write_csv(pw, out / "risk_screen_worlds.csv")
        front, fpw = screen_frontier(
            eps, specs, study.n_boot, study.spawn_steps, world_reps=world_reps
        )
        paths["frontier"] = atomic_write_csv(front, out / "risk_screen_frontier.csv")
        paths["frontier_worlds"] = atomic_write_csv(fpw, out / "risk_screen_frontier_worlds.csv")
        if len(front):
            paths["frontier_figure"] = plot_frontier(scores, front, out / "risk_screen_frontier")[0]
        screen = _screen_section(scores, pw, study) + _frontier_section(front)
    paths["summary"] = atomic_write_csv(summary, out / "risk_summary.csv")
    paths["per_seed"] = atomic_write_csv(per_run_metrics(eps), out / "risk_per_seed.csv")
    paths["comparisons"] = atomic_write_csv(comps, out / "risk_comparisons.csv")
    paths["order"] = atomic_write_csv(order, out / "risk_order.csv")
    curves, finals, notes = dtilde_curves(runs, runs_dir)
    dcomp = _dtilde_comparisons(finals)
    paths["dtilde_curves"] = atomic_write_csv(curves, out / "risk_dtilde_curves.csv")
    paths["dtilde_final"] = atomic_write_csv(finals, out / "risk_dtilde_final.csv")
    paths["figure"] = plot_tail(summary, finals, out / "risk_tail")[0]
    env_id = str(getattr(base.env, "id", "?"))
    paths["report"] = atomic_write_text(
        out / "risk.md",
        _report(
            study,
            runs,
            proto,
            summary,
            comps,
            order,
            curves,
            finals,
            dcomp,
            notes,
            env_id,
            screen,
            not_run,
        ),
    )
    return paths, order
