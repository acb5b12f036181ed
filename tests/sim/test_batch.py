"""BatchSim: standing, kinematics against MuJoCo's sensors, masks, gains, determinism."""

import math

import mujoco
import numpy as np
import pytest
import torch

from riskloco.robots import go2
from riskloco.sim import BatchSim, SceneConfig, SimConfig


def _home(sim, n):
    return sim.default_qpos.repeat(n, 1), torch.zeros(n, 18)


def _hold(sim, n, steps):
    tgt = sim.default_qpos[7:].repeat(n, 1)
    frames = [sim.step(tgt) for _ in range(steps)]
    return frames


@pytest.mark.parametrize("variant", go2.VARIANTS)
def test_stands_5s_at_home_pose(variant):
    sim = BatchSim(SimConfig(variant=variant), num_worlds=2)
    assert sim.nq == 19 and sim.nv == 18 and sim.control_dt == pytest.approx(0.02)
    frames = _hold(sim, 2, int(5.0 / sim.control_dt))
    z = torch.stack([f.base_pos_w[:, 2] for f in frames])
    gz = torch.stack([f.projected_gravity_b[:, 2] for f in frames])
    # dropped from 0.4 m (the feet start about 7 cm up), the soft kp = 25 legs dip once
    # (to about 0.23 / 0.24 m) and settle at about 0.26 (fast) / 0.28 m (accurate)
    landed = int(1.0 / sim.control_dt)
    assert z.min() > 0.2, z.min()
    assert z[landed:].min() > 0.25, z[landed:].min()
    # it stands: the fast variant's pyramidal soft cone lets the feet creep outwards about
    # 3 mm/s under the splayed legs' load (the base sinks 1 cm in 3 s; a converged solve of
    # that cone, 4+ iterations, creeps more than the unconverged 2 did), the accurate one holds
    assert (z[-1] - z[2 * landed]).abs().max() < (0.015 if variant == "fast" else 0.002)
    assert gz.max() < -0.98  # level within about 11 degrees
    last = frames[-1]
    assert last.foot_contact.all() and not last.base_contact.any() and not last.diverged.any()
    # the PD torque at the last step: gravity load, inside the limits
    assert (
        last.joint_torque.abs() <= torch.as_tensor(go2.TORQUE_LIMITS, dtype=torch.float32) + 1e-4
    ).all()
    assert (last.joint_torque_sq > 0).any()


def test_frame_matches_mujoco_sensors_on_random_state():
    """Kinematic fields from qpos/qvel == framequat / velocimeter / gyro / site positions."""
    sim = BatchSim(SimConfig(), num_worlds=3)
    rng = np.random.default_rng(1)
    qpos, qvel = _home(sim, 3)
    qpos = qpos.double().numpy()
    quat = rng.standard_normal((3, 4))
    qpos[:, 3:7] = quat / np.linalg.norm(quat, axis=1, keepdims=True)
    qpos[:, :3] = rng.uniform(-1, 1, (3, 3))
    qpos[:, 7:] += 0.3 * rng.standard_normal((3, 12))
    qvel = rng.standard_normal((3, 18))
    sim.reset_worlds(torch.arange(3), qpos, qvel)
    f = sim.frame()
    m = sim.model
    for i in range(3):
        d = mujoco.MjData(m)
        d.qpos[:], d.qvel[:] = qpos[i], qvel[i]
        mujoco.mj_forward(m, d)
        np.testing.assert_allclose(f.base_quat_w[i], d.sensor("imu_quat").data, atol=1e-6)
        np.testing.assert_allclose(f.base_lin_vel_b[i], d.sensor("imu_linvel").data, atol=1e-5)
        np.testing.assert_allclose(f.base_ang_vel_b[i], d.sensor("imu_gyro").data, atol=1e-5)
        R = d.site("imu").xmat.reshape(3, 3)
        np.testing.assert_allclose(f.projected_gravity_b[i], R.T @ [0, 0, -1], atol=1e-6)
        feet = np.stack([d.site(f"{n}_foot").xpos for n in go2.FOOT_NAMES])
        np.testing.assert_allclose(f.foot_pos_w[i], feet, atol=1e-5)
    np.testing.assert_allclose(f.joint_pos, qpos[:, 7:], atol=1e-6)
    np.testing.assert_allclose(f.joint_vel, qvel[:, 6:], atol=1e-6)
    assert not f.foot_contact.any() and not f.base_contact.any()  # right after a reset


