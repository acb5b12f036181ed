"""Vectorised evaluation of policies in scenarios: episode returns, mean and CVaR
(``riskloco evaluate``).

The pieces live in their own modules, re-exported here: the protocols and the eval env
(:mod:`riskloco.studies.core.protocols`), the rollouts
(:mod:`riskloco.studies.core.rollouts`), policy loading and identity
(:mod:`riskloco.studies.core.policies`) and the summaries
(:mod:`riskloco.studies.core.summaries`). This module runs policies through scenarios
(:func:`evaluate`) and writes an evaluation folder, part by part (:func:`run_evaluate`).

Actions are deterministic (the policy mean); every policy meets the same worlds (the eval
env is rebuilt from the same seed for each: common random numbers). The protocols
(``--protocol``: paper, local, smoke, demo, long) are described in
:mod:`riskloco.studies.core.protocols`.
"""

from __future__ import annotations

import os
import time
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import pandas as pd

from riskloco.envs.scenarios import check_scenario
from riskloco.progress import Progress
from riskloco.rl.checkpoint import check_policy_fits
from riskloco.studies.core.policies import (
    PolicyId,
    checked_family,
    file_digest,
    load_policies,
    load_policy_item,
    policy_alpha,
    policy_env_config,
    policy_id,
    policy_label,
    policy_seed,
)
from riskloco.studies.core.policies import go2_sizes as go2_sizes
from riskloco.studies.core.policies import policy_env_id as policy_env_id
from riskloco.studies.core.protocols import (
    EPISODE_COLUMNS,
    PROTOCOLS,
    EvalProtocol,
    eval_env_config,
    get_protocol,
)
from riskloco.studies.core.rollouts import ended_returns, rollout_returns
from riskloco.studies.core.stats import SPAWN_SPLIT
from riskloco.studies.core.stats import t95 as t95
from riskloco.studies.core.summaries import summarize

__all__ = [
    "EPISODE_COLUMNS",
    "EvalProtocol",
    "PROTOCOLS",
    "get_protocol",
    "eval_env_config",
    "rollout_returns",
    "ended_returns",
    "evaluate",
    "run_evaluate",
    "load_policy_item",
    "load_policies",
    "check_policy_fits",
    "summarize",
    "checked_family",
    "policy_alpha",
    "policy_seed",
    "policy_label",
    "PolicyId",
    "policy_id",
    "file_digest",
]


def evaluate(
    checkpoints: Sequence[Any],
    scenarios: Sequence[str],
    protocol: str | EvalProtocol = "local",
    variant: str = "fast",
    seed: int = 0,
    progress: bool | Progress = True,
    on_policy_done: Callable[[pd.DataFrame], None] | None = None,
) -> pd.DataFrame:
    """Evaluate every checkpoint in every scenario; a tidy frame of episode returns with
    columns :data:`EPISODE_COLUMNS` (policy, algo, alpha, seed, scenario, world, return,
    length, terminated, checkpoint).

    ``checkpoints`` are checkpoint files or policy objects (callables ``obs -> actions``
    with optional ``algo``, ``alpha``, ``config``, ``name`` attributes, as
    :func:`riskloco.rl.checkpoint.load_policy` returns); every file is loaded and checked
    before the first simulation. ``seed`` seeds the eval env (the same worlds for every
    policy); the ``seed`` column is the policy's training seed. ``progress``: print lines
    with an ETA (or a :class:`~riskloco.progress.Progress` to advance).
    ``on_policy_done(frame)`` receives each policy's episodes (all scenarios) as soon as
    they are done (to write them before the next policy starts).
    """
    proto = get_protocol(protocol)
    scenarios = list(scenarios)
    if not checkpoints or not scenarios:
        raise ValueError("need at least one checkpoint and one scenario")
    for scen in scenarios:
        check_scenario(scen, "--scenarios")
    loaded = load_policies(checkpoints)
    bar = _as_progress(progress, len(loaded) * len(scenarios) * proto.num_envs * proto.num_steps)
    frames = []
    for pol, source in _warn_duplicates(loaded):
        part = evaluate_policy(pol, source, scenarios, proto, variant, seed, bar)
        if on_policy_done is not None:
            on_policy_done(part)
        frames.append(part)
    return pd.concat(frames, ignore_index=True).loc[:, list(EPISODE_COLUMNS)]


