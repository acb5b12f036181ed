"""Does a policy walk? The criterion of the time-to-walk benchmark.

A policy *walks* when, over ``num_worlds`` 20 s episodes of the nominal task with commands
drawn from the full training range (|vx|, |vy|, |yaw rate| up to 1), deterministic actions:

* the mean xy-velocity tracking error ``||v_cmd_xy - v_xy||`` over the steps the robot is on
  its feet is <= 0.25 m/s, and
* >= 95% of the episodes end without a fall.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from riskloco.envs.config import evaluation_config
from riskloco.rl.checkpoint import feed_rewards, reset_rewards
from riskloco.studies.core.evaluate import ended_returns, policy_env_config

MAX_TRACKING_ERROR = 0.25
MIN_SURVIVAL = 0.95


@dataclass(frozen=True)
class WalkMetrics:
    tracking_error: float  # mean ||v_cmd_xy - v_xy|| (m/s) over alive steps (NaN: none)
    survival: float  # share of episodes without a fall
    mean_return: float
    episodes: int
    speed: float = float("nan")  # mean planar speed ||v_xy|| (m/s) over alive steps

    @property
    def walks(self) -> bool:
        return self.tracking_error <= MAX_TRACKING_ERROR and self.survival >= MIN_SURVIVAL

    def describe(self) -> str:
        return (
            f"tracking error {self.tracking_error:.3f} m/s, speed {self.speed:.2f} m/s, "
            f"survival {self.survival:.1%}, "
            f"return {self.mean_return:.2f} over {self.episodes} episodes -> "
            f"{'WALKS' if self.walks else 'does not walk yet'}"
        )


@torch.no_grad()
def walk_metrics(
    policy, num_worlds: int = 64, seconds: float = 20.0, seed: int = 12345, variant: str = "fast"
) -> WalkMetrics:
    """The walking criterion's figures of ``policy`` on its robot's task (the Go2's unless it
    was trained on another robot's, :func:`riskloco.studies.core.evaluate.policy_env_config`)."""
    from riskloco.envs.velocity import VelocityEnv

    cfg = evaluation_config(
        num_worlds,
        seed=seed,
        variant=variant,
        episode_length_s=seconds,
        base=policy_env_config(policy),
    )
    env = VelocityEnv(cfg)
    obs, _, _ = env.reset()
    reset_rewards(policy)
    steps = env.max_episode_steps
    alive = torch.ones(num_worlds, dtype=torch.bool)
    err_sum = torch.zeros(num_worlds, dtype=torch.float64)
    speed_sum = torch.zeros(num_worlds, dtype=torch.float64)
    err_n = torch.zeros(num_worlds)
    # each world's first episode return, as the env reports it in info["episode"]
    ret = torch.full((num_worlds,), float("nan"), dtype=torch.float64)
    for _ in range(steps):
        obs, _, rew, term, trunc, info = env.step(policy(obs))
        feed_rewards(policy, rew, term | trunc)
        # the step's own tracking error, against the command the policy saw (the env reports
        # it before commands resample and ended worlds respawn)
        speed, err = info["walk"][:, 0], info["walk"][:, 1]
        live = alive & ~term
        err_sum += torch.where(live, err, torch.zeros_like(err)).double()
        speed_sum += torch.where(live, speed, torch.zeros_like(speed)).double()
        err_n += live.float()
        done = term | trunc
        first = done & torch.isnan(ret)
        if bool(first.any()):
            ret = torch.where(first, ended_returns(info, done), ret)
        alive &= ~term
    # a first episode still running (none: the episode lasts exactly `steps`): its running return
    ret = torch.where(torch.isnan(ret), env.episode_return.double(), ret)
    n_live = float(err_n.sum())  # no step on its feet: no speed or tracking figure (NaN)
    tracking = float(err_sum.sum()) / n_live if n_live else float("nan")
    speed = float(speed_sum.sum()) / n_live if n_live else float("nan")
    return WalkMetrics(tracking, float(alive.float().mean()), float(ret.mean()), num_worlds, speed)
