"""Vectorised evaluation of policies in scenarios: episode returns, mean and CVaR.

Protocols (``--protocol``):

``paper``  the paper's: 1000 parallel worlds, 6000 control steps, state reset and
           re-randomised every 100 steps (episodes of 100 steps, about 60,000 per run)
``local``  128 worlds, 1000 steps, 100-step episodes (about 1,280 episodes): fits 2 cores
``smoke``  32 worlds, 200 steps, 100-step episodes: seconds, for tests and CI
``demo``   64 worlds, 300 steps, 100-step episodes: what ``make demo`` runs
``long``   256 worlds, one episode each of up to 1000 steps (20 s): the robot spawns once
           and walks, as on a robot; the episode ends at a fall or at 20 s

Actions are deterministic (the policy mean). Commands span the full training range (no
curriculum), resampled every 10 s. In the 100-step protocols a world that falls is reset at
once and starts a new episode, so a fall costs the rest of that episode's return, and half
of what they measure is the first second after a spawn; ``long`` keeps only each world's
first episode, so a fall costs the rest of the 20 s and the spawn is 5% of it. Every policy meets the same worlds: the eval env is
rebuilt from the same seed for each (common random numbers).
"""

from __future__ import annotations

import math
import os
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import torch

from riskloco.envs.config import VelocityEnvConfig, evaluation_config
from riskloco.envs.scenarios import check_scenario
from riskloco.progress import Progress
from riskloco.rl.checkpoint import check_policy_fits, feed_rewards, reset_rewards
from riskloco.studies.core.stats import SPAWN_SPLIT, t95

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

#: columns of the episode table returned by :func:`evaluate`
EPISODE_COLUMNS = (
    "policy",
    "algo",
    "alpha",
    "seed",
    "scenario",
    "world",
    "return",
    "length",
    "terminated",
    "checkpoint",
)


@dataclass(frozen=True)
class EvalProtocol:
    """``num_envs`` worlds run ``num_steps`` control steps; episodes time out after
    ``episode_steps`` steps. ``first_only``: only each world's first episode counts (one
    spawn per world; the episodes begun after a fall are dropped)."""

    name: str
    num_envs: int
    num_steps: int
    episode_steps: int
    first_only: bool = False

    def __post_init__(self) -> None:
        for f in ("num_envs", "num_steps", "episode_steps"):
            v = getattr(self, f)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"EvalProtocol.{f} must be an integer >= 1, got {v!r}")
        if self.episode_steps > self.num_steps:
            raise ValueError(
                f"EvalProtocol.episode_steps ({self.episode_steps}) must be <= num_steps "
                f"({self.num_steps}), or no episode would end"
            )

    def describe(self) -> str:
        if self.first_only:
            return (
                f"protocol '{self.name}': {self.num_envs} worlds, one episode each of up to "
                f"{self.episode_steps} control steps (ends at a fall), deterministic actions"
            )
        return (
            f"protocol '{self.name}': {self.num_envs} worlds x {self.num_steps} control steps, "
            f"reset every {self.episode_steps} steps, deterministic actions"
        )

    def per_part(self, num_envs: int) -> EvalProtocol:
        """The same protocol on ``num_envs`` worlds (a part of a study's conditions)."""
        return replace(self, num_envs=int(num_envs))


PROTOCOLS: dict[str, EvalProtocol] = {
    "paper": EvalProtocol("paper", 1000, 6000, 100),
    "local": EvalProtocol("local", 128, 1000, 100),
    "smoke": EvalProtocol("smoke", 32, 200, 100),
    "demo": EvalProtocol("demo", 64, 300, 100),
    "long": EvalProtocol("long", 256, 1000, 1000, first_only=True),
}


def get_protocol(name: str | EvalProtocol) -> EvalProtocol:
    if isinstance(name, EvalProtocol):
        return name
    if name not in PROTOCOLS:
        raise ValueError(f"unknown protocol {name!r}; valid: {', '.join(PROTOCOLS)}")
    return PROTOCOLS[name]


def eval_env_config(
    scenario: str,
    protocol: str | EvalProtocol,
    variant: str = "fast",
    seed: int = 0,
    base: VelocityEnvConfig | None = None,
) -> VelocityEnvConfig:
    """The evaluation env: the training MDP at full command range, episodes of
    ``protocol.episode_steps`` steps, in ``scenario``."""
    check_scenario(scenario)
    protocol = get_protocol(protocol)
    cfg = base or VelocityEnvConfig()
    return evaluation_config(
        protocol.num_envs,
        seed=seed,
        variant=variant,
        scenario=scenario,
        episode_length_s=protocol.episode_steps * cfg.control_dt,
        base=cfg,
    )


