"""The base-velocity estimator (riskloco.deploy.estimator): its leg kinematics against
MuJoCo's own on random states, the filter's behaviour on constructed streams, its accuracy
against the simulator's true velocity under the shipped policy, and the deploy's choice of
velocity source (sport / estimator / auto) without DDS."""

from __future__ import annotations

import math
from dataclasses import replace
from types import SimpleNamespace

import mujoco
import numpy as np
import pytest

from riskloco.deploy.estimator import (
    GRAVITY,
    EstimatorConfig,
    Go2LegKinematics,
    VelocityEstimator,
    quat_to_matrix,
)
from riskloco.deploy.robot import model_to_sdk
from riskloco.robots.go2 import DEFAULT_JOINT_POS, JOINT_RANGES, load_model

SDK_LEGS = ("FR", "FL", "RR", "RL")
HOME_SDK = model_to_sdk(DEFAULT_JOINT_POS)


@pytest.fixture(scope="module")
def model():
    return load_model("fast")


@pytest.fixture(scope="module")
def kin(model):
    return Go2LegKinematics(model)


def _random_state(rng, m):
    qpos = np.zeros(m.nq)
    qpos[:3] = rng.normal(size=3)
    quat = rng.normal(size=4)
    qpos[3:7] = quat / np.linalg.norm(quat)
    qpos[7:] = rng.uniform(JOINT_RANGES[:, 0], JOINT_RANGES[:, 1])
    qvel = rng.normal(size=m.nv) * 2.0
    return qpos, qvel


@pytest.mark.parametrize("rolling", [True, False])
def test_kinematics_match_mujoco_on_random_states(model, kin, rolling):
    """Contact points, their Jacobians and the leg-odometry velocity against MuJoCo's
    mj_jac on the calf body at the same point (50 random base poses, joint states and
    velocities; SDK joint order in, as the robot sends it)."""
    m = model
    d = mujoco.MjData(m)
    rng = np.random.default_rng(0)
    for _ in range(50):
        qpos, qvel = _random_state(rng, m)
        d.qpos[:], d.qvel[:] = qpos, qvel
        mujoco.mj_forward(m, d)
        R = quat_to_matrix(qpos[3:7])
        down_b = R.T @ np.array([0.0, 0.0, -1.0])
        q_sdk, dq_sdk = model_to_sdk(qpos[7:]), model_to_sdk(qvel[6:])
        p, v_rel, J = kin.forward(q_sdk, dq_sdk, down_b if rolling else None)
        legs = kin.base_velocity(q_sdk, dq_sdk, qvel[3:6], down_b if rolling else None)
        v_base_b = R.T @ qvel[0:3]  # the free joint's linear velocity is the world frame's
        for i, leg in enumerate(SDK_LEGS):
            site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, f"{leg}_foot")
            calf = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"{leg}_calf")
            radius = m.geom_size[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, leg), 0]
            pw = d.site_xpos[site] + (radius * np.array([0, 0, -1.0]) if rolling else 0.0)
            np.testing.assert_allclose(p[i], R.T @ (pw - qpos[:3]), atol=1e-12)
            jacp = np.zeros((3, m.nv))
            mujoco.mj_jac(m, d, jacp, None, pw, calf)
            dofs = [
                m.jnt_dofadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, f"{leg}_{j}_joint")]
                for j in ("hip", "thigh", "calf")
            ]
            np.testing.assert_allclose(J[i], R.T @ jacp[:, dofs], atol=1e-12)
            np.testing.assert_allclose(v_rel[i], R.T @ jacp[:, dofs] @ qvel[dofs], atol=1e-12)
            # the foot point's world velocity from MuJoCo; if it were 0 (stance), the base's
            # velocity would be the leg's measurement: v_base = R^T v_point + measurement
            v_point_w = jacp @ qvel
            np.testing.assert_allclose(v_base_b - R.T @ v_point_w, legs[i], atol=1e-10)


