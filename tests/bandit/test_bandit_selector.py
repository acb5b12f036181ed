"""The vectorised online selector on a tiny fake batched env with known reward distributions."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
import torch

import riskloco.bandit as rb
from riskloco.bandit.analysis import selection_probability
from riskloco.bandit.selector import HISTORY_COLUMNS, OnlineSelector, run_selection


class FakeBatchedEnv:
    """N worlds; the reward of a step is ``mean[a] + noise`` where ``a`` is the (integer)
    action value. Episodes last ``episode_len`` steps and auto-reset. Logs every step."""

    def __init__(self, num_envs, means, *, noise=0.2, episode_len=7, seed=0):
        self.num_envs, self.num_obs, self.num_critic_obs, self.num_actions = num_envs, 2, 2, 1
        self.device = "cpu"
        self.means = torch.as_tensor(means, dtype=torch.float32)
        self.noise, self.episode_len = noise, episode_len
        self.gen = torch.Generator().manual_seed(seed)
        self.t = torch.zeros(num_envs, dtype=torch.long)
        self.actions, self.rewards, self.dones = [], [], []

    def _obs(self):
        return torch.stack([self.t.float(), torch.ones(self.num_envs)], dim=1)

    def reset(self, seed=None):
        self.t.zero_()
        return self._obs(), self._obs(), {}

    def step(self, actions):
        assert actions.shape == (self.num_envs, 1)
        a = actions[:, 0].round().long()
        reward = self.means[a] + self.noise * torch.randn(self.num_envs, generator=self.gen)
        self.t += 1
        truncated = self.t >= self.episode_len
        terminated = torch.zeros(self.num_envs, dtype=torch.bool)
        final = self._obs()
        info = {"final_critic_obs": final}
        if truncated.any():
            info["episode"] = {"length": self.t[truncated].float()}
            self.t[truncated] = 0
        self.actions.append(a.clone())
        self.rewards.append(reward.clone())
        self.dones.append(truncated.clone())
        return self._obs(), self._obs(), reward, terminated, truncated, info


class ConstantPolicy:
    """Outputs action value k for every world; records the batch sizes it was asked for."""

    def __init__(self, k):
        self.k, self.name, self.batch_sizes = k, f"pi{k}", []

    def __call__(self, obs):
        self.batch_sizes.append(obs.shape[0])
        return torch.full((obs.shape[0], 1), float(self.k))


def test_selector_records_blocks_exactly():
    m, t_block, n_blocks = 6, 5, 8
    env = FakeBatchedEnv(m, [0.0, 1.0, 0.5], episode_len=7)  # episodes end inside blocks
    policies = [ConstantPolicy(k) for k in range(3)]
    sel = OnlineSelector(env, policies, "eb-ucb", block_steps=t_block, seed=0)
    df = sel.run(n_blocks)
    assert list(df.columns) == list(HISTORY_COLUMNS)
    assert len(df) == m * n_blocks
    assert sel.steps_done == t_block * n_blocks
    actions = torch.stack(env.actions).numpy()  # [steps, M]
    rewards = torch.stack(env.rewards).double().numpy()
    dones = torch.stack(env.dones).numpy()
    assert actions.shape == (t_block * n_blocks, m)
    for row in df.to_dict("records"):
        sl = slice(row["block"] * t_block, (row["block"] + 1) * t_block)
        assert row["step"] == (row["block"] + 1) * t_block
        # each world ran its selected policy for all T steps of the block
        assert np.all(actions[sl, row["world"]] == row["arm"])
        assert row["policy"] == f"pi{row['arm']}"
        # block return = undiscounted sum of the T rewards, resets inside included
        assert row["return"] == pytest.approx(rewards[sl, row["world"]].sum(), rel=1e-6)
        assert row["episodes_ended"] == dones[sl, row["world"]].sum()
    assert df["episodes_ended"].sum() > 0
    # warm-up: blocks 0, 1, 2 pull arms 0, 1, 2 in every world
    warm = df[df["block"] < 3].pivot(index="world", columns="block", values="arm")
    assert (warm.to_numpy() == np.array([0, 1, 2])).all()
    # each policy was evaluated only on the worlds that chose it: sizes per step sum to M
    sizes = np.zeros(t_block * n_blocks, dtype=int)
    for p in policies:
        per_block = df[df["arm"] == p.k].groupby("block").size()
        calls = [b for b in range(n_blocks) for _ in range(t_block) if b in per_block.index]
        assert p.batch_sizes == [int(per_block[b]) for b in calls]
        sizes[[b * t_block + i for b in per_block.index for i in range(t_block)]] += [
            int(per_block[b]) for b in per_block.index for _ in range(t_block)
        ]
    assert (sizes == m).all()
    # the bandit saw exactly the recorded returns
    means = df.groupby(["world", "arm"])["return"].mean().unstack().to_numpy()
    np.testing.assert_allclose(sel.bandit.means, means, rtol=1e-12)


def test_selector_continues_across_run_calls():
    env = FakeBatchedEnv(3, [0.0, 1.0])
    sel = OnlineSelector(env, [ConstantPolicy(0), ConstantPolicy(1)], "ucb1", block_steps=2)
    sel.run(3)
    df = sel.run(2)
    assert df["block"].max() == 4 and len(df) == 15
    assert df["step"].max() == 10


@pytest.mark.parametrize("name", ["eb-ucb", "thompson", "cvar-ucb"])
def test_selector_converges_to_the_best_policy(name):
    m, t_block = 64, 4
    env = FakeBatchedEnv(m, [0.0, 1.0, 0.2], noise=0.2, episode_len=9)
    policies = [ConstantPolicy(k) for k in range(3)]
    params = {"seed": 0} if name == "thompson" else {}
    df = run_selection(env, policies, block_steps=t_block, n_blocks=400, bandit=name, **params)
    last = df[df["block"] >= 300]
    assert (last["arm"] == 1).mean() > 0.7
    # in (nearly) every world the best policy is the one run most over the last 100 blocks
    mode = last.groupby("world")["arm"].agg(lambda a: np.bincount(a, minlength=3).argmax())
    assert (mode == 1).mean() >= 0.95
    probs = selection_probability(df, steps=[400 * t_block])
    assert probs.loc["pi1"].iloc[0] > 0.7


def test_selector_accepts_a_batched_bandit_and_numpy_policies():
    class NumpyEnv(FakeBatchedEnv):
        def step(self, actions):
            return super().step(torch.as_tensor(np.asarray(actions), dtype=torch.float32))

    env = NumpyEnv(4, [0.0, 1.0])
    bandit = rb.make_batched("sw-eb-ucb", 2, 4, window=10)
    pols = [lambda obs: np.zeros((obs.shape[0], 1)), lambda obs: np.ones((obs.shape[0], 1))]
    df = OnlineSelector(env, pols, bandit, block_steps=3, policy_names=["a", "b"]).run(5)
    assert set(df["policy"]) <= {"a", "b"} and len(df) == 20


def test_selector_rejects_bad_arguments():
    env = FakeBatchedEnv(4, [0.0, 1.0])
    pols = [ConstantPolicy(0), ConstantPolicy(1)]
    for t in (0, -1, 2.5):
        with pytest.raises(ValueError, match="block_steps"):
            OnlineSelector(env, pols, block_steps=t)
    with pytest.raises(ValueError, match="n_blocks"):
        OnlineSelector(env, pols, block_steps=2).run(0)
    with pytest.raises(ValueError, match="M=3"):
        OnlineSelector(env, pols, rb.make_batched("eb-ucb", 2, 3), block_steps=2)
    with pytest.raises(ValueError, match="valid names"):
        OnlineSelector(env, pols, "nope", block_steps=2)
    with pytest.raises(ValueError, match="at least one"):
        OnlineSelector(env, [], block_steps=2)
    with pytest.raises(ValueError, match="names"):
        OnlineSelector(env, pols, block_steps=2, policy_names=["x"])
    assert isinstance(OnlineSelector(env, pols, block_steps=1).history(), pd.DataFrame)