def ended_returns(info: dict, done: torch.Tensor) -> torch.Tensor:
    """``[N]`` float64: the return of the episode each world ended this step, read from
    ``info["episode"]`` (which lists the ended worlds in world order; its ``world`` entry is
    used when the env gives one), NaN where no episode ended.

    Raises:
        RuntimeError: the env ended episodes without reporting them in ``info["episode"]``.
    """
    done = torch.as_tensor(done).reshape(-1)
    out = torch.full(done.shape, float("nan"), dtype=torch.float64)
    if not bool(done.any()):
        return out
    ids = torch.nonzero(done).squeeze(1)
    ep = info.get("episode")
    ret = None if ep is None else ep.get("return")
    if ret is None or torch.as_tensor(ret).numel() != ids.numel():
        raise RuntimeError(
            f"the env ended {ids.numel()} episode(s) without reporting them in "
            "info['episode'] (return, length), as docs/CONTRACTS.md requires"
        )
    if "world" in ep:
        ids = torch.as_tensor(ep["world"]).reshape(-1).long()
    out[ids] = torch.as_tensor(ret).double().reshape(-1)
    return out


@torch.no_grad()
def rollout_returns(
    policy: Callable[[torch.Tensor], Any],
    env,
    num_steps: int,
    on_step: Callable[[int], None] | None = None,
    first_only: bool = False,
) -> pd.DataFrame:
    """Run ``policy`` for ``num_steps`` control steps in a batched ``env``; one row per
    ended episode: ``world``, ``return`` (undiscounted), ``length`` (control steps),
    ``terminated`` (True: a fall; False: a time-out). ``first_only``: only each world's
    first ended episode (the protocol ``long``); the rollout stops once every world has
    ended one.

    The episode statistics are the env's own, read from ``info["episode"]`` (the batched-env
    contract, docs/CONTRACTS.md): the env emits the ended episodes in world order, so their
    worlds are those where ``terminated | truncated``; ``info["episode"]["terminated"]`` is
    used when the env provides it. Episodes still running at the end are dropped (they are
    incomplete). ``on_step(n)`` is called after each step with the worlds stepped (progress).

    Raises:
        RuntimeError: the env ended episodes without reporting them in ``info["episode"]``.
    """
    obs, _, _ = env.reset()
    n = env.num_envs
    reset_rewards(policy)
    rows_world, rows_ret, rows_len, rows_term = [], [], [], []
    seen = torch.zeros(n, dtype=torch.bool)  # first_only: worlds that have ended an episode
    for _ in range(num_steps):
        act = torch.as_tensor(policy(obs))
        obs, _, rew, term, trunc, info = env.step(act)
        term = torch.as_tensor(term).reshape(n)
        done = term | torch.as_tensor(trunc).reshape(n)
        feed_rewards(policy, rew, done)
        if bool(done.any()):
            ids = torch.nonzero(done).squeeze(1)
            ep = info.get("episode")
            if ep is None or "return" not in ep or "length" not in ep:
                raise RuntimeError(
                    f"{type(env).__name__} ended {ids.numel()} episode(s) without reporting "
                    "them in info['episode'] (return, length), as docs/CONTRACTS.md requires"
                )
            ret = torch.as_tensor(ep["return"]).reshape(-1)
            if ret.numel() != ids.numel():
                raise RuntimeError(
                    f"{type(env).__name__} reported {ret.numel()} ended episode(s) in "
                    f"info['episode'] but {ids.numel()} world(s) are terminated | truncated"
                )
            if "world" in ep:
                ids = torch.as_tensor(ep["world"]).reshape(-1).long()
            ended_term = ep.get("terminated", term[ids])
            rows_world.append(ids.numpy().copy())
            rows_ret.append(ret.double().numpy().copy())
            rows_len.append(torch.as_tensor(ep["length"]).reshape(-1).long().numpy().copy())
            rows_term.append(torch.as_tensor(ended_term).reshape(-1).bool().numpy().copy())
            if first_only:
                seen[ids] = True
        if on_step is not None:
            on_step(n)
        if first_only and bool(seen.all()):
            break
    if not rows_world:
        return pd.DataFrame(
            {
                "world": pd.Series(dtype=np.int64),
                "return": pd.Series(dtype=np.float64),
                "length": pd.Series(dtype=np.int64),
                "terminated": pd.Series(dtype=bool),
            }
        )
    out = pd.DataFrame(
        {
            "world": np.concatenate(rows_world).astype(np.int64),
            "return": np.concatenate(rows_ret),
            "length": np.concatenate(rows_len).astype(np.int64),
            "terminated": np.concatenate(rows_term).astype(bool),
        }
    )
    if first_only:  # rows are in time order: a world's first row is its first episode
        out = out.drop_duplicates("world", keep="first").reset_index(drop=True)
    return out


