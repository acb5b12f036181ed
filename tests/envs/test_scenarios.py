"""Each perturbation scenario does what it says (the paper's environment table)."""

from __future__ import annotations

import math
from dataclasses import replace

import mujoco
import numpy as np
import pytest
import torch

from riskloco.envs.config import VelocityEnvConfig
from riskloco.envs.mdp.observations import obs_slices
from riskloco.envs.perturbations import ActionDelay, BrownianLinVelBias, ObservationJitter
from riskloco.envs.scenarios import (
    MISMATCH_SCENARIOS,
    PAPER_SCENARIOS,
    SCENARIOS,
    apply_scenario,
    parse_scenarios,
)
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


def test_delay_scenario_reaches_mujoco_ctrl():
    """0.05 s = 10 physics steps: at control step t the last substep applies the targets of
    step t-2 (see the queue test above); read back from MuJoCo's ctrl."""
    env = env_for("delay", n=2)
    assert env.action_delay is not None and env.action_delay.delay == 10
    env.reset()
    acts = [torch.full((2, 12), 0.1 * k) for k in range(6)]
    for t, a in enumerate(acts):
        env.step(a)
        if t >= 3:
            want = (env.default_joint_pos + 0.25 * acts[t - 2][0]).double().numpy()
            np.testing.assert_allclose(env.sim.get_data(0).ctrl[:12], want, atol=1e-6)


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
    b.reset(torch.arange(1000))  # an episode reset keeps the bias (the robot's, not the episode's)
    assert out[:, 0].mean().item() == pytest.approx(b.bias[:, 0].mean().item(), abs=1e-6)
    b.restart()  # a new run starts afresh
    assert torch.all(b.bias == 0)


def _no_noise(scenario: str, n: int, **kw) -> VelocityEnv:
    cfg = VelocityEnvConfig(num_envs=n, scenario=scenario, **kw)
    return VelocityEnv(replace(cfg, noise=replace(cfg.noise, enabled=False)))


def test_jitter_scenario_reaches_the_actor_observation():
    """The actor's observation (noise off) is the critic's of 0..3 steps before, replaced in
    about 60% of steps; the critic's is never delayed."""
    env = _no_noise("jitter", n=256)
    obs, critic, _ = env.reset()
    hist = [critic]
    replaced, total = 0, 0
    for _ in range(20):
        obs, critic, _, term, trunc, _ = env.step(torch.zeros(256, 12))
        hist.append(critic)
        live = ~(term | trunc)
        lags = torch.stack([(obs == h).all(dim=1) for h in hist[::-1][:4]], dim=1)  # [N, 4]
        assert lags[live].any(dim=1).all()  # always one of the last 4 observations
        replaced += int((~lags[live, 0]).sum())
        total += int(live.sum())
    assert replaced / total == pytest.approx(0.6, abs=0.05)


def test_brownian_bias_persists_across_episode_resets():
    """Actor minus critic linear velocity (noise off) is the bias: it carries on through the
    episode resets, has the stationary mean drift * period / 2 = 0.25 m/s per axis, and
    stays within what 10 s of drift allows."""
    env = _no_noise("brownian", n=512, episode_length_s=0.2)  # 10-step episodes
    sl = obs_slices()["base_lin_vel"]
    obs, critic, _ = env.reset()
    prev = obs[:, sl] - critic[:, sl]
    jumps = []
    for _ in range(40):
        obs, critic, _, term, trunc, _ = env.step(torch.zeros(512, 12))
        bias = obs[:, sl] - critic[:, sl]
        done = term | trunc
        step = (bias - prev).abs().max(dim=1).values
        restarted = env.obs_transforms[0].age == 0
        jumps.append(step[done & ~restarted])
        prev = bias
    jumps = torch.cat(jumps)
    assert jumps.numel() > 500  # many episodes ended...
    assert jumps.max() < 0.06  # ...and the bias went on (one step moves ~1e-3 + 1e-2 N(0,1))
    assert prev.mean().item() == pytest.approx(0.25, abs=0.03)
    assert prev.max().item() < 0.5 + 5 * 0.01 * math.sqrt(500)