def _warn_duplicates(loaded: list[tuple[Any, str]]) -> list[tuple[Any, str]]:
    """Warn when two of the loaded policies are the same training run (member and seed):
    tables pool their episodes as one seed."""
    seen: dict[tuple, str] = {}
    for pol, source in loaded:
        pid = policy_id(pol)
        if pid.run in seen:
            warnings.warn(
                f"{source} and {seen[pid.run]} are both {pid.label!r} seed {pid.seed}: their "
                "episodes are pooled as one seed in summaries",
                stacklevel=3,
            )
        seen[pid.run] = source
    return loaded


def evaluate_policy(
    pol: Any,
    source: str,
    scenarios: Sequence[str],
    proto: EvalProtocol,
    variant: str,
    seed: int,
    bar: Progress,
) -> pd.DataFrame:
    """One loaded policy in every scenario: its rows of the episode table."""
    from riskloco.envs.velocity import VelocityEnv

    label, pseed = policy_label(pol), policy_seed(pol)
    mine = []
    for scen in scenarios:
        t0 = time.perf_counter()
        env = VelocityEnv(eval_env_config(scen, proto, variant, seed, policy_env_config(pol)))
        what = f"{label} seed {pseed} | {scen}"
        try:
            df = rollout_returns(
                pol,
                env,
                proto.num_steps,
                on_step=lambda n, w=what: bar.advance(n, w),
                first_only=proto.first_only,
            )
        finally:
            env.close()
        dt = time.perf_counter() - t0
        df.insert(0, "scenario", scen)
        df.insert(0, "seed", pseed)
        df.insert(0, "alpha", policy_alpha(pol))
        df.insert(0, "algo", policy_id(pol).algo)
        df.insert(0, "policy", label)
        df["checkpoint"] = source
        mine.append(df)
        sps = proto.num_envs * proto.num_steps / max(dt, 1e-9)
        mean = df["return"].mean() if len(df) else float("nan")
        falls = df["terminated"].mean() if len(df) else float("nan")
        bar.finished(
            f"{label:>14s} seed {pseed} | {scen:>9s}: {len(df)} episodes, mean {mean:.3f}, "
            f"falls {falls:.1%} ({dt:.1f}s, {sps:,.0f} steps/s)"
        )
    return pd.concat(mine, ignore_index=True).loc[:, list(EPISODE_COLUMNS)]


def _part_key(pol: Any, source: str, proto: EvalProtocol, scenarios, variant, seed) -> dict:
    """What a stored per-policy result depends on: reused only when all of it matches."""
    from dataclasses import asdict
    from pathlib import Path

    key: dict[str, Any] = {
        "format": 1,
        "protocol": asdict(proto),
        "scenarios": list(scenarios),
        "variant": variant,
        "seed": int(seed),
    }
    p = Path(source)
    if p.is_file():
        st = p.stat()
        key["checkpoint"] = {
            "path": str(p.resolve()),
            "size": st.st_size,
            "mtime_ns": st.st_mtime_ns,
        }
    else:
        key["checkpoint"] = {"object": source, "unique": id(pol)}  # never reused
    return key


