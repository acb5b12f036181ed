"""The alpha study (issue 31; written before it runs in docs/risk.md, 'The alpha study'): is the
risk knob of one alpha-conditioned policy visible, and does it beat PPO?

Runs: PPO and alpha-DPPO, ``seeds`` seeds each, on the training distribution 'robust'
(:data:`riskloco.envs.config.ROBUST_TRAINING_PERTURBATIONS`, which holds the nominal world),
the same budget; each a resumable :func:`riskloco.sweep.run_trial` under ``<out>/runs/``,
trained in seed order, PPO then alpha-DPPO, so that every finished seed is a complete pair.

Evaluation (protocol ``long``: one episode per world of up to 1000 control steps, 20 s,
deterministic actions, the same initial worlds for every policy): ``nominal_worlds`` nominal
worlds and ``shifted_worlds`` worlds in each of the ten shifted worlds (the paper's eight, the
ramp and the grass scenes). PPO once per run; the alpha-DPPO run at each of ``alphas``
(``policy.pt@ALPHA`` of its records with ``--records``, else ``last.pt@ALPHA``). Each
policy's episodes are cached under ``<out>/eval_parts/`` keyed by the checkpoint's bytes, the
alpha and the worlds, so a rerun evaluates only what is new. The report and the decision it
gives: :mod:`riskloco.studies.alpha_report`.

Analysis (pure functions of the episode table, in :mod:`riskloco.studies.alpha_stats`):

* primary 1, the knob: within each alpha-DPPO run, the fall rate averaged over the ten
  shifted worlds at alpha 0.05 minus at alpha 1; paired t over seeds;
* primary 2, against PPO: the same metric, alpha-DPPO at 0.25 minus PPO of the same seed;
* Holm over the two primaries (family-wise 5%), and nominal return non-inferiority of
  alpha-DPPO at 0.25 against PPO at -5% (one-sided 95%: the lower bound of the paired
  difference above -5% of PPO's nominal mean);
* secondary: restricted mean survival time (RMST, seconds of the 20 s), spawn falls (within
  ``spawn_steps``) with an interval, CVaR_0.1 of Monte-Carlo return pooled over seeds per world,
  nominal mean, tracking error and speed at each alpha; every seed's value in the table.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from riskloco.studies.alpha_stats import (
    SHIFTED_WORLDS,
    detectable_effect,
    holm,
    paired_t,
    per_policy_metrics,
    pooled_cvar,
    primary_tests,
    shifted_fall_rate,
    t_pvalue,
    t_quantile,
)
from riskloco.studies.core.configs import AlphaStudy, ScreenReread

__all__ = [
    "SHIFTED_WORLDS",
    "detectable_effect",
    "holm",
    "paired_t",
    "per_policy_metrics",
    "pooled_cvar",
    "primary_tests",
    "run",
    "run_specs",
    "screen_pairs",
    "screen_reread",
    "shifted_fall_rate",
]

ARMS = ("ppo", "alpha-dppo")
EPISODE_SECONDS = 20.0


# ------------------------------------------------------------------------------ runs


def run_name(arm: str, seed: int) -> str:
    return f"{arm}_robust_s{seed}"


def run_specs(cfg: AlphaStudy) -> list[tuple[str, str, int]]:
    """``(run, arm, seed)`` in training order: seed by seed, PPO then alpha-DPPO."""
    return [(run_name(a, s), a, s) for s in range(cfg.seeds) for a in ARMS]


def train_config(cfg: AlphaStudy, arm: str, seed: int, runs_dir: Path) -> Any:
    """The run's TrainConfig: the Go2 on 'robust', cfg's budget and env count."""
    from riskloco.envs.config import ROBUST_TRAINING_PERTURBATIONS
    from riskloco.rl.config import Go2EnvConfig, RunnerConfig, TrainConfig

    env = Go2EnvConfig(num_envs=cfg.num_envs, perturbations=ROBUST_TRAINING_PERTURBATIONS)
    runner = RunnerConfig(
        log_dir=str(runs_dir), run_name=run_name(arm, seed), progress=cfg.progress
    )
    return TrainConfig(algo=arm, seed=seed, total_steps=cfg.steps, env=env, runner=runner)


def _finished(run_dir: Path, steps: int) -> bool:
    done = run_dir / "DONE"
    if not done.is_file():
        return False
    try:
        return int(json.loads(done.read_text()).get("env_steps", 0)) >= steps
    except (ValueError, OSError):
        return False


def train_all(cfg: AlphaStudy, runs_dir: Path, records: Path | None) -> list[str]:
    """Train (or resume) every run not finished at ``cfg.steps``; returns the finished runs.
    With ``records`` each finished run's small records and its final policy (weights and
    normalisers, no optimiser state) are copied there as soon as it finishes, and a run with
    no folder in ``runs_dir`` whose records are finished counts as finished (a fresh clone
    reads the study from its committed records, with no training and no restore)."""
    from riskloco.sweep import run_trial

    finished = []
    for name, arm, seed in run_specs(cfg):
        run_dir = runs_dir / name
        kept = records / name if records is not None else None
        if (not run_dir.exists() and kept is not None and _finished(kept, cfg.steps)
                and (kept / "policy.pt").is_file()):  # fmt: skip
            finished.append(name)  # finished elsewhere: its committed records are the run
            continue
        if not _finished(run_dir, cfg.steps):
            if not cfg.train:
                continue
            print(f"alpha study: training {name} to {cfg.steps:,} env steps", flush=True)
            run_trial(train_config(cfg, arm, seed, runs_dir))
        finished.append(name)
        if records is not None:
            save_records(run_dir, records / name)
    return finished


def save_records(run_dir: Path, dst: Path) -> list[Path]:
    """A finished run's config.json, metrics.csv and DONE, and ``policy.pt``: its last
    checkpoint without the optimiser and resume state (what an evaluation needs), each
    written atomically; an alpha-DPPO run's training per alpha bin too
    (:func:`riskloco.studies.alpha_training.run_curves`). Records already there for the same
    DONE are kept as they are (a committed policy is not rewritten by a rerun)."""
    import torch

    from riskloco.io import atomic_torch_save, atomic_write_bytes
    from riskloco.rl.checkpoint import load_checkpoint
    from riskloco.studies.alpha_training import CURVES_FILE, run_curves

    done = run_dir / "DONE"
    same = (
        (dst / "DONE").is_file()
        and done.is_file()
        and (dst / "DONE").read_bytes() == done.read_bytes()
    )
    if same and (dst / "policy.pt").is_file():
        return sorted(p for p in dst.iterdir() if p.is_file())
    out = [
        atomic_write_bytes(dst / f, (run_dir / f).read_bytes())
        for f in ("config.json", "metrics.csv")
        if (run_dir / f).is_file()
    ]
    ck = load_checkpoint(run_dir / "checkpoints" / "last.pt")
    slim = {k: v for k, v in ck.items() if k not in ("optimizer", "runner_state", "rng")}
    slim["model"] = {k: v.to(torch.float32) for k, v in slim["model"].items()}
    out.append(atomic_torch_save(slim, dst / "policy.pt"))
    if run_curves(run_dir, dst) is not None:
        out.append(dst / CURVES_FILE)
    if done.is_file():  # last: a DONE in the records says the rest is there
        out.append(atomic_write_bytes(dst / "DONE", done.read_bytes()))
    return out


def keep_records(cfg: AlphaStudy, runs_dir: Path, records: Path) -> list[str]:
    """:func:`save_records` of every run finished at ``cfg.steps`` (no training); returns
    their names. What a study trained elsewhere (a pinned checkout) needs to be committed."""
    names = [n for n, _, _ in run_specs(cfg) if _finished(runs_dir / n, cfg.steps)]
    for n in names:
        save_records(runs_dir / n, records / n)
    return names


# ------------------------------------------------------------------------------ evaluation


def _policies(cfg: AlphaStudy, runs_dir: Path, finished: Sequence[str],
              records: Path | None = None) -> list[dict[str, Any]]:  # fmt: skip
    """The policies to evaluate: ``{run, arm, seed, policy, spec}`` (alpha-DPPO once per
    alpha of cfg.alphas). With ``records`` each run's committed final policy,
    ``<records>/<run>/policy.pt`` (the bytes a reader evaluates again), without them its
    ``checkpoints/last.pt`` (the same weights and normalisers)."""
    out = []
    for name, arm, seed in run_specs(cfg):
        if name not in finished:
            continue
        last = (
            records / name / "policy.pt"  # train_all has kept it (or raised)
            if records is not None
            else runs_dir / name / "checkpoints" / "last.pt"
        )
        if arm == "ppo":
            out.append({"run": name, "arm": arm, "seed": seed, "policy": "ppo",
                        "spec": str(last), "alpha": 1.0})  # fmt: skip
        else:
            for a in cfg.alphas:
                out.append({"run": name, "arm": arm, "seed": seed, "policy": f"{arm}@{a:g}",
                            "spec": f"{last}@{a:g}", "alpha": float(a)})  # fmt: skip
    return out


def worlds(cfg: AlphaStudy) -> list[tuple[str, int]]:
    """``(part, worlds)``: nominal, then the ten shifted worlds."""
    return [("nominal", cfg.nominal_worlds), *((w, cfg.shifted_worlds) for w in SHIFTED_WORLDS)]


def _part_key(cfg: AlphaStudy, spec: str) -> dict[str, Any]:
    import hashlib

    from riskloco.rl.checkpoint import split_alpha_spec

    path, alpha = split_alpha_spec(spec)
    return {
        "format": 1,
        "checkpoint_sha256": hashlib.sha256(Path(path).read_bytes()).hexdigest(),
        "alpha": alpha,
        "protocol": "long",
        "variant": cfg.variant,
        "eval_seed": cfg.eval_seed,
        "worlds": [[p, k] for p, k in worlds(cfg)],
    }


def evaluate_policy(
    cfg: AlphaStudy, spec: str, on_step: Callable[[int], None] | None = None
) -> pd.DataFrame:
    """One policy in every world of the study (protocol long): rows ``part``, ``world``,
    ``return``, ``length``, ``terminated``."""
    from riskloco.envs.velocity import VelocityEnv
    from riskloco.rl.checkpoint import load_policy
    from riskloco.studies.core.evaluate import PROTOCOLS, eval_env_config, rollout_returns

    pol = load_policy(spec)
    long = PROTOCOLS["long"]
    frames = []
    for part, n in worlds(cfg):
        scen = "nominal" if part == "nominal" else part
        env = VelocityEnv(eval_env_config(scen, long.per_part(n), cfg.variant, cfg.eval_seed))
        try:
            df = rollout_returns(pol, env, long.num_steps, on_step=on_step, first_only=True)
        finally:
            env.close()
        df.insert(0, "part", part)
        frames.append(df)
    return pd.concat(frames, ignore_index=True)


def evaluate_all(cfg: AlphaStudy, pols: list[dict[str, Any]], parts_dir: Path) -> pd.DataFrame:
    """Every policy's episodes, each cached in ``parts_dir`` (keyed by :func:`_part_key`)."""
    from riskloco.progress import Progress
    from riskloco.studies.core.common import load_part, store_part

    per_policy = sum(k for _, k in worlds(cfg)) * 1000
    bar = Progress(max(1, len(pols) * per_policy), "alpha study: evaluation",
                   enabled=cfg.progress)  # fmt: skip
    frames = []
    for p in pols:
        stem = f"{p['run']}__{p['policy'].replace('@', '_a')}"
        key = _part_key(cfg, p["spec"])
        df = load_part(parts_dir / f"{stem}.csv", parts_dir / f"{stem}.json", key, ("part",))
        if df is None:
            df = evaluate_policy(cfg, p["spec"], on_step=lambda k, w=stem: bar.advance(k, w))
            store_part(parts_dir / f"{stem}.csv", parts_dir / f"{stem}.json", key, df)
        else:
            bar.skip(per_policy, f"{stem}: reused")
        for c in ("run", "arm", "seed", "policy", "alpha"):
            df[c] = p[c]
        frames.append(df)
    return pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()


