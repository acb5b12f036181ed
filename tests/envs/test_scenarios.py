"""Each perturbation scenario does what it says (the paper's environment table)."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest
import torch

from riskloco.envs.config import VelocityEnvConfig
from riskloco.envs.mdp.observations import obs_slices
from riskloco.envs.perturbations import ActionDelay, BrownianLinVelBias, ObservationJitter
from riskloco.envs.scenarios import PAPER_SCENARIOS, SCENARIOS, apply_scenario, parse_scenarios
from riskloco.envs.velocity import VelocityEnv


def env_for(scenario: str, n: int = 16, **kw) -> VelocityEnv:
    return VelocityEnv(VelocityEnvConfig(num_envs=n, scenario=scenario, **kw))


def test_unknown_scenario_lists_valid_ones():
    with pytest.raises(ValueError) as e:
        parse_scenarios("nominal,volcano")
    msg = str(e.value)
    assert "volcano" in msg and all(name in msg for name in PAPER_SCENARIOS)


def test_all_expands_to_nominal_and_the_paper_eight():
    assert parse_scenarios("all") == ["nominal", *PAPER_SCENARIOS]
    assert len(PAPER_SCENARIOS) == 8


def test_scenarios_compose():
    cfg = apply_scenario(VelocityEnvConfig(scenario="push+friction"))
    assert cfg.perturbations.push_interval_s == 5.0
    assert cfg.perturbations.friction_range == (0.3, 0.7)


def test_delay_queue_shifts_targets_by_exact_substeps():
    # 10 physics substeps of delay with decimation 4: control step t applies, in its four
    # substeps, the targets commanded at substeps 4t-10 .. 4t-7, i.e. steps t-3 (x2), t-2 (x2)
    d = ActionDelay(num_envs=1, num_joints=1, delay_substeps=10, decimation=4)
    applied = [d(torch.tensor([[float(t)]]))[0, :, 0].tolist() for t in range(8)]
    for t in range(3, 8):
        assert applied[t] == [t - 3, t - 3, t - 2, t - 2]
    assert applied[0] == [0, 0, 0, 0]  # filled with the first command at reset


def test_delay_scenario_is_0_05_s():
    env = env_for("delay", n=2)
    assert env.action_delay is not None and env.action_delay.delay == 10
    env.reset()
    env.step(torch.zeros(2, 12))


def test_delay_in_env_shifts_applied_targets():
    """Step an env whose delay equals exactly one control step (4 substeps): the targets the
    sim receives are the previous step's."""
    cfg = VelocityEnvConfig(num_envs=1)
    cfg = replace(cfg, perturbations=replace(cfg.perturbations, action_delay_s=0.02))
    env = VelocityEnv(cfg)
    env.reset()
    seen = []
    real_step = env.sim.step

    def spy(targets):
        seen.append(targets.clone())
        return real_step(targets)

    env.sim.step = spy
    acts = [torch.full((1, 12), 0.1 * k) for k in range(4)]
    for a in acts:
        env.step(a)
    expected_prev = env.default_joint_pos + 0.25 * acts[1]
    assert torch.allclose(seen[2][0, 0], expected_prev)  # step 2 applies step 1's targets


def test_jitter_replaces_about_60_percent():
    gen = torch.Generator().manual_seed(0)
    j = ObservationJitter(num_envs=2000, obs_dim=3, prob=0.6, max_lag=3, gen=gen)
    rates = []
    for t in range(30):
        obs = torch.full((2000, 3), float(t))
        out = j(obs)
        if t >= 3:
            replaced = out[:, 0] != t
            assert torch.equal(replaced, j.replaced)
            # a replaced obs is 1..3 steps old
            lag = t - out[:, 0]
            assert lag.min() >= 0 and lag.max() <= 3
            rates.append(replaced.float().mean().item())
    assert abs(sum(rates) / len(rates) - 0.6) < 0.02


def test_jitter_scenario_env_runs():
    env = env_for("jitter", n=4)
    env.reset()
    for _ in range(3):
        env.step(torch.zeros(4, 12))