def test_kinematics_are_read_from_the_model(model):
    """The offsets come from the compiled MJCF (a moved hip moves the foot); a model the
    closed form does not fit (a rotated body frame) is refused."""
    m = load_model("fast")
    base = Go2LegKinematics(m)
    fr = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "FR_hip")
    m.body_pos[fr] += [0.01, 0.0, 0.0]
    moved = Go2LegKinematics(m)
    p0, _, _ = base.forward(HOME_SDK, np.zeros(12))
    p1, _, _ = moved.forward(HOME_SDK, np.zeros(12))
    np.testing.assert_allclose(p1[0] - p0[0], [0.01, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(p1[1:], p0[1:])
    calf = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "RL_calf")
    m.body_quat[calf] = [math.cos(0.1), math.sin(0.1), 0.0, 0.0]
    with pytest.raises(ValueError, match="RL_calf is rotated"):
        Go2LegKinematics(m)


# ------------------------------------------------------------------ the filter


def _stance_dq(kin, q, v_b, gyro):
    """Joint rates that keep every foot's contact point static while the base moves at v_b
    (base frame) and turns at gyro: J dq = -(v_b + omega x p) per leg."""
    p, _, J = kin.forward(q, np.zeros(12), np.array([0.0, 0.0, -1.0]))
    dq = np.concatenate([np.linalg.solve(J[i], -(v_b + np.cross(gyro, p[i]))) for i in range(4)])
    return dq


def test_stance_feet_give_the_base_velocity(kin):
    """A level base moving at a constant velocity with all feet static: the estimate
    converges to that velocity (the sign convention of the whole chain)."""
    est = VelocityEstimator(kin=kin)
    v_true = np.array([0.6, -0.2, 0.05])
    gyro = np.array([0.0, 0.0, 0.3])
    dq = _stance_dq(kin, HOME_SDK, v_true, gyro)
    quat = np.array([1.0, 0.0, 0.0, 0.0])
    accel = np.array([0.0, 0.0, GRAVITY])  # no acceleration: the specific force is +g
    for k in range(200):
        v = est.update(k * 0.005, HOME_SDK, dq, quat, gyro, accel, np.full(4, 40.0))
    np.testing.assert_allclose(v, v_true, atol=1e-6)
    assert est.snapshot()["used"].all()


def test_flight_integrates_the_accelerometer(kin):
    """No foot in stance: the estimate follows the accelerometer, rotated into the world and
    less gravity, and comes back in the base frame."""
    est = VelocityEstimator(kin=kin)
    yaw = 0.7
    quat = np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])
    R = quat_to_matrix(quat)
    a_w = np.array([1.0, 0.5, -2.0])
    f_b = R.T @ (a_w + [0.0, 0.0, GRAVITY])
    for k in range(101):  # 100 steps of 2 ms after the first sample
        v = est.update(k * 0.002, HOME_SDK, np.zeros(12), quat, np.zeros(3), f_b, np.zeros(4))
    np.testing.assert_allclose(R @ v, a_w * 0.2, atol=1e-9)
    assert est.flight_updates == 101


def test_a_lifted_robot_does_not_integrate_a_bias_without_bound(kin):
    """Hung in a harness (no foot in stance for seconds) with a 0.3 m/s^2 accelerometer
    bias: past lifted_s the estimate decays, so after 5 s it is bias x tau (0.06 m/s) at
    most, not the 1.5 m/s of plain integration; a foot touching down takes over again."""
    est = VelocityEstimator(kin=kin)
    quat = np.array([1.0, 0.0, 0.0, 0.0])
    f_b = np.array([0.3, 0.0, GRAVITY])
    for k in range(2501):  # 5 s at 500 Hz
        v = est.update(k * 0.002, HOME_SDK, np.zeros(12), quat, np.zeros(3), f_b, np.zeros(4))
    assert 0.0 < v[0] <= 0.3 * EstimatorConfig().lifted_tau_s + 1e-3, v
    for k in range(2501, 2700):  # set down, feet static: back to zero
        v = est.update(k * 0.002, HOME_SDK, np.zeros(12), quat, np.zeros(3), f_b, np.full(4, 40))
    assert np.abs(v).max() < 0.01, v


