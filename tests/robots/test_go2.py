"""The Go2 model against GO2-FACTS.md, and the PD actuation MuJoCo computes."""

import mujoco
import numpy as np
import pytest

from riskloco.robots import go2

# GO2-FACTS.md: body -> (parent, pos in parent)
BODY_OFFSETS = {
    "base": ("world", (0, 0, 0.445)),
    "FL_hip": ("base", (0.1934, 0.0465, 0)),
    "FR_hip": ("base", (0.1934, -0.0465, 0)),
    "RL_hip": ("base", (-0.1934, 0.0465, 0)),
    "RR_hip": ("base", (-0.1934, -0.0465, 0)),
    "FL_thigh": ("FL_hip", (0, 0.0955, 0)),
    "FR_thigh": ("FR_hip", (0, -0.0955, 0)),
    "RL_thigh": ("RL_hip", (0, 0.0955, 0)),
    "RR_thigh": ("RR_hip", (0, -0.0955, 0)),
    **{f"{leg}_calf": (f"{leg}_thigh", (0, 0, -0.213)) for leg in ("FL", "FR", "RL", "RR")},
}
MASSES = {"base": 6.921, "hip": 0.678, "thigh": 1.152, "calf": 0.241352}
RANGES = {
    "hip": (-1.0472, 1.0472),
    "front_thigh": (-1.5708, 3.4907),
    "rear_thigh": (-0.5236, 4.5379),
    "calf": (-2.7227, -0.83776),
}


@pytest.fixture(scope="module", params=go2.VARIANTS)
def model(request):
    return go2.load_model(request.param)


def test_total_mass(model):
    assert mujoco.mj_getTotalmass(model) == pytest.approx(15.2064, abs=1e-3)


def test_body_offsets_and_masses(model):
    for name, (parent, pos) in BODY_OFFSETS.items():
        b = model.body(name)
        assert model.body(b.parentid[0]).name == parent
        np.testing.assert_allclose(b.pos, pos, atol=1e-9)
        kind = "base" if name == "base" else name.split("_")[1]
        assert b.mass[0] == pytest.approx(MASSES[kind])


def test_joint_order_ranges_axes_limits(model):
    hinge = [
        model.joint(i)
        for i in range(model.njnt)
        if model.jnt_type[i] == mujoco.mjtJoint.mjJNT_HINGE
    ]
    assert tuple(j.name.removesuffix("_joint") for j in hinge) == go2.JOINT_NAMES
    for k, j in enumerate(hinge):
        leg, part = j.name.split("_")[:2]
        key = part if part != "thigh" else ("front_thigh" if leg[0] == "F" else "rear_thigh")
        np.testing.assert_allclose(j.range, RANGES[key], atol=1e-9)
        np.testing.assert_allclose(go2.JOINT_RANGES[k], RANGES[key], atol=1e-9)
        np.testing.assert_allclose(j.axis, (1, 0, 0) if part == "hip" else (0, 1, 0))
        limit = 45.43 if part == "calf" else 23.7
        np.testing.assert_allclose(model.jnt_actfrcrange[j.id], (-limit, limit))
        assert go2.TORQUE_LIMITS[k] == limit
        assert model.dof_armature[j.dofadr[0]] == pytest.approx(0.01)
        assert model.dof_damping[j.dofadr[0]] == pytest.approx(0.1)
        assert model.dof_frictionloss[j.dofadr[0]] == pytest.approx(0.2)


def test_feet(model):
    for name in go2.FOOT_NAMES:
        g = model.geom(name)
        assert g.type[0] == mujoco.mjtGeom.mjGEOM_SPHERE and g.size[0] == pytest.approx(0.022)
        np.testing.assert_allclose(g.pos, (-0.002, 0, -0.213))
        assert model.body(g.bodyid[0]).name == f"{name}_calf"
        assert g.contype[0] and g.conaffinity[0]


def test_home_pose_constants():
    assert go2.DEFAULT_JOINT_POS.shape == (12,)
    hips, thighs, calves = go2.DEFAULT_JOINT_POS.reshape(4, 3).T
    np.testing.assert_allclose(hips, [0.1, -0.1, 0.1, -0.1])
    np.testing.assert_allclose(thighs, [0.8, 0.8, 1.0, 1.0])
    np.testing.assert_allclose(calves, -1.5)
    assert go2.INIT_BASE_HEIGHT == 0.4
    assert go2.model_path().is_file() and (go2.model_path().parent / "NOTICE").is_file()
    assert "HangZhou YuShu" in (go2.model_path().parent / "NOTICE").read_text()


def test_variant_contacts_and_options():
    fast, acc = go2.load_model("fast"), go2.load_model("accurate")

    def colliding(m):
        return [i for i in range(m.ngeom) if m.geom_contype[i] or m.geom_conaffinity[i]]

    assert all(fast.geom_type[i] == mujoco.mjtGeom.mjGEOM_SPHERE for i in colliding(fast))
    assert {
        fast.geom_condim[i] for i in colliding(fast) if fast.geom(i).name not in go2.FOOT_NAMES
    } == {1}
    assert fast.opt.cone == mujoco.mjtCone.mjCONE_PYRAMIDAL and fast.opt.iterations == 2
    assert fast.opt.ls_iterations == 5
    types = {int(acc.geom_type[i]) for i in colliding(acc)}
    assert {int(mujoco.mjtGeom.mjGEOM_BOX), int(mujoco.mjtGeom.mjGEOM_CYLINDER)} <= types
    assert acc.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC and acc.opt.impratio == 100
    assert acc.opt.iterations == 100
    with pytest.raises(ValueError, match="fast, accurate"):
        go2.load_spec("medium")


def test_pd_torque_computed_by_mujoco():
    """qfrc_actuator = clip(kp (q* - q) - kd qdot, limits) for ctrl = pd_ctrl(q*, kp, kd)."""
    m = go2.load_model("fast")
    d = mujoco.MjData(m)
    rng = np.random.default_rng(0)
    d.qpos[3] = 1.0
    d.qpos[7:] = go2.DEFAULT_JOINT_POS + 0.05 * rng.standard_normal(12)
    d.qvel[6:] = rng.standard_normal(12)
    target = go2.DEFAULT_JOINT_POS + 0.1 * rng.standard_normal(12)
    kp, kd = rng.uniform(10, 60, 12), rng.uniform(0.2, 2.0, 12)
    d.ctrl[:] = go2.pd_ctrl(target, kp, kd)
    mujoco.mj_forward(m, d)
    expected = kp * (target - d.qpos[7:]) - kd * d.qvel[6:]
    assert np.abs(expected).max() < 20  # inside the limits
    np.testing.assert_allclose(d.qfrc_actuator[6:], expected, rtol=1e-9, atol=1e-9)
    # a large error saturates at the torque limits
    d.ctrl[:] = go2.pd_ctrl(target + 5.0, 400.0, 0.0)
    mujoco.mj_forward(m, d)
    np.testing.assert_allclose(d.qfrc_actuator[6:], go2.TORQUE_LIMITS)
