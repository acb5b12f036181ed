"""The safety layer on a fake clock: nothing before a valid state and the operator's go, the
ramp, the watchdog, tilt, clamps, latched damping, and the event log."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from riskloco.deploy.safety import (
    SDK_HOME_POS,
    SDK_JOINT_RANGES,
    SDK_TORQUE_LIMITS,
    EventLog,
    SafetyConfig,
    SafetyLayer,
    tilt_from_quat,
)
from riskloco.deploy.sdk import Go2State

KP, KD = 25.0, 0.5
LYING = np.array([0.0, 1.36, -2.65] * 4)


def state(t: float, q=None, dq=None, quat=(1.0, 0.0, 0.0, 0.0)) -> Go2State:
    return Go2State(
        q=np.array(LYING if q is None else q, dtype=np.float64),
        dq=np.zeros(12) if dq is None else np.asarray(dq, np.float64),
        tau_est=np.zeros(12),
        quat=np.asarray(quat, np.float64),
        gyro=np.zeros(3),
        accel=np.array([0.0, 0.0, 9.81]),
        foot_force=np.zeros(4),
        arrival=t,
    )


def roll_quat(deg: float) -> tuple[float, float, float, float]:
    a = math.radians(deg) / 2
    return (math.cos(a), math.sin(a), 0.0, 0.0)


def test_config_rejects_unsafe_values():
    with pytest.raises(ValueError, match=r"SafetyConfig.ramp_s must be a finite number >= 2"):
        SafetyConfig(ramp_s=1.0)
    with pytest.raises(ValueError, match="watchdog_s"):
        SafetyConfig(watchdog_s=0.0)
    with pytest.raises(ValueError, match="max_tilt_rad"):
        SafetyConfig(max_tilt_rad=2.0)
    with pytest.raises(ValueError, match="kp > 0"):
        SafetyLayer(0.0, KD)


def test_nothing_before_the_first_valid_state():
    s = SafetyLayer(KP, KD)
    assert s.command(0.0) is None
    assert not s.check_watchdog(10.0)  # no state yet: nothing to damp, nothing sent
    assert s.command(10.0) is None
    bad = state(10.0)
    bad.q[4] = np.nan
    assert not s.observe(10.0, bad)
    assert s.command(10.0) is None and s.state == "waiting"
    bad = state(10.0, quat=(0.5, 0.0, 0.0, 0.0))
    assert not s.observe(10.0, bad)
    assert s.command(10.0) is None
    assert [e["event"] for e in s.events.events] == ["invalid_state"]  # counted, logged once
    assert s.observe(11.0, state(11.0))
    # a valid state alone starts nothing: the ramp waits for the operator's go
    assert s.command(11.0) is None and s.state == "waiting" and not s.sent_anything
    assert s.observe(11.02, state(11.02))
    assert [e["event"] for e in s.events.events] == ["invalid_state", "first_state"]
    s.start_ramp(11.03)
    assert s.command(11.03) is not None and s.state == "ramp" and s.sent_anything


def test_the_go_needs_a_fresh_state_and_starts_from_it():
    s = SafetyLayer(KP, KD, SafetyConfig(watchdog_s=0.05))
    with pytest.raises(RuntimeError, match="no valid state"):
        s.start_ramp(0.0)  # no state at all
    s.observe(1.0, state(1.0))
    with pytest.raises(RuntimeError, match="60 ms old"):
        s.start_ramp(1.06)
    assert s.state == "waiting" and s.command(1.06) is None
    q = LYING.copy()
    q[0] = 0.3  # the robot moved while waiting: the ramp starts where it is now
    s.observe(2.0, state(2.0, q=q))
    s.start_ramp(2.01)
    np.testing.assert_allclose(s.command(2.01).q, s.clamp(2.01, q))
    assert s.events.named("ramp_start")[0]["q"][0] == 0.3
    with pytest.raises(RuntimeError, match="only from waiting"):
        s.start_ramp(2.02)


def test_ramp_from_the_measured_pose_to_home_over_two_seconds():
    s = SafetyLayer(KP, KD, SafetyConfig(ramp_s=2.0, joint_margin=0.0, torque_fraction=1.0))
    q0 = 0.5 * (SDK_JOINT_RANGES[:, 0] + SDK_JOINT_RANGES[:, 1])  # mid-range: no joint clamp
    targets = []
    for k in range(0, 121):  # 50 Hz for 2.4 s, the state following the target exactly
        t = k * 0.02
        q = q0 if not targets else targets[-1]
        s.observe(t, state(t, q=q))
        if k == 0:
            s.start_ramp(t)
        c = s.command(t, policy_target=SDK_HOME_POS if s.state == "running" else None)
        targets.append(c.q)
        np.testing.assert_allclose(c.kp, KP)
        np.testing.assert_allclose(c.kd, KD)
        if t < 2.0 - 1e-9:
            assert c.state == "ramp"
    np.testing.assert_allclose(targets[0], q0)
    np.testing.assert_allclose(targets[50], q0 + 0.5 * (SDK_HOME_POS - q0), atol=1e-9)  # t = 1 s
    np.testing.assert_allclose(targets[100], SDK_HOME_POS, atol=1e-9)  # t = 2 s
    assert s.state == "running"
    names = [e["event"] for e in s.events.events]
    assert names[:3] == ["first_state", "ramp_start", "ramp_done"]
    # never a step larger than the ramp's slope (x 1.0001): the ramp takes >= 2 s
    steps = np.abs(np.diff(np.array(targets[:101]), axis=0)).max(axis=0)
    assert np.all(steps <= np.abs(SDK_HOME_POS - q0) * 0.02 / 2.0 * 1.0001 + 1e-12)


def _running(cfg: SafetyConfig | None = None) -> SafetyLayer:
    s = SafetyLayer(KP, KD, cfg)
    s.observe(0.0, state(0.0, q=SDK_HOME_POS))
    s.start_ramp(0.0)
    t = 0.0
    while s.state != "running":
        t += 0.02
        s.observe(t, state(t, q=SDK_HOME_POS))
        s.command(t)
    s._t = t
    return s


def test_watchdog_damps_after_the_stated_time_and_latches():
    cfg = SafetyConfig(watchdog_s=0.05, damping_kd=4.0)
    s = _running(cfg)
    t = s._t
    assert not s.check_watchdog(t + 0.049)
    assert s.command(t + 0.049, SDK_HOME_POS).state == "running"
    assert s.check_watchdog(t + 0.0501)
    c = s.command(t + 0.06, SDK_HOME_POS)
    assert c.state == "damping" and c.is_damping
    np.testing.assert_array_equal(c.kp, 0.0)
    np.testing.assert_array_equal(c.kd, 4.0)
    np.testing.assert_array_equal(c.tau, 0.0)
    # latched: fresh states do not bring the policy back
    s.observe(t + 0.1, state(t + 0.1, q=SDK_HOME_POS))
    assert s.command(t + 0.1, SDK_HOME_POS).is_damping
    wd = s.events.named("watchdog")
    assert len(wd) == 1 and wd[0]["state_age_s"] > 0.05 and wd[0]["limit_s"] == 0.05
    assert s.events.named("damping")[0]["reason"] == "watchdog"


def test_tilt_beyond_the_limit_damps():
    s = _running(SafetyConfig(max_tilt_rad=math.radians(45)))
    t = s._t + 0.02
    s.observe(t, state(t, q=SDK_HOME_POS, quat=roll_quat(40)))
    assert s.state == "running"
    s.observe(t + 0.02, state(t + 0.02, q=SDK_HOME_POS, quat=roll_quat(50)))
    assert s.state == "damping" and s.damping_reason == "tilt"
    assert s.command(t + 0.02, SDK_HOME_POS).is_damping
    assert abs(s.events.named("tilt")[0]["tilt_rad"] - math.radians(50)) < 1e-6
    assert abs(tilt_from_quat(roll_quat(30)) - math.radians(30)) < 1e-9


def test_joint_limit_clamp():
    s = _running(SafetyConfig(joint_margin=0.05))
    t = s._t + 0.02
    s.observe(t, state(t, q=SDK_HOME_POS))
    wild = SDK_HOME_POS.copy()
    wild[2] = -3.5  # FR calf far below its -2.72 limit
    wild[0] = 2.0  # FR hip above 1.05
    c = s.command(t, wild)
    assert c.q[2] >= SDK_JOINT_RANGES[2, 0] + 0.05 - 1e-12
    assert c.q[0] <= SDK_JOINT_RANGES[0, 1] - 0.05 + 1e-12
    ev = s.events.named("clamp")
    assert ev and ev[0]["kind"] == "joint_limit" and "FR_calf" in ev[0]["joints"]


def test_torque_clamp_keeps_the_asked_torque_within_the_motor_limit():
    s = _running(SafetyConfig(joint_margin=0.0, torque_fraction=1.0))
    t = s._t + 0.02
    q = SDK_HOME_POS.copy()
    dq = np.linspace(-10, 10, 12)
    s.observe(t, state(t, q=q, dq=dq))
    far = q + np.where(np.arange(12) % 2 == 0, 1.5, -1.5)  # 1.5 rad away: 37 N m asked
    far = np.clip(far, SDK_JOINT_RANGES[:, 0], SDK_JOINT_RANGES[:, 1])
    c = s.command(t, far)
    tau = KP * (c.q - q) - KD * dq
    assert np.all(np.abs(tau) <= SDK_TORQUE_LIMITS + 1e-9)
    assert np.any(np.abs(tau) > 0.99 * SDK_TORQUE_LIMITS)  # clamped to the limit, not below
    assert s.events.named("clamp")[-1]["kind"] == "torque"
    # a target inside the limits goes through unchanged
    near = q + 0.1
    s.observe(t + 0.02, state(t + 0.02, q=q))
    np.testing.assert_allclose(s.command(t + 0.02, near).q, near)


def test_clamp_events_are_rate_limited_but_counted():
    s = _running()
    t = s._t
    for _ in range(100):  # 2 s of clamped targets at 50 Hz
        t += 0.02
        s.observe(t, state(t, q=SDK_HOME_POS))
        s.command(t, SDK_HOME_POS + 3.0)
    assert s.clamp_counts["joint_limit"] == 100
    assert 2 <= len([e for e in s.events.named("clamp") if e["kind"] == "joint_limit"]) <= 3


def test_damp_keeps_the_first_reason_and_events_reach_the_file(tmp_path):
    log = EventLog(tmp_path / "logs" / "events.jsonl", echo=False)
    s = SafetyLayer(KP, KD, events=log)
    s.observe(0.0, state(0.0))
    s.start_ramp(0.01)
    s.damp(0.5, "interrupt", signal="SIGINT")
    s.damp(0.6, "exception", error="later")
    assert s.damping_reason == "interrupt"
    log.close()
    lines = [json.loads(x) for x in (tmp_path / "logs" / "events.jsonl").read_text().splitlines()]
    assert [x["event"] for x in lines] == [
        "first_state",
        "ramp_start",
        "interrupt",
        "damping",
    ]
    assert lines[-1]["reason"] == "interrupt" and lines[-1]["previous"] == "ramp"
    assert all("t" in x for x in lines)