def walking(cfg: AlphaStudy, pols: list[dict[str, Any]]) -> pd.DataFrame:
    """Speed and tracking error of every policy on the nominal task (64 worlds, 20 s)."""
    from dataclasses import asdict

    from riskloco.rl.checkpoint import load_policy
    from riskloco.studies.core.walk import walk_metrics

    rows = []
    for p in pols:
        m = walk_metrics(load_policy(p["spec"]), num_worlds=64, seconds=20.0)
        rows.append({"policy": p["policy"], "seed": p["seed"], **asdict(m)})
    return pd.DataFrame(rows)


# ------------------------------------------------------------------------------ the study


def run(cfg: AlphaStudy) -> dict[str, Path]:
    """The alpha study: PPO and alpha-DPPO paired by seed on 'robust'; is the knob visible?

    Train, evaluate, test and report (module docstring); every step resumable."""
    from riskloco.io import atomic_write_csv, atomic_write_text
    from riskloco.studies.alpha_report import report
    from riskloco.studies.alpha_training import training_section

    out = Path(cfg.out)
    runs_dir = out / "runs"
    records = Path(cfg.records) if cfg.records else None
    finished = train_all(cfg, runs_dir, records)
    pols = _policies(cfg, runs_dir, finished, records)
    paths: dict[str, Path] = {}
    if not pols:
        print("alpha study: no run finished yet; nothing to evaluate")
        return paths
    eps = evaluate_all(cfg, pols, out / "eval_parts")
    metrics = per_policy_metrics(eps, cfg.spawn_steps)
    tests = primary_tests(metrics, cfg.noninferiority)
    cvar = pooled_cvar(eps)
    walk = walking(cfg, pols) if cfg.walk_metrics else None
    paths["episodes"] = atomic_write_csv(eps, out / "alpha_episodes.csv.gz")
    paths["metrics"] = atomic_write_csv(metrics, out / "alpha_metrics.csv")
    paths["tests"] = atomic_write_csv(tests, out / "alpha_tests.csv")
    paths["cvar"] = atomic_write_csv(cvar, out / "alpha_cvar.csv")
    if walk is not None:
        paths["walk"] = atomic_write_csv(walk, out / "alpha_walk.csv")
    text = report(cfg, tests, metrics, cvar, walk, finished, len(run_specs(cfg)))
    text += training_section(out, runs_dir, records, finished, paths)
    paths["report"] = atomic_write_text(out / "alpha.md", text)
    for k, v in paths.items():
        print(f"alpha study: {k}: {v}")
    return paths


