"""``riskloco play``: a short video of the Go2 under a checkpoint or under zero action."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import torch


@torch.no_grad()
def play(
    checkpoint: str | None,
    scenario: str = "nominal",
    variant: str = "fast",
    seconds: float = 6.0,
    vx: float = 0.5,
    out: str = "results/play.mp4",
) -> Path:
    from riskloco.envs.config import VelocityEnvConfig
    from riskloco.envs.mdp.observations import obs_slices
    from riskloco.envs.velocity import VelocityEnv
    from riskloco.sim.render import render_video

    base = VelocityEnvConfig()
    cfg = replace(
        base,
        num_envs=1,
        scenario=scenario,
        episode_length_s=seconds + 1.0,
        sim=replace(base.sim, variant=variant),
        commands=replace(base.commands, curriculum=False, resample_s=1e9),
        randomization=replace(base.randomization, yaw_range=(0.0, 0.0), xy_range=0.0),
    )
    env = VelocityEnv(cfg)
    if checkpoint is not None:
        from riskloco.rl.checkpoint import load_policy

        policy = load_policy(checkpoint)
    else:
        policy = lambda obs: torch.zeros(obs.shape[0], 12)  # noqa: E731
    obs, _, _ = env.reset()
    cmd = torch.tensor([[vx, 0.0, 0.0]])
    sl = obs_slices()["velocity_command"]
    frames = []
    steps = int(seconds / env.control_dt)
    for _ in range(steps):
        env.commands_mgr.commands[:] = cmd
        obs[:, sl] = cmd
        f = env.frame
        frames.append(torch.cat([f.base_pos_w[0], f.base_quat_w[0], f.joint_pos[0]]).numpy())
        obs, *_ = env.step(policy(obs))
    import numpy as np

    out_path = Path(out)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    return Path(render_video(env.sim.model, np.stack(frames), str(out_path), fps=int(round(1 / env.control_dt))))
