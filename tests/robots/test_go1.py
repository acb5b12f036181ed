"""The Go1 model against robots/go1/FACTS.md, its spec against its model, and a standing Go1."""

import mujoco
import numpy as np
import pytest
import torch

from riskloco.robots import get_robot, robot_names
from riskloco.robots.spec import VARIANTS, MotorConfig, RobotSpec
from riskloco.sim import BatchSim, SimConfig
from riskloco.sim.batch import foot_positions

GO1 = get_robot("go1")

# FACTS.md: body -> (parent, pos in parent)
BODY_OFFSETS = {
    "FL_hip": ("base", (0.1881, 0.04675, 0)),
    "FR_hip": ("base", (0.1881, -0.04675, 0)),
    "RL_hip": ("base", (-0.1881, 0.04675, 0)),
    "RR_hip": ("base", (-0.1881, -0.04675, 0)),
    "FL_thigh": ("FL_hip", (0, 0.08, 0)),
    "FR_thigh": ("FR_hip", (0, -0.08, 0)),
    "RL_thigh": ("RL_hip", (0, 0.08, 0)),
    "RR_thigh": ("RR_hip", (0, -0.08, 0)),
    **{f"{leg}_calf": (f"{leg}_thigh", (0, 0, -0.213)) for leg in ("FL", "FR", "RL", "RR")},
}
#: the calf carries its foot (0.135862 + 0.06)
MASSES = {"base": 5.204, "hip": 0.591, "thigh": 0.92, "calf": 0.195862}
RANGES = {"hip": (-0.863, 0.863), "thigh": (-0.686, 4.501), "calf": (-2.818, -0.888)}
LIMITS = {"hip": (23.7, 30.1), "thigh": (23.7, 30.1), "calf": (35.55, 20.06)}


@pytest.fixture(scope="module", params=VARIANTS)
def model(request):
    return GO1.load_model(request.param)


def test_robot_folders_are_found():
    assert {"go1", "go2"} <= set(robot_names())
    with pytest.raises(ValueError, match="unknown robot 'a1'.*go1, go2"):
        get_robot("a1")


def test_total_mass_is_the_published_12kg(model):
    assert mujoco.mj_getTotalmass(model) == pytest.approx(12.031448, abs=1e-5)


def test_body_offsets_and_masses(model):
    for name, (parent, pos) in BODY_OFFSETS.items():
        b = model.body(name)
        assert model.body(b.parentid[0]).name == parent
        np.testing.assert_allclose(b.pos, pos, atol=1e-9)
        assert b.mass[0] == pytest.approx(MASSES[name.split("_")[1]])
    assert model.body("base").mass[0] == pytest.approx(MASSES["base"])
    # a right leg mirrors the left one's COM across y, a rear hip the front one's across x
    fl, fr, rl = (model.body(f"{leg}_hip").ipos for leg in ("FL", "FR", "RL"))
    np.testing.assert_allclose(fr, fl * [1, -1, 1], atol=1e-9)
    np.testing.assert_allclose(rl, fl * [-1, 1, 1], atol=1e-9)


def test_joints_and_the_motor_model(model):
    hinge = [
        model.joint(i)
        for i in range(model.njnt)
        if model.jnt_type[i] == mujoco.mjtJoint.mjJNT_HINGE
    ]
    assert tuple(j.name.removesuffix("_joint") for j in hinge) == GO1.joint_names
    sat, eff, emf = GO1.motor.per_joint(GO1.torque_limit_array)
    for k, j in enumerate(hinge):
        part = j.name.split("_")[1]
        np.testing.assert_allclose(j.range, RANGES[part], atol=1e-9)
        np.testing.assert_allclose(GO1.joint_ranges[k], RANGES[part], atol=1e-9)
        torque, speed = LIMITS[part]
        assert GO1.torque_limits[k] == torque
        np.testing.assert_allclose(model.jnt_actfrcrange[j.id], (-torque, torque))
        np.testing.assert_allclose(
            model.actuator(f"{j.name[:-6]}_pd").forcerange, (-torque, torque)
        )
        assert emf[k] == pytest.approx(torque / speed)  # the no-load speed is the published one
    assert model.nq == GO1.nq == 19 and model.nv == GO1.nv and model.nu == GO1.nu == 24


def test_the_spec_geometry_is_the_models(model):
    """The spec's leg geometry (the simulator's forward kinematics) matches MuJoCo's foot
    sites on random poses."""
    rng = np.random.default_rng(0)
    qpos = np.zeros((4, 19))
    qpos[:, :3] = rng.uniform(-1, 1, (4, 3))
    quat = rng.standard_normal((4, 4))
    qpos[:, 3:7] = quat / np.linalg.norm(quat, axis=1, keepdims=True)
    qpos[:, 7:] = GO1.default_joint_pos + 0.3 * rng.standard_normal((4, 12))
    feet = foot_positions(qpos, GO1)
    d = mujoco.MjData(model)
    for i in range(4):
        d.qpos[:] = qpos[i]
        mujoco.mj_kinematics(model, d)
        want = np.stack([d.site(f"{n}_foot").xpos for n in GO1.foot_names])
        np.testing.assert_allclose(feet[i], want, atol=1e-9)


def test_home_pose_stands():
    sim = BatchSim(SimConfig(motor=GO1.motor), num_worlds=2, robot=GO1)
    tgt = sim.default_qpos[7:].repeat(2, 1)
    frames = [sim.step(tgt) for _ in range(250)]  # 5 s
    last = frames[-1]
    assert last.foot_contact.all() and not last.base_contact.any() and not last.diverged.any()
    z = last.base_pos_w[:, 2]
    assert ((z > 0.25) & (z < 0.34)).all()  # standing: 0.331 m with straight PD, sagging a bit
    assert (last.joint_torque.abs() <= torch.as_tensor(GO1.torque_limits) + 1e-4).all()


def test_a_spec_refuses_what_the_mdp_cannot_drive():
    kw = {f.name: getattr(GO1, f.name) for f in GO1.__dataclass_fields__.values()}
    with pytest.raises(ValueError, match="12-joint quadrupeds"):
        RobotSpec(**{**kw, "joint_names": GO1.joint_names[:9]})
    with pytest.raises(ValueError, match="home pose lies outside"):
        RobotSpec(**{**kw, "home_pose": (2.0,) * 12})
    assert MotorConfig(enabled=False).per_joint(GO1.torque_limit_array)[0].tolist() == list(
        GO1.torque_limits
    )
