"""The trainer drives a gymnasium vector env through riskloco.envs.gym_compat."""

import pytest
import torch

from riskloco.envs.gym_compat import GymBatchedEnv, make_gym_batched
from riskloco.rl.runner import Runner

from .conftest import small_cfg


def test_adapter_contract_and_final_obs():
    env = make_gym_batched("Pendulum-v1", num_envs=3, seed=0)
    obs, cobs, info = env.reset(seed=0)
    assert obs.shape == (3, 3) and obs.dtype == torch.float32 and torch.equal(obs, cobs)
    ended = 0
    for _ in range(200):  # Pendulum times out after 200 steps
        obs, cobs, rew, term, trunc, info = env.step(torch.zeros(3, 1))
        assert rew.shape == (3,) and term.dtype == torch.bool
        assert info["final_critic_obs"].shape == (3, 3)
        if bool(trunc.any()):
            ended += 1
            assert "episode" in info and info["episode"]["length"].tolist() == [200] * 3
            # the final obs is the old episode's last state, obs the new episode's first
            assert not torch.equal(info["final_critic_obs"], obs)
    assert ended == 1
    env.close()


def test_adapter_refuses_next_step_mode():
    import gymnasium as gym

    vec = gym.make_vec("Pendulum-v1", num_envs=2, vectorization_mode="sync")
    with pytest.raises(ValueError, match="SAME_STEP"):
        GymBatchedEnv(vec, "Pendulum-v1")
    vec.close()


def test_runner_trains_on_gymnasium_env():
    cfg = small_cfg("cvar-ppo", env_id="Pendulum-v1", num_envs=4, iters=2)
    env = make_gym_batched("Pendulum-v1", num_envs=4, seed=0)
    r = Runner(env, cfg, None)
    r.learn()
    assert r.iteration == 2
    env.close()