def test_brownian_bias_grows_like_a_random_walk():
    gen = torch.Generator().manual_seed(0)
    b = BrownianLinVelBias(num_envs=4000, drift=0.0, sigma=0.01, gen=gen)
    obs = torch.zeros(4000, 48)
    stds = {}
    for t in range(1, 101):
        out = b(obs)
        if t in (25, 100):
            stds[t] = out[:, obs_slices()["base_lin_vel"]].std().item()
    # std grows like sqrt(t): ratio sqrt(100/25) = 2
    assert stds[100] / stds[25] == pytest.approx(2.0, rel=0.1)
    assert stds[100] == pytest.approx(0.01 * math.sqrt(100), rel=0.1)


def test_brownian_drift_moves_the_mean():
    gen = torch.Generator().manual_seed(0)
    b = BrownianLinVelBias(num_envs=1000, drift=1e-3, sigma=1e-2, gen=gen)
    obs = torch.zeros(1000, 48)
    for _ in range(200):
        out = b(obs)
    assert out[:, 0].mean().item() == pytest.approx(0.2, abs=0.03)
    b.reset(torch.arange(1000))
    assert torch.all(b.bias == 0)


def test_friction_in_range_and_differs_between_worlds():
    env = env_for("friction", n=32)
    mu = env.friction
    assert mu.min() >= 0.3 and mu.max() <= 0.7 and mu.std() > 0.05


def test_gain_scenario_range():
    env = env_for("gain", n=64)
    env.reset()
    kp = env.kp[:, 0]
    assert kp.min() >= 10.0 and kp.max() <= 50.0 and kp.std() > 5.0


def test_push_happens_at_the_stated_period():
    env = env_for("push", n=64)
    assert env.push_steps == 250  # 5 s at 50 Hz
    env.reset()
    pushed = []
    real = env.sim.add_base_velocity

    def spy(ids, dv):
        pushed.append((env.total_steps, ids.clone(), dv.clone()))
        real(ids, dv)

    env.sim.add_base_velocity = spy
    for _ in range(501):
        env.step(torch.zeros(64, 12))
    times: dict[int, list[int]] = {}
    for t, ids, dv in pushed:
        assert dv[:, 2].abs().max() == 0 and dv[:, :2].abs().max() <= 1.0
        for i in ids.tolist():
            times.setdefault(i, []).append(t)
    # every world is pushed twice in 501 steps, exactly 250 steps apart, at its own phase
    assert len(times) == 64
    assert all(len(v) == 2 and v[1] - v[0] == 250 for v in times.values())
    assert len({v[0] for v in times.values()}) > 20


def test_incline_contacts_follow_the_slope():
    env = env_for("incline", n=8)
    env.reset()
    xy = torch.tensor([[0.0, 0.0], [1.0, 0.0], [-1.0, 0.5]])
    expected = xy[:, 0] * math.tan(math.radians(20.0))
    assert torch.allclose(env.sim.ground_height(xy), expected, atol=1e-4)
    for _ in range(10):
        env.step(torch.zeros(8, 12))
    f = env.frame
    touching = f.foot_contact
    assert touching.any()
    fz = f.foot_pos_w[..., 2][touching]
    fx = f.foot_pos_w[..., 0][touching]
    # a touching foot (sphere radius 0.022) sits on the tilted plane, not on z = 0
    assert torch.allclose(fz, fx * math.tan(math.radians(20.0)), atol=0.04)


def test_rough_terrain_heights():
    env = env_for("rough", n=2)
    xs = torch.linspace(-3, 3, 200)
    xy = torch.stack(torch.meshgrid(xs, xs, indexing="ij"), -1).reshape(-1, 2)
    h = env.sim.ground_height(xy)
    assert 0.07 < float(h.max() - h.min()) <= 0.10 + 1e-6


def test_every_named_scenario_builds_and_steps():
    for name in SCENARIOS:
        env = env_for(name, n=2)
        env.reset()
        _, _, rew, *_ = env.step(torch.zeros(2, 12))
        assert torch.isfinite(rew).all(), name
