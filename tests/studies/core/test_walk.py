"""The walking criterion scores each step against the command the policy saw, on the frame
the step made (not the next command, not a respawned world's first frame)."""

from __future__ import annotations

from pathlib import Path

import torch

from riskloco.envs.velocity import VelocityEnv
from riskloco.policies import shipped_family
from riskloco.rl.checkpoint import load_policy
from riskloco.studies.core.walk import walk_metrics


def test_tracking_error_is_the_mean_over_live_steps_of_the_seen_command_minus_velocity(
    monkeypatch,
):
    """Recomputed independently where the reward is computed (the step's frame, the command
    the policy saw): walk_metrics must give the same mean. Every episode ends at the last step,
    where each world respawns and draws a new command, so scoring env.frame and env.commands
    after the step would differ by about a fiftieth of a command's size."""
    errs, speeds, terms = [], [], []
    real_rewards, real_step = VelocityEnv._rewards, VelocityEnv.step

    def rewards(self):
        errs.append(torch.norm(self.commands[:, :2] - self.frame.base_lin_vel_b[:, :2], dim=1))
        speeds.append(torch.norm(self.frame.base_lin_vel_b[:, :2], dim=1))
        return real_rewards(self)

    def step(self, actions):
        out = real_step(self, actions)
        terms.append(out[3].clone())
        return out

    monkeypatch.setattr(VelocityEnv, "_rewards", rewards)
    monkeypatch.setattr(VelocityEnv, "step", step)
    ppo = next(p for p in shipped_family() if Path(p).name == "ppo.pt")
    m = walk_metrics(load_policy(ppo), num_worlds=8, seconds=1.0)
    err, term = torch.stack(errs), torch.stack(terms)  # [T, N]
    alive_before = torch.cat([torch.ones_like(term[:1]), ~term[:-1]]).cumprod(0).bool()
    live = alive_before & ~term
    expected = float((err * live).sum() / live.sum())
    assert m.episodes == 8 and live.any()
    assert abs(m.tracking_error - expected) < 1e-6 * max(expected, 1.0)
    # the speed: the mean planar speed over the same live steps
    speed = float((torch.stack(speeds) * live).sum() / live.sum())
    assert speed > 0.05 and abs(m.speed - speed) < 1e-6 * max(speed, 1.0)