def run_evaluate(
    checkpoints: Sequence[Any],
    scenarios: str | Sequence[str] = "all",
    protocol: str | EvalProtocol = "local",
    variant: str = "fast",
    cvar_alpha: Sequence[float] = (0.1, 0.25),
    out: str | os.PathLike = "results/eval",
    seed: int = 0,
    progress: bool = True,
    reuse: bool = True,
) -> dict[str, Any]:
    """``riskloco evaluate``: check every input, then evaluate policy after policy, writing
    each one's episodes as soon as it is done.

    Before any simulation: the CVaR levels (each in (0, 1]), the scenarios, the protocol,
    the output folder (creatable and writable) and every checkpoint (loaded, and trained on
    the Go2 env with its observation and action sizes). Then, per policy, its episodes go to
    ``<out>/parts/<NNN>_<label>_s<seed>.csv`` (with a ``.json`` of what they depend on) and
    ``episodes.csv``, ``summary.csv`` and ``summary.md`` are rewritten with every policy
    finished so far, so an interruption (or a crash) keeps the finished work; a rerun with
    ``reuse`` skips the policies whose stored part matches (same file, protocol, scenarios,
    variant and seed). ``summary.md`` adds paired differences against PPO when PPO is
    among the policies.

    Returns ``{"episodes": DataFrame, "summary": DataFrame, "paths": {kind: Path}}``.
    Raises ``ValueError`` (naming the value) for bad input, before any simulation.
    """
    from riskloco.io import output_lock
    from riskloco.studies.core.common import check_out_dir, markdown_table

    alphas, names = _evaluate_inputs(cvar_alpha, scenarios)
    proto = get_protocol(protocol)
    o = check_out_dir(out)
    loaded = _warn_duplicates(load_policies(checkpoints))
    # one writer per output folder: a second evaluate into --out is refused, not raced
    with output_lock(o, "--out", label="riskloco evaluate"):
        total = len(loaded) * len(names) * proto.num_envs * proto.num_steps
        bar = Progress(total, "evaluate", enabled=progress)
        if progress:
            print(
                f"evaluating {len(loaded)} checkpoint(s) in {len(names)} scenario(s); "
                f"{proto.describe()}",
                flush=True,
            )
        frames: list[pd.DataFrame] = []
        paths: dict[str, Any] = {}
        for i, (pol, source) in enumerate(loaded):
            part = _reused_part(i, pol, source, o, proto, names, variant, seed, bar, reuse)
            if part is None:
                part = evaluate_policy(pol, source, names, proto, variant, seed, bar)
                _store_part(i, pol, source, o, proto, names, variant, seed, part)
            frames.append(part)
            paths.update(_write_evaluation(frames, o, alphas, proto, variant, seed, len(loaded)))
        stale = _remove_stale_parts(
            o, [_part_paths(i, pol, o) for i, (pol, _) in enumerate(loaded)]
        )
        eps = pd.concat(frames, ignore_index=True)
        summ = pd.read_csv(paths["summary"])
        if progress:
            print(markdown_table(summ))
            print(
                f"wrote {o}/episodes.csv, summary.csv, summary.md "
                f"(per-policy parts in {o / 'parts'})"
            )
            if stale:
                print(
                    f"removed {len(stale)} part file(s) of an earlier evaluation in {o} that "
                    "this one replaced (its episodes.csv and summaries are rewritten)"
                )
        return {"episodes": eps, "summary": summ, "paths": paths}


def _evaluate_inputs(
    cvar_alpha: Sequence[float], scenarios: str | Sequence[str]
) -> tuple[list[float], list[str]]:
    """The CVaR levels and the scenario names of :func:`run_evaluate`, checked."""
    from riskloco.envs.scenarios import parse_scenarios
    from riskloco.rl.risk import check_alpha

    alphas = list(cvar_alpha)
    if not alphas:
        raise ValueError("--cvar-alpha needs at least one level in (0, 1]")
    for a in alphas:
        check_alpha(a, "--cvar-alpha")
    names = parse_scenarios(scenarios) if isinstance(scenarios, str) else list(scenarios)
    if not names:
        raise ValueError("no scenario given")
    for scen in names:
        check_scenario(scen, "--scenarios")
    return alphas, names


def _remove_stale_parts(out: Any, kept: list[tuple[Any, Any]]) -> list[Path]:
    """Remove the part files in ``<out>/parts`` that are not this evaluation's (an earlier
    evaluation into the same folder, whose episodes.csv and summaries this one has just
    replaced): a folder holds one evaluation. Called with the folder's lock held, after the
    new tables are written. Returns the files removed."""
    from riskloco.io import is_temporary

    keep = {Path(p).name for pair in kept for p in pair}
    parts = Path(out) / "parts"
    gone = []
    if parts.is_dir():
        for f in sorted(parts.iterdir()):
            if f.is_file() and f.suffix in (".csv", ".json") and f.name not in keep:
                if not is_temporary(f):
                    f.unlink(missing_ok=True)
                    gone.append(f)
    return gone


