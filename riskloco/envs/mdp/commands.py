"""Velocity commands with a curriculum that widens their range as tracking improves."""

from __future__ import annotations

import torch

from riskloco.envs.config import CommandsConfig


class CommandManager:
    """Holds ``commands[N, 3]`` (vx, vy, yaw rate) and resamples them.

    Commands are resampled at reset and every ``resample_s`` seconds; a ``standing_fraction``
    of draws is zero. The curriculum scales the sampling box by ``level`` in (0, 1].
    """

    def __init__(self, cfg: CommandsConfig, num_envs: int, control_dt: float, gen: torch.Generator):
        self.cfg = cfg
        self.num_envs = num_envs
        self.gen = gen
        self.resample_steps = max(1, int(round(cfg.resample_s / control_dt)))
        self.level = cfg.curriculum_start if cfg.curriculum else 1.0
        dev = gen.device  # the env's device: its generator draws there
        lo = torch.tensor([cfg.lin_vel_x[0], cfg.lin_vel_y[0], cfg.ang_vel_z[0]], device=dev)
        hi = torch.tensor([cfg.lin_vel_x[1], cfg.lin_vel_y[1], cfg.ang_vel_z[1]], device=dev)
        self.low, self.high = lo, hi
        self.commands = torch.zeros(num_envs, 3, device=dev)
        self.steps_left = torch.zeros(num_envs, dtype=torch.long, device=dev)

    def resample(self, ids: torch.Tensor) -> None:
        n = ids.numel()
        if n == 0:
            return
        dev = self.gen.device
        u = torch.rand(n, 3, generator=self.gen, device=dev)
        cmd = (self.low + u * (self.high - self.low)) * self.level
        standing = torch.rand(n, generator=self.gen, device=dev) < self.cfg.standing_fraction
        cmd[standing] = 0.0
        self.commands[ids] = cmd
        self.steps_left[ids] = self.resample_steps

    def step(self) -> None:
        """Advance one control step; resample the commands whose time is up."""
        self.steps_left -= 1
        due = torch.nonzero(self.steps_left <= 0).squeeze(1)
        self.resample(due)

    def update_curriculum(self, tracking_score: float) -> None:
        """Raise the level when ``tracking_score`` (mean tracking reward / max) passes the bar."""
        if self.cfg.curriculum and tracking_score > self.cfg.curriculum_threshold:
            self.level = min(1.0, self.level + self.cfg.curriculum_step)

    def state_dict(self) -> dict:
        return {"level": self.level}

    def load_state_dict(self, state: dict) -> None:
        self.level = float(state["level"])


def command_curriculum(
    env, ended_scores: torch.Tensor, window_steps: int, min_episodes: int
) -> float:
    """Curriculum term: tally the tracking scores (linear-velocity tracking reward of the
    episode over its maximum for a full episode, so falls score low) of the episodes that
    ended; every ``window_steps`` control steps, once ``min_episodes`` have ended, widen the
    command range if their mean passes the threshold (:meth:`CommandManager.update_curriculum`)
    and start a new tally. Returns the level."""
    st = env.curriculum_state
    if ended_scores.numel() > 0:
        st["sum"] += float(ended_scores.sum())
        st["n"] += int(ended_scores.numel())
    if env.total_steps % window_steps == 0 and st["n"] >= min_episodes:
        env.commands_mgr.update_curriculum(st["sum"] / st["n"])
        st["sum"], st["n"] = 0.0, 0
    return env.commands_mgr.level


def curriculum_terms(cfg, num_envs: int, control_dt: float) -> list:
    """The task's curriculum: the command range (always declared; with
    ``commands.curriculum`` False the level stays at 1)."""
    from riskloco.envs.mdp.terms import CurriculumTerm

    window = max(1, int(round(cfg.commands.curriculum_window_s / control_dt)))
    return [
        CurriculumTerm(
            command_curriculum,
            {"window_steps": window, "min_episodes": max(1, num_envs // 16)},
            log_key="level",
        )
    ]