def test_a_slipping_foot_is_gated_and_a_light_foot_is_ignored(kin):
    """Three static feet and one that slides 1.5 m/s: the gate leaves the sliding foot out
    (the estimate stays within 0.05 m/s); without the gate it pulls the estimate by about a
    quarter of its error. A foot below the contact force is not used at all."""
    v_true = np.array([0.5, 0.0, 0.0])
    dq = _stance_dq(kin, HOME_SDK, v_true, np.zeros(3))
    _, _, J = kin.forward(HOME_SDK, np.zeros(12), np.array([0.0, 0.0, -1.0]))
    slip = dq.copy()
    slip[0:3] += np.linalg.solve(J[0], [1.5, 0.0, 0.0])  # FR's point moves 1.5 m/s
    quat, acc = np.array([1.0, 0.0, 0.0, 0.0]), np.array([0.0, 0.0, GRAVITY])
    gated = VelocityEstimator(kin=kin)
    open_ = VelocityEstimator(replace(EstimatorConfig(), gate=1e9), kin=kin)
    for k in range(100):  # settle on four good feet, then FR slips
        for e in (gated, open_):
            e.update(k * 0.005, HOME_SDK, dq, quat, np.zeros(3), acc, np.full(4, 40.0))
    for k in range(100, 140):
        for e in (gated, open_):
            v = e.update(k * 0.005, HOME_SDK, slip, quat, np.zeros(3), acc, np.full(4, 40.0))
    assert np.abs(gated.velocity_b() - v_true).max() < 0.05
    assert not gated.snapshot()["used"][0] and gated.gated >= 40
    assert abs(open_.velocity_b()[0] - v_true[0] + 1.5 / 4) < 0.05, v
    light = VelocityEstimator(kin=kin)
    force = np.array([5.0, 40.0, 40.0, 40.0])  # FR below the 20 N threshold
    for k in range(140):
        light.update(k * 0.005, HOME_SDK, dq if k < 100 else slip, quat, np.zeros(3), acc, force)
    np.testing.assert_allclose(light.velocity_b(), v_true, atol=1e-6)
    assert light.gated == 0 and not light.snapshot()["contact"][0]


def test_config_rejects_bad_values():
    for kw, pat in (
        ({"leg_noise": 0.0}, "leg_noise"),
        ({"accel_noise": -1.0}, "accel_noise"),
        ({"contact_force": float("nan")}, "contact_force"),
        ({"gate": -0.1}, "gate"),
        ({"max_dt": 0.0}, "max_dt"),
    ):
        with pytest.raises(ValueError, match=pat):
            EstimatorConfig(**kw)


# ------------------------------------------------------------------ against the simulator


def test_estimator_tracks_the_simulators_velocity_under_the_shipped_policy():
    """The shipped PPO walks 6 s at 0.5 m/s in-process on the bridge's physics and sensor
    model, its observation's velocity from the estimator alone, the sensors with the noise
    of SensorNoise (white accelerometer 0.5 m/s^2 + 0.1 bias, dq 0.1 rad/s, 1 deg tilt):
    the estimate is within 0.06 m/s RMS (x, y) of the simulator's true velocity, the robot
    walks (mean vx within 0.1 of the command, no fall); the rolling contact point matters
    (the sphere centre gives a forward bias of more than 0.02 m/s, the contact point under
    0.02); dead reckoning on the noisy accelerometer alone drifts past 0.2 m/s."""
    from riskloco.deploy.estimator_bench import SensorNoise, simulate, variants
    from riskloco.policies import shipped_family

    ppo = next(p for p in shipped_family() if p.endswith("ppo.pt"))
    v = variants()
    ests = {k: v[k] for k in ("fused", "sphere_centre", "accel_only")}
    r = simulate(ppo, seconds=6.0, vx=0.5, feed="fused", estimators=ests, noise=SensorNoise())
    e = r["estimators"]
    print({k: (round(x["rms_xy"], 4), [round(y, 4) for y in x["mean_err"]]) for k, x in e.items()})
    print(r["walk"])
    assert e["fused"]["rms_xy"] < 0.06 and e["fused"]["rms_z"] < 0.06
    assert abs(e["fused"]["mean_err"][0]) < 0.02
    assert e["sphere_centre"]["mean_err"][0] < -0.02
    assert e["accel_only"]["rms_xy"] > 0.2
    assert not r["walk"]["fell"] and abs(r["walk"]["vx_mean"] - 0.5) < 0.1