# ------------------------------------------------------------------------------ the screen, re-read


def _reference(run: str) -> tuple[str, str, int] | None:
    """``member_s<k>`` -> (member, its PPO's run name for seed k, k); None for a PPO run."""
    stem, _, seed = run.rpartition("_s")
    if not seed.isdigit() or stem.startswith("ppo"):
        return None
    dist = "_perturbed" if stem.endswith("_perturbed") else ""
    return stem, f"ppo{dist}_s{seed}", int(seed)


def screen_pairs(per_seed: pd.DataFrame) -> pd.DataFrame:
    """Per member and seed, the ten-world fall rate (the eight paper worlds and the two scenes,
    each world weighing the same) and nominal mean, minus those of the PPO of its training
    distribution with the same seed (and, for a [perturbed] member, of nominal PPO too).
    ``per_seed``: the screen's risk_per_seed.csv rows (condition, run, episodes, mean,
    fall_rate) with 'perturbed' the eight worlds pooled and 'scenes' the two."""
    w = per_seed.pivot_table(index="run", columns="condition", values=["fall_rate", "mean"])
    ten = (8 * w[("fall_rate", "perturbed")] + 2 * w[("fall_rate", "scenes")]) / 10
    nom = w[("mean", "nominal")]
    rows = []
    for run in w.index:
        ref = _reference(run)
        if ref is None:
            continue
        member, ppo, seed = ref
        refs = [("own", ppo)]
        if ppo.startswith("ppo_perturbed"):
            refs.append(("nominal PPO", f"ppo_s{seed}"))
        for kind, r in refs:
            if r in w.index:
                rows.append({"member": member, "reference": kind, "seed": seed,
                             "d_falls": float(ten[run] - ten[r]),
                             "d_nominal_mean": float(nom[run] - nom[r])})  # fmt: skip
    return pd.DataFrame(rows)


