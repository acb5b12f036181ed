"""``riskloco play``: a short video of the Go2 under a checkpoint or under zero action.

One world walks with a constant forward command ``vx`` in ``scenario``; the camera tracks
the base. The video (``.mp4`` or ``.gif``) is rendered offscreen (see
:mod:`riskloco.sim.render` for the GL backend) and written atomically.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

__all__ = ["play", "play_trajectory"]


@torch.no_grad()
def play_trajectory(
    checkpoint: str | None,
    scenario: str = "nominal",
    variant: str = "fast",
    seconds: float = 6.0,
    vx: float = 0.5,
    seed: int = 0,
):
    """Run the policy (zero action when ``checkpoint`` is None) for ``seconds``; returns
    ``(env, qpos[T, 19])``, the states at the start of every control step (a fall resets
    the world and the clip goes on)."""
    from riskloco.envs.config import evaluation_config
    from riskloco.envs.tasks import policy_env_config
    from riskloco.envs.velocity import VelocityEnv

    if not seconds > 0:
        raise ValueError(f"seconds must be > 0, got {seconds}")
    policy = None
    if checkpoint is not None:
        from riskloco.rl.checkpoint import load_policy

        policy = load_policy(checkpoint)
    cfg = evaluation_config(
        1,
        base=None if policy is None else policy_env_config(policy),  # the policy's robot
        seed=seed,
        variant=variant,
        scenario=scenario,
        episode_length_s=seconds + 1.0,
        scripted_commands=True,
    )
    env = VelocityEnv(cfg)
    if policy is None:

        def policy(obs: torch.Tensor) -> torch.Tensor:
            return torch.zeros(obs.shape[0], env.num_actions)

    obs, _, _ = env.reset()
    cmd = torch.tensor([[float(vx), 0.0, 0.0]])
    steps = max(1, int(round(seconds / env.control_dt)))
    qpos = np.empty((steps, 19))
    for k in range(steps):
        env.set_commands(cmd, obs)
        f = env.frame
        qpos[k] = torch.cat([f.base_pos_w[0], f.base_quat_w[0], f.joint_pos[0]]).numpy()
        obs, *_ = env.step(policy(obs))
    return env, qpos


def play(
    checkpoint: str | None,
    scenario: str = "nominal",
    variant: str = "fast",
    seconds: float = 6.0,
    vx: float = 0.5,
    out: str | Path = "results/play.mp4",
    width: int = 640,
    height: int = 480,
    seed: int = 0,
) -> Path:
    """Write a video of :func:`play_trajectory` to ``out`` (``.mp4`` or ``.gif``) at the
    control rate (50 frames/s); returns the path."""
    from riskloco.io import atomic_path
    from riskloco.sim.render import render_video

    out_path = Path(out)
    if out_path.suffix.lower() not in (".mp4", ".gif"):
        raise ValueError(f"out must end in .mp4 or .gif, got {out_path.name!r}")
    env, qpos = play_trajectory(checkpoint, scenario, variant, seconds, vx, seed)
    fps = int(round(1 / env.control_dt))
    with atomic_path(out_path) as tmp:
        render_video(env.sim.model, qpos, str(tmp), fps=fps, width=width, height=height)
    env.close()
    return out_path