def load_policy_item(item) -> tuple[Any, str]:
    """A checkpoint path -> ``(policy, path)``; an already-built policy passes through (its
    ``name`` stands in for the path).

    Raises:
        ValueError: the file is missing, a folder, or not a loadable riskloco checkpoint
            (the message names the file).
        TypeError: ``item`` is neither a path nor a callable.
    """
    if isinstance(item, str | os.PathLike):
        from pathlib import Path

        from riskloco.rl.checkpoint import load_policy, split_alpha_spec

        text, alpha = split_alpha_spec(item)
        path = Path(text)
        if path.is_dir():
            raise ValueError(
                f"checkpoint {item} is a folder; give a .pt file (e.g. {path}/checkpoints/last.pt)"
            )
        if not path.is_file():
            raise ValueError(f"checkpoint not found: {item}")
        try:
            return load_policy(path, alpha), str(item)
        except ValueError:  # CheckpointError: names the file and the reason already
            raise
        except Exception as e:  # noqa: BLE001  (torch/pickle raise many kinds)
            raise ValueError(f"cannot load checkpoint {item}: {type(e).__name__}: {e}") from e
    if not callable(item):
        raise TypeError(
            f"expected a checkpoint path or a policy callable, got {type(item).__name__}"
        )
    return item, str(getattr(item, "name", "") or type(item).__name__)


def load_policies(items: Sequence[Any], *, check_go2: bool = True) -> list[tuple[Any, str]]:
    """Load every checkpoint (and check it fits its robot's velocity task: the Go2's unless
    it was trained on another robot's, riskloco.envs.tasks) before any simulation, so a bad
    file later in the list fails before minutes of work on the earlier ones.

    Returns ``[(policy, source)]`` in order. Raises ``ValueError`` naming the first bad one.
    """
    if not items:
        raise ValueError(
            "no checkpoint given; pass one or more .pt files written by `riskloco train`"
        )
    from riskloco.rl.checkpoint import expand_alpha_specs

    items = expand_alpha_specs(list(items))
    _refuse_same_files(items)
    loaded = [load_policy_item(it) for it in items]
    if check_go2 and any(isinstance(getattr(p, "env_spec", None), dict) for p, _ in loaded):
        n_obs, n_act = go2_sizes()
        for pol, src in loaded:
            check_policy_fits(pol, src, policy_env_id(pol), n_obs, n_act)
    return loaded


def policy_env_id(pol: Any) -> str:
    """The robot task a policy is evaluated on: the one it was trained on when that is a
    robot's velocity task (``riskloco/Go1Velocity-v0``), else the Go2's (and a policy of
    another env then fails :func:`check_policy_fits` naming both)."""
    from riskloco.envs.tasks import GO2_ENV_ID, policy_task

    task = policy_task(pol)
    return task.id if task is not None and task.robot is not None else GO2_ENV_ID


def policy_env_config(pol: Any) -> VelocityEnvConfig:
    """The default env config of the robot task :func:`policy_env_id` names (the nominal
    world the evaluation worlds derive from)."""
    from riskloco.envs.tasks import get_task

    return get_task(policy_env_id(pol)).config_class()


def _refuse_same_files(items: Sequence[Any]) -> None:
    """The same checkpoint given twice (the same path, a link to it or a byte-identical copy:
    compared by content; an alpha-conditioned one at the same alpha) would count its
    episodes twice: refused, naming both. One conditioned checkpoint at several alphas is
    several policies."""
    import hashlib

    from riskloco.rl.checkpoint import split_alpha_spec

    seen: dict[tuple[str, float | None], str] = {}
    for it in items:
        if not isinstance(it, str | os.PathLike):
            continue
        try:
            path, alpha = split_alpha_spec(it)
            digest = (hashlib.sha256(Path(path).read_bytes()).hexdigest(), alpha)
        except (OSError, ValueError):
            continue  # named by the loader, with the reason
        if digest in seen:
            raise ValueError(
                f"checkpoint {it} is the same checkpoint as {seen[digest]} (the same content, "
                f"sha256 {digest[0][:12]}): its episodes would be counted twice; give each "
                "checkpoint once"
            )
        seen[digest] = str(it)