def test_reset_worlds_masks_only_given_worlds():
    sim = BatchSim(SimConfig(), num_worlds=4)
    _hold(sim, 4, 40)
    before = sim.frame()
    qpos, qvel = _home(sim, 2)
    qpos[:, 0] = torch.tensor([3.0, -2.0])
    qvel[:, 0] = 0.7
    sim.reset_worlds(torch.tensor([1, 3]), qpos, qvel)
    after = sim.frame()
    for i in (0, 2):
        assert torch.equal(after.base_pos_w[i], before.base_pos_w[i])
        assert torch.equal(after.joint_pos[i], before.joint_pos[i])
        assert after.foot_contact[i].all()
    np.testing.assert_allclose(after.base_pos_w[[1, 3], 0], [3.0, -2.0])
    np.testing.assert_allclose(sim.qvel[[1, 3], 0], 0.7)
    assert not after.foot_contact[[1, 3]].any()


def test_add_base_velocity_only_given_worlds():
    sim = BatchSim(SimConfig(), num_worlds=3)
    sim.add_base_velocity(torch.tensor([2]), torch.tensor([[0.5, -0.25, 1.0]]))
    np.testing.assert_allclose(sim.qvel[:, :3], [[0, 0, 0], [0, 0, 0], [0.5, -0.25, 1.0]])


def test_per_world_gains_take_effect():
    sim = BatchSim(SimConfig(), num_worlds=2)
    sim.set_pd_gains(torch.tensor([[10.0], [50.0]]).expand(2, 12), torch.full((2, 12), 0.5))
    f = _hold(sim, 2, 100)[-1]
    z = f.base_pos_w[:, 2]
    assert z[0] < z[1] - 0.05, z
    with pytest.raises(ValueError, match=r"\(0, 500\]"):
        sim.set_pd_gains(torch.zeros(2, 12), torch.zeros(2, 12))
    with pytest.raises(ValueError, match=r"\[0, 50\]"):
        sim.set_pd_gains(torch.ones(2, 12), torch.full((2, 12), 60.0))


def test_deterministic_and_thread_count_independent():
    def run(nthread):
        sim = BatchSim(SimConfig(nthread=nthread), num_worlds=8)
        g = torch.Generator().manual_seed(3)
        base = sim.default_qpos[7:]
        for _ in range(25):
            f = sim.step(base + 0.3 * torch.randn(8, 12, generator=g))
        return f

    a, b, c = run(2), run(2), run(1)
    for name in ("base_pos_w", "joint_vel", "joint_torque", "foot_contact"):
        assert torch.equal(getattr(a, name), getattr(b, name))
        assert torch.equal(getattr(a, name), getattr(c, name))


def test_set_friction_per_world():
    """On a 20 degree incline, a world with mu = 0.1 slides downhill; mu = 1.5 does not."""
    sim = BatchSim(SimConfig(scene=SceneConfig(kind="incline", incline_deg=20.0)), num_worlds=2)
    sim.set_friction(torch.tensor([0.1, 1.5]))
    fr = sim.friction
    assert torch.allclose(fr[0, :, 0], torch.tensor(0.1)) and torch.allclose(
        fr[1, :, 0], torch.tensor(1.5)
    )
    a = math.radians(20.0)
    qpos, qvel = _home(sim, 2)
    qpos[:, 2] = 0.30 / math.cos(a)
    qpos[:, 3:7] = torch.tensor([math.cos(-a / 2), 0.0, math.sin(-a / 2), 0.0])  # aligned
    sim.reset_worlds(torch.arange(2), qpos, qvel)
    frames = _hold(sim, 2, 75)  # 1.5 s
    x0, x1 = frames[-1].base_pos_w[:, 0]
    # mu = 0.1 < tan(20 deg): it slides, accelerating (g (sin a - 0.1 cos a) = 2.4 m/s^2);
    # mu = 1.5 holds once landed (it settles about 0.25 m downhill while the legs take load)
    assert x0 < -1.0 and x1 > -0.4, (x0, x1)
    assert abs(float(x1 - frames[50].base_pos_w[1, 0])) < 0.05
    with pytest.raises(ValueError):
        sim.set_friction(torch.tensor([0.0, 1.0]))


def test_contacts_upside_down_drop():
    sim = BatchSim(SimConfig(), num_worlds=2)
    qpos, qvel = _home(sim, 2)
    qpos[1, 2] = 0.25
    qpos[1, 3:7] = torch.tensor([0.0, 1.0, 0.0, 0.0])  # rolled 180 degrees about x
    sim.reset_worlds(torch.arange(2), qpos, qvel)
    f = _hold(sim, 2, 50)[-1]
    assert f.foot_contact[0].all() and not f.base_contact[0]
    assert f.base_contact[1] and not f.foot_contact[1].any()
    assert f.projected_gravity_b[1, 2] > 0.9


