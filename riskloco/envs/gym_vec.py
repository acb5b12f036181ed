"""A ``gymnasium.vector.VectorEnv`` over :class:`VelocityEnv`, so other libraries can drive it.

``gymnasium.make_vec("riskloco/Go2Velocity-v0", num_envs=N, scenario="push", ...)`` works once
``riskloco`` is imported (every robot task is registered, ``task`` naming it). Arrays are float32 numpy; autoreset happens in the same step
(gymnasium's ``SAME_STEP`` mode): the returned observation of a world that ended is the first
of its next episode and the final one is in ``infos["final_obs"]``.
"""

from __future__ import annotations

import numpy as np
import torch
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv

from riskloco.envs.config import VelocityEnvConfig
from riskloco.envs.tasks import GO2_ENV_ID, get_task
from riskloco.envs.velocity import VelocityEnv


class VelocityVectorEnv(VectorEnv):
    """A robot task's :class:`VelocityEnv` (``task``, default the Go2's) as a gymnasium
    vector env; ``cfg`` replaces the task's default env config."""

    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP, "render_modes": []}

    def __init__(
        self,
        num_envs: int = 1,
        scenario: str = "nominal",
        variant: str = "fast",
        seed: int = 0,
        cfg: VelocityEnvConfig | None = None,
        task: str = GO2_ENV_ID,
        **kwargs,
    ):
        from dataclasses import replace

        base = cfg or get_task(task).config_class()
        base = replace(base, sim=replace(base.sim, variant=variant))
        self.env = VelocityEnv(base, num_envs=num_envs, seed=seed, scenario=scenario, **kwargs)
        self.num_envs = num_envs
        obs_dim, act_dim = self.env.num_obs, self.env.num_actions
        self.single_observation_space = spaces.Box(-np.inf, np.inf, (obs_dim,), np.float32)
        self.single_action_space = spaces.Box(-np.inf, np.inf, (act_dim,), np.float32)
        self.observation_space = spaces.Box(-np.inf, np.inf, (num_envs, obs_dim), np.float32)
        self.action_space = spaces.Box(-np.inf, np.inf, (num_envs, act_dim), np.float32)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        obs, critic, _ = self.env.reset(seed=seed)
        return obs.numpy(), {"critic_obs": critic.numpy()}

    def step(self, actions):
        a = torch.as_tensor(np.asarray(actions, dtype=np.float32))
        obs, critic, rew, term, trunc, info = self.env.step(a)
        done = (term | trunc).numpy()
        infos = {"critic_obs": critic.numpy(), "final_critic_obs": info["final_critic_obs"].numpy()}
        if done.any():
            infos["final_obs"] = info["final_obs"].numpy()  # the actor's, as obs is
            infos["_final_obs"] = done
        return obs.numpy(), rew.numpy(), term.numpy(), trunc.numpy(), infos

    def close(self, **kwargs):
        self.env.close()


Go2VectorEnv = VelocityVectorEnv
"""The Go2 task's vector env (the name it had before the task registry)."""