def _part_paths(i: int, pol: Any, out: Any) -> tuple[Any, Any]:
    """``(<out>/parts/<NNN>_<label>_s<seed>.csv, ... .json)`` of the i-th policy."""
    label, pseed = policy_label(pol), policy_seed(pol)
    slug = "".join(c if c.isalnum() or c in "._-" else "_" for c in f"{i:03d}_{label}_s{pseed}")
    parts_dir = out / "parts"
    return parts_dir / f"{slug}.csv", parts_dir / f"{slug}.json"


def _reused_part(
    i: int, pol, source, out, proto: EvalProtocol, names, variant, seed, bar: Progress, reuse
) -> pd.DataFrame | None:
    """The i-th policy's stored episodes when ``reuse`` and its part matches what it depends
    on (counted on ``bar`` as skipped work); None otherwise."""
    from riskloco.studies.core.common import load_part

    if not reuse:
        return None
    part_csv, part_key = _part_paths(i, pol, out)
    key = _part_key(pol, source, proto, names, variant, seed)
    part = load_part(part_csv, part_key, key, ("checkpoint",))
    if part is None:
        return None
    bar.skip(
        len(names) * proto.num_envs * proto.num_steps,
        f"{policy_label(pol)} seed {policy_seed(pol)}: reused {part_csv}",
    )
    return part.loc[:, list(EPISODE_COLUMNS)]


def _store_part(i: int, pol, source, out, proto, names, variant, seed, part) -> None:
    """Write the i-th policy's episodes and what they depend on (atomically)."""
    from riskloco.studies.core.common import store_part

    part_csv, part_key = _part_paths(i, pol, out)
    store_part(part_csv, part_key, _part_key(pol, source, proto, names, variant, seed), part)


def _write_evaluation(
    frames: list[pd.DataFrame],
    out,
    alphas: list[float],
    proto: EvalProtocol,
    variant: str,
    seed: int,
    n_loaded: int,
) -> dict[str, Any]:
    """``episodes.csv``, ``summary.csv`` and ``summary.md`` of the policies finished so
    far (paired differences against PPO when PPO is among several)."""
    from riskloco.studies.core.common import atomic_write_csv, atomic_write_text, markdown_table
    from riskloco.studies.core.stats import paired_markdown, paired_table

    eps = pd.concat(frames, ignore_index=True)
    summ = summarize(eps, alphas)
    paths = {
        "episodes": atomic_write_csv(eps, out / "episodes.csv"),
        "summary": atomic_write_csv(summ, out / "summary.csv"),
    }
    text = [
        "# Evaluation",
        "",
        proto.describe() + f"; contact variant `{variant}`; eval seed {seed}.",
        "",
        f"{eps['checkpoint'].nunique()} of {n_loaded} checkpoint(s) evaluated.",
        "Intervals (`_ci`, half widths): 95%, Student t over seeds with >= 2 seeds, else",
        "a cluster bootstrap over worlds.",
        "",
        markdown_table(summ),
        "",
    ]
    if "PPO" in set(eps["policy"]) and eps["policy"].nunique() > 1:
        cv = [f"cvar_{a:g}" for a in alphas]
        table = paired_table(eps, "PPO", ["mean", *cv, "fall_rate", *SPAWN_SPLIT], n_boot=1000)
        text += [
            "## Paired differences against PPO",
            "",
            "Each policy minus PPO on the same worlds (worlds resampled jointly; a seed",
            "term where a policy has several seeds); 95% intervals; `tie` when the",
            "interval contains 0.",
            "",
            paired_markdown(table, "PPO"),
            "",
        ]
    paths["report"] = atomic_write_text(out / "summary.md", "\n".join(text))
    return paths


def _as_progress(progress: bool | Progress, total: float, label: str = "evaluate") -> Progress:
    if isinstance(progress, Progress):
        return progress
    return Progress(total, label, enabled=bool(progress))