def test_brownian_bias_restarts_with_its_period():
    gen = torch.Generator().manual_seed(0)
    b = BrownianLinVelBias(num_envs=3, drift=1e-3, sigma=0.0, gen=gen, period_steps=50)
    obs = torch.zeros(3, 48)
    sl = obs_slices()["base_lin_vel"]
    seen = torch.stack([b(obs)[:, sl][:, 0] for _ in range(120)])  # [T, 3]
    assert seen.max().item() <= 50 * 1e-3 + 1e-6
    # each world restarts twice or three times in 120 steps, then ramps by the drift
    restarts = (seen == 0).sum(dim=0)
    assert ((restarts >= 2) & (restarts <= 3)).all()
    d = torch.diff(seen, dim=0)
    assert torch.allclose(d[d > 0], torch.tensor(1e-3), atol=1e-6)


def test_friction_scenario_reaches_mujoco_contacts():
    """Every contact MuJoCo makes carries the world's drawn friction, and the robot stands.

    Right after a spawn the feet land and bounce, so which feet touch at a given step is not
    something MuJoCo promises across versions (4.0.0 and 4.1.0 differ there in the last
    digits). What matters is checked instead: over 1.2 s of standing, each contact that
    exists has the world's coefficient, and once settled every world stands on four feet
    with its base above 0.2 m.
    """
    n = 8
    env = env_for("friction", n=n)
    mu = env.friction
    assert mu.min() >= 0.3 and mu.max() <= 0.7 and mu.std() > 0.05
    env.reset()
    seen = np.zeros(n, dtype=int)
    for t in range(60):
        env.step(torch.zeros(n, 12))
        for i in range(n):
            d = env.sim.get_data(i)
            got = [d.contact[k].friction[0] for k in range(d.ncon)]
            np.testing.assert_allclose(got, float(mu[i]), rtol=1e-6)
            seen[i] += d.ncon
            if t >= 50:  # settled: standing on four feet, upright, base off the ground
                assert d.ncon == 4, (i, t, d.ncon)
    assert (seen > 0).all()
    assert (env.sim.qpos[:, 2] > 0.2).all()


def test_gain_scenario_reaches_mujoco_actuators():
    env = env_for("gain", n=64)
    env.reset()
    gp = env.sim._batch.expanded("actuator_gainprm")  # MuJoCo's per-world model field
    bp = env.sim._batch.expanded("actuator_biasprm")
    kp = gp[:, :12, 0]
    assert kp.min() >= 10.0 and kp.max() <= 50.0 and kp.std() > 5.0
    np.testing.assert_allclose(bp[:, :12, 1], -kp)
    np.testing.assert_allclose(kp, env.kp.double().numpy(), rtol=1e-6)


def test_push_every_evaluation_episode_and_reaches_mujoco():
    """Every 100-step episode that lives past 1.75 s meets a push; each push changes MuJoCo's
    base velocity by exactly dv."""
    env = env_for("push", n=64, episode_length_s=2.0)
    assert env.push_steps == 250  # 5 s at 50 Hz
    env.reset()
    when: list[int] = []
    pushed = torch.zeros(64, dtype=torch.bool)
    real = env.sim.add_base_velocity

    def spy(ids, dv):
        before = env.sim.qvel[ids.numpy(), :3].copy()
        real(ids, dv)
        np.testing.assert_allclose(env.sim.qvel[ids.numpy(), :3] - before, dv.numpy(), atol=1e-6)
        assert dv[:, 2].abs().max() == 0 and dv[:, :2].abs().max() <= 1.0
        when.extend(env.episode_step[ids].tolist())
        pushed[ids] = True

    env.sim.add_base_velocity = spy
    lived = 0
    for _ in range(300):
        _, _, _, term, trunc, info = env.step(torch.zeros(64, 12))
        done = term | trunc
        if done.any():
            long = info["episode"]["length"] >= 89  # past the latest first push
            assert pushed[done][long].all()
            lived += int(long.sum())
            pushed[done] = False
    assert lived > 100
    assert min(when) >= 12 and max(when) <= 88  # U(0.25, 1.75) s into the episode


def test_push_repeats_every_interval_within_an_episode():
    env = env_for("push", n=8, episode_length_s=8.0)
    env.reset()
    steps: dict[int, list[int]] = {}
    real = env.sim.add_base_velocity

    def spy(ids, dv):
        for i in ids.tolist():
            steps.setdefault(i, []).append(int(env.episode_step[i]))
        real(ids, dv)

    env.sim.add_base_velocity = spy
    for _ in range(399):
        _, _, _, term, _, _ = env.step(torch.zeros(8, 12))
        for i in torch.nonzero(term).squeeze(1).tolist():
            steps.pop(i, None)  # a fall restarts the schedule
    assert steps
    for v in steps.values():
        assert 12 <= v[0] <= 88 and all(b - a == 250 for a, b in zip(v, v[1:]))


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


