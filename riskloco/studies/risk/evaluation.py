"""The risk study's evaluation: the worlds every final policy meets (:func:`eval_conditions`)
and the episodes of every run in them (:func:`evaluate_runs`), each run's episodes cached as
a part keyed by what they depend on (:func:`eval_part_key`).

On the tiny env (``riskloco/Tiny-v0``, smoke runs) the perturbation mix is the tiny env with
a weaker and a stronger actuator and a smaller arena (:data:`TINY_PERTURBATIONS`); other envs
than the Go2 and the tiny env have no perturbation worlds (reported as n/a).
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

import pandas as pd

from riskloco.envs.tasks import TINY_ENV_ID, get_task
from riskloco.progress import Progress
from riskloco.studies.core.common import load_part, store_part
from riskloco.studies.core.evaluate import (
    EPISODE_COLUMNS,
    EvalProtocol,
    check_policy_fits,
    rollout_returns,
)
from riskloco.studies.risk.runs import checkpoint_of

__all__ = [
    "SCREEN_SCENES",
    "TINY_PERTURBATIONS",
    "eval_conditions",
    "eval_part_key",
    "evaluate_runs",
]

#: the hardware study's scenes evaluated as scenarios by the screen (Go2)
SCREEN_SCENES: tuple[str, ...] = ("ramp", "grass")
#: the tiny env's stand-ins for the perturbation scenarios: its task's evaluation worlds
TINY_PERTURBATIONS: tuple[str, ...] = get_task(TINY_ENV_ID).world_names()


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
        ck = checkpoint_of(runs_dir / r.run)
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