def screen_reread(cfg: ScreenReread) -> dict[str, Path]:
    """The screen re-read with paired statistics: every member minus its PPO, paired by seed.

    From committed per-seed CSVs only (nothing evaluated): per member and reference, the paired
    t of the ten-world fall rate and of the nominal mean over its seeds, and the same with the
    standard deviation pooled over every pair (more degrees of freedom, the review's reading);
    Holm over the members against their own PPO."""
    from riskloco.io import atomic_write_csv, atomic_write_text

    frames = [pd.read_csv(p) for p in cfg.per_seed]
    pairs = screen_pairs(pd.concat(frames, ignore_index=True).drop_duplicates(["condition", "run"]))
    if pairs.empty:
        raise ValueError(f"--per-seed {', '.join(cfg.per_seed)}: no member with a PPO to pair")
    g = pairs.groupby(["member", "reference"], sort=False)
    own_pairs = pairs[pairs["reference"] == "own"]  # each member's data once in the pool
    resid = own_pairs["d_falls"] - own_pairs.groupby("member")["d_falls"].transform("mean")
    n_pairs, n_groups = len(own_pairs), own_pairs["member"].nunique()
    pooled_dof = n_pairs - n_groups
    pooled_sd = float(np.sqrt((resid**2).sum() / pooled_dof)) if pooled_dof > 0 else math.nan
    rows = []
    for (member, ref), d in g:
        f = paired_t(d["d_falls"])
        m = paired_t(d["d_nominal_mean"])
        n = len(d)
        se = pooled_sd / math.sqrt(n)
        tp = abs(f["mean"]) / se if se > 0 else math.nan
        rows.append({
            "member": member, "reference": ref, "seeds": n,
            "falls_pts": 100 * f["mean"], "falls_lo": 100 * f["lo"], "falls_hi": 100 * f["hi"],
            "falls_p": f["p"],
            "falls_pooled_lo": 100 * (f["mean"] - t_quantile(0.975, pooled_dof) * se),
            "falls_pooled_hi": 100 * (f["mean"] + t_quantile(0.975, pooled_dof) * se),
            "falls_pooled_p": t_pvalue(tp, pooled_dof) if np.isfinite(tp) else math.nan,
            "nominal_mean": m["mean"], "nominal_lo": m["lo"], "nominal_hi": m["hi"],
        })  # fmt: skip
    table = pd.DataFrame(rows)
    own = table["reference"] == "own"
    rej = holm(dict(zip(table.loc[own, "member"], table.loc[own, "falls_pooled_p"])))
    table["holm_pooled"] = [rej.get(m, False) if r == "own" else False
                            for m, r in zip(table["member"], table["reference"])]  # fmt: skip
    out = Path(cfg.out)
    paths = {"csv": atomic_write_csv(table, out / "screen_reread.csv")}
    lines = [
        "# The risk screen re-read with paired statistics",
        "",
        f"From {', '.join(cfg.per_seed)} (nothing evaluated again): each member minus the PPO of "
        "its training distribution with the same seed (and [perturbed] members minus nominal "
        "PPO), the fall rate over the ten shifted worlds (points) and the nominal mean. "
        f"Paired t over the member's seeds; 'pooled': the per-pair SD pooled over all "
        f"{n_pairs} pairs with their own PPO ({pooled_sd * 100:.2f} points, {pooled_dof} dof); "
        "Holm over the "
        f"members against their own PPO. Rebuilt by `riskloco study reread --per-seed "
        f"{' '.join(cfg.per_seed)} --out {cfg.out}`.",
        "",
        "| member | vs | seeds | falls (pts) [paired 95%] | p | pooled [95%] | pooled p | Holm | "
        "nominal mean [95%] |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in table.itertuples():
        lines.append(
            f"| {r.member} | {r.reference} | {r.seeds} | {r.falls_pts:+.1f} [{r.falls_lo:+.1f}, "
            f"{r.falls_hi:+.1f}] | {r.falls_p:.2g} | [{r.falls_pooled_lo:+.1f}, "
            f"{r.falls_pooled_hi:+.1f}] | {r.falls_pooled_p:.2g} | "
            f"{'rejects 0' if r.holm_pooled else '-'} | {r.nominal_mean:+.2f} "
            f"[{r.nominal_lo:+.2f}, {r.nominal_hi:+.2f}] |"
        )
    paths["report"] = atomic_write_text(out / "screen_reread.md", "\n".join(lines) + "\n")
    return paths
