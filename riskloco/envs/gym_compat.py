"""Wrap a gymnasium vector env with Box spaces into riskloco's batched env API
(docs/CONTRACTS.md): torch tensors, auto-reset inside ``step``, ``info["final_critic_obs"]``
for time-out bootstrapping, ``info["episode"]`` for the episodes that ended.

gymnasium 1.x autoreset modes: in ``NEXT_STEP`` (the default) the step after an episode end
only resets (its action is ignored); in ``SAME_STEP`` the env resets inside the step that ended
the episode, returns the new episode's first observation and puts the last one in
``info["final_obs"]`` (an object array, ``info["_final_obs"]`` its mask). The batched contract
is exactly SAME_STEP, so :func:`make_gym_batched` builds the vector env with
``vector_kwargs={"autoreset_mode": AutoresetMode.SAME_STEP}`` (sync vectorisation) and the
adapter refuses any other mode.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from riskloco.envs.tiny import EpisodeTracker

__all__ = ["GymBatchedEnv", "make_gym_batched"]


class GymBatchedEnv:
    """Adapter: gymnasium.vector.VectorEnv (Box obs/actions, SAME_STEP autoreset) -> batched API.

    The critic sees the same observation as the actor (num_critic_obs == num_obs).
    """

    device = torch.device("cpu")
    supports_exact_resume = False

    def __init__(self, vec_env: Any, env_id: str = "", clip_actions: bool = True):
        import gymnasium as gym
        from gymnasium.vector import AutoresetMode

        self.vec = vec_env
        self.env_id = env_id
        obs_space = vec_env.single_observation_space
        act_space = vec_env.single_action_space
        if not isinstance(obs_space, gym.spaces.Box) or not isinstance(act_space, gym.spaces.Box):
            raise TypeError(
                f"{env_id or vec_env}: riskloco drives Box observation and action spaces only, "
                f"got {type(obs_space).__name__} / {type(act_space).__name__}"
            )
        mode = vec_env.metadata.get("autoreset_mode", AutoresetMode.NEXT_STEP)
        if isinstance(mode, str):
            mode = AutoresetMode(mode)
        if mode != AutoresetMode.SAME_STEP:
            raise ValueError(
                f"{env_id}: the vector env uses autoreset mode {mode}; build it with "
                "vector_kwargs={'autoreset_mode': AutoresetMode.SAME_STEP} (make_gym_batched does)"
            )
        self.num_envs = int(vec_env.num_envs)
        self.obs_shape = obs_space.shape
        self.num_obs = int(np.prod(obs_space.shape))
        self.num_critic_obs = self.num_obs
        self.num_actions = int(np.prod(act_space.shape))
        self.act_shape = act_space.shape
        low, high = np.asarray(act_space.low, np.float64), np.asarray(act_space.high, np.float64)
        self._clip = clip_actions and bool(np.isfinite(low).all() and np.isfinite(high).all())
        self._low = torch.as_tensor(low.reshape(-1), dtype=torch.float32)
        self._high = torch.as_tensor(high.reshape(-1), dtype=torch.float32)
        self._act_dtype = act_space.dtype
        self._episodes = EpisodeTracker(self.num_envs)

    def _obs(self, obs: np.ndarray) -> torch.Tensor:
        return torch.as_tensor(np.asarray(obs, dtype=np.float32).reshape(self.num_envs, -1))

    def reset(self, seed: int | None = None):
        obs, _info = self.vec.reset(seed=seed)
        self._episodes.reset()
        o = self._obs(obs)
        return o, o.clone(), {}

    def step(self, actions: torch.Tensor):
        a = actions.detach().reshape(self.num_envs, self.num_actions).float()
        if self._clip:
            a = torch.maximum(torch.minimum(a, self._high), self._low)
        a_np = a.numpy().astype(self._act_dtype).reshape(self.num_envs, *self.act_shape)
        obs, rew, term, trunc, info = self.vec.step(a_np)
        o = self._obs(obs)
        reward = torch.as_tensor(np.asarray(rew, dtype=np.float32))
        terminated = torch.as_tensor(np.asarray(term, dtype=bool))
        truncated = torch.as_tensor(np.asarray(trunc, dtype=bool)) & ~terminated
        final = o.clone()
        mask = info.get("_final_obs")
        if mask is not None and np.any(mask):
            idx = np.nonzero(mask)[0]
            fin = np.stack(
                [np.asarray(info["final_obs"][i], dtype=np.float32).reshape(-1) for i in idx]
            )
            final[torch.as_tensor(idx)] = torch.as_tensor(fin)
        out_info: dict[str, Any] = {"final_critic_obs": final, "log": {}}
        self._episodes.step(reward, terminated | truncated, out_info)
        return o, o.clone(), reward, terminated, truncated, out_info

    def close(self) -> None:
        self.vec.close()

    def spec(self) -> dict:
        return {
            "env_id": self.env_id,
            "num_obs": self.num_obs,
            "num_critic_obs": self.num_critic_obs,
            "num_actions": self.num_actions,
            "env_config": {},
        }


def make_gym_batched(env_id: str, num_envs: int = 1, seed: int = 0, **kwargs: Any) -> GymBatchedEnv:
    """gymnasium.make_vec(env_id, num_envs, sync, SAME_STEP autoreset, **kwargs) wrapped as a
    batched env. ``seed`` is used by the first reset the trainer makes."""
    import gymnasium as gym
    from gymnasium.vector import AutoresetMode

    vec = gym.make_vec(
        env_id,
        num_envs=num_envs,
        vectorization_mode="sync",
        vector_kwargs={"autoreset_mode": AutoresetMode.SAME_STEP},
        **kwargs,
    )
    return GymBatchedEnv(vec, env_id=env_id)
