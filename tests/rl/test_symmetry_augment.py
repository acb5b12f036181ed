"""``ppo.symmetry = "augment"``: every sample is learnt from twice, the mirrored copy with the
behaviour policy's own log-probability and value at the mirrored state; the observation
normaliser stays symmetric; an env without a mirror is refused by name."""

from __future__ import annotations

from dataclasses import replace

import pytest
import torch

from riskloco.envs.mdp.symmetry import Mirror
from riskloco.rl.algorithms import make_algorithm
from riskloco.rl.config import config_hash
from riskloco.rl.networks import gaussian_log_prob

from .conftest import small_cfg, tiny_env

OBS, ACT, N, T = 4, 2, 6, 5
# swap the two halves and negate the second dim of each (a signed involution)
MO = Mirror(torch.tensor([2, 3, 0, 1]), torch.tensor([1.0, -1.0, 1.0, -1.0]))
MA = Mirror(torch.tensor([1, 0]), torch.tensor([-1.0, -1.0]))


def _filled(algo: str = "ppo", mirrors: bool = True):
    cfg = small_cfg(algo, num_envs=N, num_steps=T, ppo={"num_epochs": 1, "num_minibatches": 1})
    a = make_algorithm(cfg, OBS, OBS, ACT, N)
    if mirrors:
        a.set_mirrors(MO, MO, MA)
    g = torch.Generator().manual_seed(0)
    for _ in range(T):
        obs = torch.randn(N, OBS, generator=g) * 3 + 1
        a.act(obs, obs.clone())
        z = torch.zeros(N, dtype=torch.bool)
        a.process_env_step(torch.rand(N, generator=g), z, z, {})
    a.compute_returns(torch.randn(N, OBS, generator=g))
    return a


def test_the_update_sees_every_sample_and_its_mirror(monkeypatch):
    a = _filled()
    ro = a.storage.data
    B = T * N
    obs = ro.obs.reshape(B, -1).clone()
    acts = ro.actions.reshape(B, -1).clone()
    means = ro.means.reshape(B, -1).clone()
    logp = ro.log_probs.reshape(B).clone()
    with torch.no_grad():  # the critic at the mirrored states, before the update moves it
        v_m = a.value_norm.denormalize(a.model.critic_out(MO(ro.critic_obs.reshape(B, -1))))
    seen = {}
    real = a.run_epochs

    def spy(batch, spec, log_std_old, it):
        seen["b"] = batch
        return real(batch, spec, log_std_old, it)

    monkeypatch.setattr(a, "run_epochs", spy)
    a.update(0)
    b = seen["b"]
    assert b.size == 2 * B
    assert torch.equal(b.obs[:B], obs) and torch.equal(b.obs[B:], MO(obs))
    assert torch.equal(b.actions[B:], MA(acts))
    # the mirror image of the behaviour policy collected the mirrored samples: its mean is
    # the mirrored mean, and the mirrored action has the original's density under it
    assert torch.equal(b.old_means[B:], MA(means))
    assert torch.equal(b.old_log_probs[B:], logp)
    std = ro.log_std[MA.perm]
    assert torch.allclose(gaussian_log_prob(MA(acts), MA(means), std), logp, atol=1e-5)
    assert b.collected is not None and b.collected[:B].all() and not b.collected[B:].any()
    assert torch.equal(b.advantages[B:], b.advantages[:B])
    assert torch.equal(b.returns[B:], b.returns[:B])
    assert torch.allclose(b.old_value_out[B:, 0], a.value_norm.normalize(v_m)[:, 0], atol=1e-6)


def test_the_observation_normaliser_is_symmetric_with_mirrors():
    x = torch.randn(20, OBS) * 2 + 3
    sym = _filled(mirrors=True).obs_norm
    assert torch.allclose(sym(MO(x)), MO(sym(x)), atol=1e-5)
    plain = _filled(mirrors=False).obs_norm
    assert not torch.allclose(plain(MO(x)), MO(plain(x)), atol=1e-2)


def test_capped_ppo_budget_dim_keeps_its_place():
    a = _filled("capped-ppo")
    mo, mc, ma = a.mirrors
    assert mo.dim == OBS + a.obs_extra and mc.dim == OBS + a.obs_extra and ma.dim == ACT
    x = torch.randn(3, OBS + a.obs_extra)
    assert torch.equal(mo(x)[:, OBS:], x[:, OBS:])


def test_mirrors_of_the_wrong_size_are_refused():
    a = make_algorithm(small_cfg(num_envs=N), OBS, OBS, ACT, N)
    with pytest.raises(ValueError, match=r"mirrors of sizes \(4, 4, 4\)"):
        a.set_mirrors(MO, MO, MO)


def test_an_env_without_mirrors_is_refused_by_the_flag_name():
    from riskloco.rl.runner import Runner

    cfg = small_cfg(ppo={"symmetry": "augment"})
    with pytest.raises(ValueError, match="--ppo.symmetry augment: env 'riskloco/Tiny-v0'"):
        Runner(tiny_env(cfg), cfg, None)


def test_go2_training_with_augmentation_runs_and_keeps_the_default_hash(tmp_path):
    from riskloco.rl.config import Go2EnvConfig, PolicyConfig, PPOConfig, RunnerConfig, TrainConfig
    from riskloco.rl.runner import Runner

    cfg = TrainConfig(
        total_steps=2 * 8 * 16,
        env=Go2EnvConfig(num_envs=16),
        policy=PolicyConfig(hidden_dims=(16, 16)),
        ppo=PPOConfig(num_steps=8, num_epochs=1, num_minibatches=2, symmetry="augment"),
        runner=RunnerConfig(tensorboard=False, progress=False),
    )
    r = Runner(cfg.make_env(), cfg, None)
    assert r.algo.mirrors is not None
    r.learn()
    assert r.iteration == 2
    off = replace(cfg, ppo=replace(cfg.ppo, symmetry="none"))
    assert config_hash(cfg) != config_hash(off)
    base = replace(off, ppo=PPOConfig(num_steps=8, num_epochs=1, num_minibatches=2))
    assert config_hash(off) == config_hash(base)


def test_the_learning_rate_schedule_sees_the_kl_of_the_collected_samples_only():
    """A policy far from symmetric: its mirrored copies are far from their (mirrored) old
    policy whatever the step; counted in the KL they would drive the adaptive rate down."""
    from riskloco.rl.algorithms.base import gaussian_kl_mean
    from riskloco.rl.losses import Minibatch, gaussian_kl

    g = torch.Generator().manual_seed(1)
    old = torch.randn(8, ACT, generator=g)
    new = old + 0.01
    new[4:] += 3.0  # the mirrored half: the asymmetry, not the update
    z, ls = torch.zeros(8), torch.zeros(ACT)
    mb = Minibatch(torch.zeros(8, OBS), torch.zeros(8, OBS), torch.zeros(8, ACT), z, old, z, z,
                   torch.zeros(8, 1), collected=torch.arange(8) < 4)  # fmt: skip
    want = gaussian_kl(old[:4], ls, new[:4], ls).mean().item()
    assert gaussian_kl_mean(mb, ls, new, ls) == pytest.approx(want)
    assert gaussian_kl_mean(replace(mb, collected=None), ls, new, ls) > 100 * want
    assert gaussian_kl_mean(mb.select(torch.tensor([5, 6])), ls, new[[5, 6]], ls) == 0.0