def checked_family(checkpoints: Sequence[str]) -> list[str]:
    """The given checkpoints, each loaded and checked against the Go2 env, or the shipped
    family when none is given."""
    from riskloco.policies import shipped_family

    if checkpoints:
        from riskloco.rl.checkpoint import expand_alpha_specs

        family = expand_alpha_specs(list(checkpoints))
        load_policies(family)
        return family
    return shipped_family()


def go2_sizes() -> tuple[int, int]:
    """``(num_obs, num_actions)`` of the Go2 evaluation env (a one-world env is built)."""
    from riskloco.envs.velocity import VelocityEnv

    env = VelocityEnv(evaluation_config(1, seed=0))
    try:
        return int(env.num_obs), int(env.num_actions)
    finally:
        env.close()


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
        check_scenario(scen)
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
        try:
            check_alpha(a)
        except (ValueError, TypeError) as e:
            raise ValueError(f"--cvar-alpha {a!r}: must lie in (0, 1] ({e})") from None
    names = parse_scenarios(scenarios) if isinstance(scenarios, str) else list(scenarios)
    if not names:
        raise ValueError("no scenario given")
    for scen in names:
        check_scenario(scen)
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


@dataclass(frozen=True)
class PolicyId:
    """Who a policy is: its algorithm, risk level (1.0 for a risk-neutral one), training seed,
    the checkpoint it was loaded from (the first 16 hex digits of the file's SHA-256; "" for
    a policy built in memory) and, for a policy that is no family member (a scripted one in
    a test, a hand-written controller), its ``name``. Two policies are the same member of a
    family when ``member`` is equal; the same training run when ``run`` is; the same file
    when ``checkpoint`` is. ``label`` is the name tables show."""

    algo: str
    alpha: float
    seed: int
    checkpoint: str = ""
    name: str = ""

    @property
    def member(self) -> tuple[str, float, str]:
        """The family member (seeds pooled): algorithm, alpha, name."""
        return (self.algo, self.alpha, self.name)

    @property
    def run(self) -> tuple[str, float, str, int]:
        """One training run of the member: its identity up to the file."""
        return (*self.member, self.seed)

    @property
    def label(self) -> str:
        """``'PPO'``, ``'alpha=0.25'`` (CVaR-PPO), ``'cppo alpha=0.25'`` (other risk-aware
        algorithms), the algorithm's name at alpha = 1, or the ``name`` of a policy that is
        no family member."""
        if self.name:
            return self.name
        if self.algo == "ppo":
            return "PPO"
        if self.alpha >= 1.0:
            return self.algo
        if self.algo == "cvar-ppo":
            return f"alpha={self.alpha:g}"
        return f"{self.algo} alpha={self.alpha:g}"


def file_digest(path: str | os.PathLike) -> str:
    """The first 16 hex digits of the file's SHA-256."""
    import hashlib

    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()[:16]


def policy_id(pol: Any, source: str | os.PathLike | None = None) -> PolicyId:
    """The policy's :class:`PolicyId`: its own ``policy_id`` attribute when it declares one,
    else read from its ``algo``, ``alpha`` and config seed; with ``source`` a file, its
    digest as ``checkpoint``."""
    own = getattr(pol, "policy_id", None)
    if isinstance(own, PolicyId):
        return own
    ck = file_digest(source) if source is not None and os.path.isfile(source) else ""
    return PolicyId(str(getattr(pol, "algo", "ppo")), policy_alpha(pol), policy_seed(pol), ck)


def policy_alpha(pol) -> float:
    own = getattr(pol, "policy_id", None)
    if isinstance(own, PolicyId):
        return own.alpha
    a = getattr(pol, "alpha", None)
    return float(a) if a is not None else 1.0


def policy_seed(pol) -> int:
    """The policy's training seed (from its config; 0 when unknown)."""
    own = getattr(pol, "policy_id", None)
    if isinstance(own, PolicyId):
        return own.seed
    cfg = getattr(pol, "config", None)
    if isinstance(cfg, dict):
        return int(cfg.get("seed", 0) or 0)
    return int(getattr(cfg, "seed", getattr(pol, "seed", 0)) or 0)