# ------------------------------------------------------------------ the deploy's source


class _Reader:
    def __init__(self, sample=None, arrival=float("-inf")):
        self.sample, self.arrival, self.hook_error = sample, arrival, None

    def latest(self):
        return self.sample, self.arrival, 1


def _deployer(source: str):
    from riskloco.deploy.runner import DeployConfig, Deployer, LoadedPolicy
    from riskloco.deploy.safety import EventLog

    zero = lambda obs: np.zeros((1, 12), np.float32)  # noqa: E731
    cfg = DeployConfig(velocity_source=source)
    dep = Deployer(cfg, [LoadedPolicy(zero, "zero", 25.0, 0.5, 0.25, 100.0)], events=EventLog())
    dep.safety.state = "running"
    dep.link.sport, dep.link.low = _Reader(), _Reader()
    dep.link.estimator.v_b = [0.3, 0.1, 0.0]
    return dep.link, dep.control.velocity, dep.safety, dep.events


def _sport_msg(v):
    return SimpleNamespace(velocity=list(v), imu_state=SimpleNamespace(quaternion=[1, 0, 0, 0]))


def test_velocity_source_sport_estimator_and_auto():
    """sport: the sport-mode velocity, damping (watchdog, with the hint) when it is stale;
    estimator: the estimate whatever the sport-mode topic says, damping on an estimator
    error; auto: sport while fresh, the estimator when it stops, back when it returns, each
    change logged with its reason."""
    now = 100.0
    link, velocity, safety, events = _deployer("sport")
    link.sport.sample, link.sport.arrival = _sport_msg([0.5, 0.0, 0.0]), now - 0.01
    v, v_est, v_sport = velocity(now)
    np.testing.assert_allclose(v, [0.5, 0.0, 0.0])
    np.testing.assert_allclose(v_est, [0.3, 0.1, 0.0])
    v, _, _ = velocity(now + 0.2)  # 210 ms old
    assert v is None and safety.damping_reason == "watchdog"
    damp = events.named("damping")[0]
    assert damp["topic"] == "rt/sportmodestate" and "--velocity-source" in damp["hint"]

    link, velocity, safety, _ = _deployer("estimator")
    link.sport.sample, link.sport.arrival = _sport_msg([0.5, 0.0, 0.0]), now
    v, _, v_sport = velocity(now)
    np.testing.assert_allclose(v, [0.3, 0.1, 0.0])
    np.testing.assert_allclose(v_sport, [0.5, 0.0, 0.0])
    link.low.hook_error = "ValueError: boom"
    v, _, _ = velocity(now)
    assert v is None and safety.damping_reason == "estimator"

    link, velocity, safety, events = _deployer("auto")
    v, _, _ = velocity(now)  # no sport-mode message ever
    np.testing.assert_allclose(v, [0.3, 0.1, 0.0])
    link.sport.sample, link.sport.arrival = _sport_msg([0.5, 0.0, 0.0]), now + 1.0
    v, _, _ = velocity(now + 1.0)
    np.testing.assert_allclose(v, [0.5, 0.0, 0.0])
    v, _, _ = velocity(now + 1.2)  # the topic stopped: the estimator, no damping
    np.testing.assert_allclose(v, [0.3, 0.1, 0.0])
    assert safety.state == "running"
    ev = events.named("velocity_source")
    assert [e["source"] for e in ev] == ["estimator", "sport", "estimator"]
    assert ev[0]["reason"] == "no rt/sportmodestate yet"
    assert ev[1]["reason"] == "rt/sportmodestate arrives"
    assert ev[2]["reason"] == "rt/sportmodestate is 200 ms old"
    assert velocity.switches == 2


def test_deploy_config_rejects_an_unknown_source():
    from riskloco.deploy.runner import DeployConfig

    with pytest.raises(ValueError, match="velocity_source must be one of estimator, sport, auto"):
        DeployConfig(velocity_source="mocap")
