"""The bandit's setting: the scenes it plays in, the arms run alone (the reference and the
calibration of the reward range R, and an offline replay of how R changes the result), the
parameters a study gives the bandit and the checks of the inputs of
:mod:`riskloco.studies.bandit_study` and :mod:`riskloco.studies.bandit_select`."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import pandas as pd
import torch

from riskloco.domains import check_count
from riskloco.envs.config import VelocityEnvConfig, evaluation_config
from riskloco.envs.scenarios import check_scenario
from riskloco.paper import PAPER_STEPS
from riskloco.progress import Progress
from riskloco.rl.checkpoint import feed_rewards, reset_rewards
from riskloco.studies.core.policies import shared_env_config

__all__ = [
    "BANDIT_SCENES",
    "RANGE_RULE",
    "RANGE_QUANTILES",
    "BanditPlan",
    "bandit_env_config",
    "arm_block_returns",
    "reward_range_rule",
    "resolve_reward_range",
    "range_sensitivity",
    "bandit_kwargs",
    "check_study_inputs",
    "check_bandit_name",
    "check_counts",
    "check_at_least_a_block",
    "run_blocks",
]


#: how R is set when not given (printed in every report)
RANGE_RULE = "q95 - q05 of the block returns of every arm run alone in the scene"
#: quantiles of the rule
RANGE_QUANTILES = (0.05, 0.95)


def _forward(
    cfg: VelocityEnvConfig, vx: tuple[float, float], episode_s: float
) -> VelocityEnvConfig:
    return replace(
        cfg,
        episode_length_s=episode_s,
        commands=replace(
            cfg.commands,
            lin_vel_x=vx,
            lin_vel_y=(0.0, 0.0),
            ang_vel_z=(0.0, 0.0),
            standing_fraction=0.0,
        ),
        randomization=replace(cfg.randomization, yaw_range=(-0.05, 0.05), xy_range=0.2),
    )


BANDIT_SCENES: dict[str, Callable[[VelocityEnvConfig], VelocityEnvConfig]] = {
    "flat": lambda c: replace(c, scenario="flat"),
    "ramp": lambda c: _forward(replace(c, scenario="ramp"), (0.7, 0.7), 6.0),
    "grass": lambda c: _forward(replace(c, scenario="grass"), (0.3, 0.7), 12.0),
}


def bandit_env_config(
    scene: str,
    num_envs: int,
    variant: str = "fast",
    seed: int = 0,
    task: VelocityEnvConfig | None = None,
) -> VelocityEnvConfig:
    """The env of one bandit scene (see :mod:`riskloco.studies.bandit_study`), ``num_envs``
    worlds, of the robot task ``task`` (the arms', :func:`shared_env_config`; None: the
    Go2's)."""
    base = evaluation_config(num_envs, seed=seed, variant=variant, base=task)
    if scene in BANDIT_SCENES:
        return BANDIT_SCENES[scene](base)
    return replace(base, scenario=scene)  # the field's domain checks the name


@torch.no_grad()
def arm_block_returns(
    policies: Sequence[Callable],
    scene: str,
    block_steps: int,
    n_blocks: int,
    worlds: int,
    variant: str,
    seed: int,
    progress: Progress | None = None,
) -> np.ndarray:
    """Each arm run alone for ``n_blocks`` blocks of ``block_steps`` steps in
    ``bandit_env_config(scene, worlds, variant, seed)`` (the same worlds for every arm):
    ``[K, n_blocks, worlds]`` float64 block returns (sums of the T rewards; episodes
    auto-reset inside a block, as in the selector)."""
    from riskloco.envs.velocity import VelocityEnv

    out = np.zeros((len(policies), n_blocks, worlds))
    task = shared_env_config(policies)
    for k, pol in enumerate(policies):
        env = VelocityEnv(bandit_env_config(scene, worlds, variant, seed, task))
        try:
            obs, _, _ = env.reset()
            reset_rewards(pol)
            for b in range(n_blocks):
                acc = torch.zeros(worlds, dtype=torch.float64)
                for _ in range(block_steps):
                    obs, _, rew, term, trunc, _info = env.step(pol(obs))
                    feed_rewards(pol, rew, term | trunc)
                    acc += rew.double()
                out[k, b] = acc.numpy()
                if progress is not None:
                    progress.advance(worlds * block_steps, f"{scene}: arm {k} alone")
        finally:
            env.close()
    return out


def reward_range_rule(block_returns: np.ndarray, floor: float = 1e-6) -> float:
    """:data:`RANGE_RULE`: ``q95 - q05`` of all the block returns given (any shape), floored
    at ``floor``."""
    x = np.asarray(block_returns, dtype=np.float64).ravel()
    if x.size == 0 or not np.isfinite(x).all():
        raise ValueError("the reward-range rule needs finite block returns")
    lo, hi = np.quantile(x, RANGE_QUANTILES)
    return float(max(hi - lo, floor))


def resolve_reward_range(spec: float | str | None) -> float | str:
    """``--reward-range``: a positive number, ``"auto"`` (the rule, default) or ``"online"``
    (the bandit's running ``max - min``). Raises ``ValueError`` naming the value."""
    if spec is None:
        return "auto"
    if isinstance(spec, str):
        s = spec.strip().lower()
        if s in ("auto", "online"):
            return s
        try:
            spec = float(s)
        except ValueError:
            raise ValueError(
                f"--reward-range {spec!r}: give a positive number, 'auto' ({RANGE_RULE}) or "
                "'online' (the bandit's running max - min)"
            ) from None
    v = float(spec)
    if not (math.isfinite(v) and v > 0):
        raise ValueError(f"--reward-range must be a positive finite number, got {spec!r}")
    return v


def bandit_kwargs(
    bandit: str,
    confidence: float,
    reward_range: float | None,
    seed: int,
    extra: dict | None = None,
    warmup: str = "random",
) -> dict[str, Any]:
    """The parameters a study gives ``make_batched(bandit, ...)``: the confidence where the
    algorithm has one, R, a random warm-up order seeded from ``seed`` and, for Thompson
    sampling, ``seed``; ``extra`` overrides. Raises ``ValueError`` for a confidence outside
    (0, 1) (even for an algorithm without one, so a typo is not ignored)."""
    from riskloco.bandit.batched import BATCHED, accepted_params

    if not (isinstance(confidence, int | float) and 0.0 < float(confidence) < 1.0):
        raise ValueError(f"--confidence must lie in (0, 1), got {confidence!r}")
    if bandit not in BATCHED:
        from riskloco.bandit import NAMES

        raise ValueError(f"unknown bandit {bandit!r}; valid: {', '.join(NAMES)}")
    takes = accepted_params(BATCHED[bandit])
    kw: dict[str, Any] = {"reward_range": reward_range, "warmup": warmup, "warmup_seed": seed}
    if "confidence" in takes:
        kw["confidence"] = float(confidence)
    if "seed" in takes:
        kw["seed"] = seed
    kw.update(extra or {})
    return kw


def range_sensitivity(
    ref: np.ndarray,
    names: list[str],
    bandit: str,
    confidence: float,
    r_used: float | None,
    n_blocks: int,
    seed: int,
) -> pd.DataFrame:
    """Offline replay of the reference block returns (each arm's pool) under several R:
    how much the choice of R changes where the bandit ends up."""
    from riskloco.bandit.offline import replay

    pooled = ref.reshape(-1)
    full = float(pooled.max() - pooled.min())
    rule = reward_range_rule(ref)
    cands: list[tuple[str, float | None]] = [
        ("rule: q95 - q05", rule),
        ("max - min of the reference", max(full, 1e-6)),
        ("online max - min (the bandit's own)", None),
        ("rule / 4", rule / 4),
    ]
    if r_used is not None and all(
        v is None or not math.isclose(v, r_used, rel_tol=1e-9) for _, v in cands
    ):
        cands.insert(0, ("given (--reward-range)", r_used))
    logged = pd.DataFrame(
        {"policy": np.repeat(np.asarray(names, dtype=object), ref[0].size), "return": pooled}
    )
    rows = []
    for label, r in cands:
        kw = bandit_kwargs(bandit, confidence, r, seed + 1)
        res = replay(
            logged, bandit, n_trials=200, n_blocks=n_blocks, seed=seed, policies=names, **kw
        )
        h = res.history
        best = res.arm_means.idxmax()
        tail = h[h["block"] >= int(0.8 * n_blocks)]
        last = h[h["block"] == n_blocks - 1]
        rows.append(
            {
                "R rule": label,
                "R": np.nan if r is None else r,
                "share on best arm, last 20%": float((tail["policy"] == best).mean()),
                "selection-only regret at H": float(last["pseudo_regret"].mean()),
            }
        )
    return pd.DataFrame(rows)


@dataclass(frozen=True)
class BanditPlan:
    """The checked inputs of one bandit study and the sizes derived from them."""

    scenes: list[str]
    trials: int
    block_steps: int
    n_blocks: int
    ref_blocks: int
    steps: list[int]
    bandit: str
    variant: str
    seed: int
    bandit_params: dict | None
    confidence: float
    r_spec: float | str
    prob_window: int
    n_boot: int


def check_study_inputs(
    scenes: Sequence[str],
    trials: int,
    block_steps: int,
    total_steps: int,
    bandit: str,
    variant: str,
    seed: int,
    bandit_params: dict | None,
    reference_steps: int | None,
    confidence: float,
    reward_range: float | str | None,
    prob_window: int,
    n_boot: int,
) -> BanditPlan:
    """Every input of :func:`riskloco.studies.bandit_study.run_bandit_study` but the
    checkpoints, checked before any simulation (the one check: ``riskloco study bandit``
    relies on it). Raises ``ValueError`` naming the flag and the value."""
    check_bandit_name(bandit)
    reference_steps = total_steps if reference_steps is None else reference_steps
    check_counts(
        trials=trials,
        block_steps=block_steps,
        total_steps=total_steps,
        reference_steps=reference_steps,
        prob_window=prob_window,
        n_boot=n_boot,
    )
    check_at_least_a_block(block_steps, total_steps=total_steps, reference_steps=reference_steps)
    if prob_window < block_steps:
        raise ValueError(
            f"--prob-window ({prob_window}) must be >= --block-steps ({block_steps}): a window "
            "holds whole blocks"
        )
    r_spec = resolve_reward_range(reward_range)
    bandit_kwargs(bandit, confidence, None, seed, bandit_params)  # checks --confidence
    scenes = list(scenes)
    if not scenes:
        raise ValueError("--scenes: need at least one scene")
    for scene in scenes:
        if scene not in BANDIT_SCENES:
            check_scenario(scene, "--scenes")
    n_blocks = total_steps // block_steps
    last_step = n_blocks * block_steps
    return BanditPlan(
        scenes=scenes,
        trials=trials,
        block_steps=block_steps,
        n_blocks=n_blocks,
        ref_blocks=reference_steps // block_steps,
        steps=[s for s in PAPER_STEPS if s <= last_step] or [last_step],
        bandit=bandit,
        variant=variant,
        seed=seed,
        bandit_params=bandit_params,
        confidence=confidence,
        r_spec=r_spec,
        prob_window=prob_window,
        n_boot=n_boot,
    )


def check_bandit_name(bandit: str) -> None:
    from riskloco.bandit import NAMES

    if bandit not in NAMES:
        raise ValueError(f"--bandit: unknown bandit {bandit!r}; valid: {', '.join(NAMES)}")


def check_counts(**counts: Any) -> None:
    """Each value an integer >= 1 (:func:`riskloco.domains.check_count`, its name printed as
    the flag)."""
    for name, v in counts.items():
        check_count(f"--{name.replace('_', '-')}", v)


def check_at_least_a_block(block_steps: int, **steps: int) -> None:
    """Each of ``steps`` (control steps) at least one block of ``block_steps``."""
    for name, v in steps.items():
        if v < block_steps:
            flag = f"--{name.replace('_', '-')}"
            raise ValueError(f"{flag} ({v}) must be >= --block-steps ({block_steps})")


def run_blocks(sel: Any, n_blocks: int, bar: Any, steps_per_block: int, label: str) -> Any:
    """Run ``n_blocks`` blocks of the online selector in about 20 chunks, advancing the
    progress bar by ``steps_per_block`` env steps per block; returns the last history."""
    chunk = max(1, n_blocks // 20)
    done = 0
    hist = None
    while done < n_blocks:
        b = min(chunk, n_blocks - done)
        hist = sel.run(b)
        done += b
        bar.advance(b * steps_per_block, f"{label} {done}/{n_blocks}")
    return hist