def policy_label(pol) -> str:
    """The name tables show for the policy: :attr:`PolicyId.label`."""
    return policy_id(pol).label


def summarize(
    episodes: pd.DataFrame, alphas: Sequence[float] = (0.1, 0.25), n_boot: int = 1000
) -> pd.DataFrame:
    """Per (policy, seed, scenario): mean return, CVaR_a for each a, fall rate, episodes;
    then per (policy, scenario): mean over seeds with a 95% confidence interval: Student t
    over seeds when there are >= 2 seeds, else a cluster bootstrap over worlds (the episodes
    of one world are resampled together: they share its terrain, gains and commands; over
    episodes when the frame has no ``world`` column).

    Returns one row per (policy, scenario): ``policy``, ``scenario``, ``seeds``,
    ``episodes``, then for each metric ``m`` in (mean, cvar_<a>..., fall_rate and, when the
    episodes have a ``length``, the falls split by the time since the spawn:
    spawn_fall_rate, walk_fall_rate, :mod:`riskloco.studies.core.stats`) the columns ``m`` and
    ``m_ci`` (the interval's half width).

    Raises:
        ValueError: an episode return is NaN (named by policy and scenario; it is not
            dropped silently).
    """
    from riskloco.rl.risk import check_alpha
    from riskloco.studies.core.stats import replicate

    alphas = [check_alpha(a) for a in alphas]
    split = list(SPAWN_SPLIT) if "length" in episodes.columns else []
    metrics = ["mean", *[f"cvar_{a:g}" for a in alphas], "fall_rate", *split]
    nan = episodes["return"].isna()
    if nan.any():
        bad = episodes.loc[nan].groupby(["policy", "scenario"]).size()
        raise ValueError(
            "NaN episode returns (not dropped silently): "
            + ", ".join(f"{p} in {s}: {n}" for (p, s), n in bad.items())
        )
    eps = episodes
    per_seed = _per_seed_metrics(eps, alphas, split)
    out = []
    for (pol, scen), g in per_seed.groupby(["policy", "scenario"], sort=False):
        row = {
            "policy": pol,
            "scenario": scen,
            "seeds": len(g),
            "episodes": int(g["episodes"].sum()),
        }
        boot = None
        if len(g) < 2:
            sub = eps[(eps["policy"] == pol) & (eps["scenario"] == scen)]
            if len(sub) >= 2:
                reps = replicate(sub, metrics, n_boot=n_boot, seed=0)
                boot = {}
                for m in metrics:
                    lo, hi = reps.interval(m, str(pol))
                    boot[m] = float((hi - lo) / 2)
            else:
                boot = dict.fromkeys(metrics, float("nan"))
        for m in metrics:
            vals = g[m].to_numpy(dtype=np.float64)
            row[m] = float(vals.mean())
            if boot is None:
                row[f"{m}_ci"] = float(t95(len(vals) - 1) * vals.std(ddof=1) / math.sqrt(len(vals)))
            else:
                row[f"{m}_ci"] = boot[m]
        out.append(row)
    cols = ["policy", "scenario", "seeds", "episodes"]
    for m in metrics:
        cols += [m, f"{m}_ci"]
    return pd.DataFrame(out, columns=cols)


def _per_seed_metrics(eps: pd.DataFrame, alphas: Sequence[float], split: list[str]) -> pd.DataFrame:
    """One row per (policy, seed, scenario): episodes, mean, fall rate, CVaR_a per a and the
    spawn-split shares in ``split``."""
    from riskloco.rl.risk import cvar
    from riskloco.studies.core.stats import metric_value

    rows = []
    for (pol, seed, scen), g in eps.groupby(["policy", "seed", "scenario"], sort=False):
        r = torch.tensor(g["return"].to_numpy(dtype=np.float64))
        row = {
            "policy": pol,
            "seed": seed,
            "scenario": scen,
            "episodes": len(g),
            "mean": float(r.mean()),
            "fall_rate": float(g["terminated"].astype(float).mean()),
        }
        for a in alphas:
            row[f"cvar_{a:g}"] = float(cvar(r, a))
        for m in split:
            row[m] = metric_value(
                g["return"].to_numpy(), g["terminated"].to_numpy(), m, g["length"].to_numpy()
            )
        rows.append(row)
    return pd.DataFrame(rows)