def test_diverged_flags_nan_and_huge_velocity():
    sim = BatchSim(SimConfig(), num_worlds=3)
    qpos, qvel = _home(sim, 2)
    qvel[0, 6] = float("nan")
    qvel[1, 7] = 5e3
    sim.reset_worlds(torch.tensor([0, 1]), qpos, qvel)
    assert sim.frame().diverged.tolist() == [True, True, False]


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(variant="medium"), "fast, accurate"),
        (dict(dt=0.0), "dt"),
        (dict(dt=-0.01), "dt"),
        (dict(decimation=0), "decimation"),
        (dict(kp=0.0), r"\(0, 500\]"),
        (dict(kp=600.0), r"\(0, 500\]"),
        (dict(kd=-1.0), r"\[0, 50\]"),
        (dict(kd=51.0), r"\[0, 50\]"),
    ],
)
def test_bad_config_raises_with_allowed_values(kwargs, match):
    with pytest.raises(ValueError, match=match):
        SimConfig(**kwargs)


def test_bad_scene_and_world_count():
    with pytest.raises(ValueError, match="plane, rough, incline, ramp, grass"):
        SceneConfig(kind="lava")
    with pytest.raises(ValueError, match="num_worlds"):
        BatchSim(SimConfig(), num_worlds=0)


def test_diverged_flags_mujoco_auto_reset(tmp_path, monkeypatch):
    """MuJoCo resets a world whose state blows up (its state then looks fine): still flagged."""
    monkeypatch.chdir(tmp_path)  # MuJoCo appends its warning to ./MUJOCO_LOG.TXT
    sim = BatchSim(SimConfig(), num_worlds=3)
    qpos, qvel = _home(sim, 1)
    qvel[0, 8] = 1e12
    sim.reset_worlds(torch.tensor([1]), qpos, qvel)
    tgt = sim.default_qpos[7:].repeat(3, 1)
    assert sim.step(tgt).diverged.tolist() == [False, True, False]
    assert not sim.step(tgt).diverged.any()  # the flag covers the step it happened in


def test_per_substep_targets_equal_held_targets_when_rows_agree():
    import numpy as np
    import torch

    from riskloco.sim import BatchSim, SimConfig

    a = BatchSim(SimConfig(), num_worlds=3)
    b = BatchSim(SimConfig(), num_worlds=3)
    gen = torch.Generator().manual_seed(0)
    for _ in range(5):
        tgt = a.default_qpos[7:] + 0.2 * torch.randn(3, 12, generator=gen)
        fa = a.step(tgt)
        fb = b.step(tgt[:, None, :].expand(3, a.decimation, 12))
    assert np.allclose(fa.joint_pos.numpy(), fb.joint_pos.numpy(), atol=1e-6)


def test_per_substep_targets_bad_shape_raises():
    import pytest
    import torch

    from riskloco.sim import BatchSim, SimConfig

    s = BatchSim(SimConfig(), num_worlds=2)
    with pytest.raises(ValueError, match="per-substep"):
        s.step(torch.zeros(2, 3, 12))


def test_foot_contact_counts_any_substep():
    """A contact that exists at an early substep but not the last still counts (read from the
    per-substep contact sensors MuJoCo recorded)."""
    sim = BatchSim(SimConfig(), num_worlds=1)
    qpos, qvel = _home(sim, 1)
    qpos[0, 2] = 0.33  # feet just above the ground
    qvel[0, 2] = -0.6  # falling onto it
    # a strong upward kick of the legs: the feet touch, then the robot bounces off
    sim.reset_worlds([0], qpos, qvel)
    found = False
    for _ in range(30):
        tgt = sim.default_qpos[7:][None].clone()
        tgt[0, 2::3] += 0.8  # calves extend hard
        f = sim.step(tgt)
        rec = sim._rec_out["sensordata"][0][:, sim._s_foot] > 0.5  # [substeps, 4]
        np.testing.assert_array_equal(f.foot_contact[0].numpy(), rec.any(axis=0))
        found |= bool((rec.any(axis=0) & ~rec[-1]).any())
    assert found, "no step had a contact that ended before the last substep"


def test_physics_seconds_counts_the_time_inside_mujoco():
    """``physics_seconds`` (what `riskloco bench env` divides by) grows with every step and
    stays below the wall time of the steps."""
    import time

    sim = BatchSim(SimConfig(), num_worlds=2)
    assert sim.physics_seconds == 0.0
    tgt = np.tile(go2.DEFAULT_JOINT_POS, (2, 1))
    t0 = time.perf_counter()
    sim.step(tgt)
    first = sim.physics_seconds
    sim.step(tgt)
    wall = time.perf_counter() - t0
    assert 0.0 < first < sim.physics_seconds <= wall