def test_rough_terrain_reaches_mujoco():
    env = env_for("rough", n=2)
    m = env.sim.model
    assert any(m.geom_type[i] == mujoco.mjtGeom.mjGEOM_HFIELD for i in range(m.ngeom))
    xs = torch.linspace(-3, 3, 200)
    xy = torch.stack(torch.meshgrid(xs, xs, indexing="ij"), -1).reshape(-1, 2)
    h = env.sim.ground_height(xy)
    assert 0.07 < float(h.max() - h.min()) <= 0.10 + 1e-6
    # MuJoCo's own surface (rays) is rough where the robots walk
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    gid = np.zeros(1, np.int32)
    base = m.body("base").id
    down = np.array([0, 0, -1.0])
    z = [
        10.0 - mujoco.mj_ray(m, d, np.array([x, 0.3, 10.0]), down, None, 1, base, gid)
        for x in np.linspace(-1.0, 1.0, 41)
    ]
    assert np.ptp(z) > 0.05


def test_mismatch_worlds_reach_mujoco_model_fields():
    env = env_for("damping+mass+motor+foot_friction", n=16)
    b = env.sim._batch
    dd = b.expanded("dof_damping")[:, 6:]
    assert dd.min() >= 0.1 and dd.max() <= 2.0 and dd[:, 0].std() > 0.2
    np.testing.assert_allclose(dd[:, 0], env.joint_damping.double().numpy(), rtol=1e-6)
    base = env.sim.model.body("base").id
    m3 = b.get_model(3)
    assert m3.body_mass[base] == pytest.approx(6.921 + float(env.trunk_mass_add[3]), rel=1e-6)
    fr = b.expanded("actuator_forcerange")[:, :12, 1]
    np.testing.assert_allclose(fr[:, 0] / 23.5, env.motor_strength.double().numpy(), rtol=1e-6)
    assert 0.7 <= env.motor_strength.min() and env.motor_strength.max() <= 1.0
    env.reset()
    for _ in range(10):
        env.step(torch.zeros(16, 12))
    feet = {env.sim.model.geom(n).id for n in ("FL", "FR", "RL", "RR")}
    for i in (0, 5):
        d = env.sim.get_data(i)
        mus = [d.contact[k].friction[0] for k in range(d.ncon) if {*d.contact[k].geom} & feet]
        assert mus
        np.testing.assert_allclose(mus, float(env.foot_friction[i]), rtol=1e-6)
    assert set(MISMATCH_SCENARIOS) <= set(SCENARIOS)
    assert parse_scenarios("mismatch") == list(MISMATCH_SCENARIOS)


def test_motor_strength_changes_the_torque_mujoco_applies():
    """A weaker motor saturates lower: at strength 0.5 a large error gets half the saturated
    torque (MuJoCo's jointactuatorfrc sensor at the first substep, joint at rest)."""
    from riskloco.sim import BatchSim, SimConfig

    sim = BatchSim(SimConfig(), num_worlds=2)
    sim.set_motor_strength(np.array([1.0, 0.5]))
    qpos = sim.default_qpos.repeat(2, 1)
    qpos[:, 2] = 1.0  # in the air
    sim.reset_worlds([0, 1], qpos, np.zeros((2, 18)))
    tgt = sim.default_qpos[7:].repeat(2, 1)
    tgt[:, 0] += 2.0  # u = 50 N m on FL hip
    sim.step(tgt)
    tau = sim._rec_out["sensordata"][:, 0, sim._s_tau[0]]
    np.testing.assert_allclose(tau, [23.5, 11.75], rtol=1e-6)


def test_every_named_scenario_builds_and_steps():
    for name in SCENARIOS:
        env = env_for(name, n=2)
        env.reset()
        _, _, rew, *_ = env.step(torch.zeros(2, 12))
        assert torch.isfinite(rew).all(), name


def test_a_scenario_is_checked_when_the_config_is_built_and_resolved_on_demand():
    with pytest.raises(ValueError, match=r"scenario must be a known scenario .*got 'lava' in"):
        VelocityEnvConfig(scenario="push+lava")
    cfg = VelocityEnvConfig(scenario="push+friction")
    from riskloco.envs.scenarios import apply_scenario

    world = apply_scenario(cfg)
    assert world.perturbations.push_interval_s > 0 and world.perturbations != cfg.perturbations
    assert apply_scenario(world) == world  # scenarios set absolute values
    assert apply_scenario(VelocityEnvConfig()) == VelocityEnvConfig()  # nominal changes nothing
