"""The MuJoCo DDS bridge, stepped by hand, checked over real DDS messages on `lo`: the
published state is the simulator's in SDK order, a command's PD law reaches MuJoCo's
actuator torque, a command with a wrong CRC, head or level flag is dropped, the sport-mode
velocity round trip, the motion switcher's RPC (a built-in controller owns the motors until
ReleaseMode), and the simulated remote in LowState_.wireless_remote."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
import torch

from riskloco.deploy import sdk

OK, WHY = sdk.available()
pytestmark = pytest.mark.skipif(not OK, reason=f"robot extra missing: {WHY}")


@pytest.fixture
def bridge(request):
    from riskloco.deploy.bridge import BridgeConfig, SimBridge
    from riskloco.deploy.loopback import reserve_domain

    kw = getattr(request, "param", {})
    with reserve_domain() as d:
        b = SimBridge(BridgeConfig(domain_id=d, start="stand", **kw))
        yield b
        b.close()


def _wait(pred, timeout=3.0) -> bool:
    end = time.perf_counter() + timeout
    while time.perf_counter() < end:
        if pred():
            return True
        time.sleep(0.005)
    return pred()


def _send(part, msg_type, cmd, bridge, quiet: float = 0.2):
    """Write ``cmd`` until the bridge has seen it (a new writer's first samples can be lost
    before discovery), then wait until no copy has arrived for ``quiet`` seconds, so that every
    copy still in flight lands before the next tick and the bridge counts the command once."""
    w = part.writer(sdk.TOPIC_LOWCMD, msg_type)
    seq = bridge.sub_cmd.seq
    assert _wait(lambda: (w.write(cmd) or True) and bridge.sub_cmd.seq > seq, 5.0)
    last, since = bridge.sub_cmd.seq, time.perf_counter()
    end = since + 5.0
    while time.perf_counter() - since < quiet:
        assert time.perf_counter() < end, "copies of a command kept arriving for 5 s"
        time.sleep(0.01)
        if bridge.sub_cmd.seq != last:
            last, since = bridge.sub_cmd.seq, time.perf_counter()
    return w


def test_lowstate_is_the_simulator_state_in_sdk_order(bridge):
    from riskloco.deploy.robot import SDK_JOINT_NAMES, model_to_sdk
    from riskloco.robots.go2 import JOINT_NAMES

    dds_ = sdk.require()
    part = sdk.Participant(bridge.cfg.domain_id, "lo")
    low = part.reader(sdk.TOPIC_LOWSTATE, dds_.LowState_)
    for _ in range(5):
        bridge.tick()
    assert _wait(lambda: low.latest()[0] is not None and low.latest()[0].tick == 25)
    st = sdk.lowstate_to_state(low.latest()[0])
    f = bridge.frame
    q_model = f.joint_pos[0].numpy().astype(np.float64)
    np.testing.assert_allclose(st.q, model_to_sdk(q_model), atol=1e-6)
    # the SDK's slot 0 is FR_hip, which is model joint JOINT_NAMES.index("FR_hip")
    assert SDK_JOINT_NAMES[0] == "FR_hip"
    assert st.q[0] == pytest.approx(q_model[JOINT_NAMES.index("FR_hip")], abs=1e-6)
    np.testing.assert_allclose(st.dq, model_to_sdk(f.joint_vel[0].numpy()), atol=1e-5)
    np.testing.assert_allclose(st.quat, f.base_quat_w[0].numpy(), atol=1e-6)
    np.testing.assert_allclose(st.gyro, f.base_ang_vel_b[0].numpy(), atol=1e-5)
    part.close()


def test_command_pd_law_reaches_mujoco_and_a_bad_crc_is_dropped(bridge):
    from riskloco.deploy.robot import MODEL_FROM_SDK, model_to_sdk
    from riskloco.robots.go2 import DEFAULT_JOINT_POS

    dds_ = sdk.require()
    part = sdk.Participant(bridge.cfg.domain_id, "lo")
    for _ in range(3):  # limp before any command: no actuator torque
        bridge.tick()
    assert np.abs(bridge.frame.joint_torque[0].numpy()).max() < 1e-3
    rng = np.random.default_rng(0)
    home = model_to_sdk(DEFAULT_JOINT_POS)
    q_t = home + rng.uniform(-0.1, 0.1, 12)
    kp = rng.uniform(20, 40, 12)
    kp[5] = 0.0  # FL calf in damping
    kd = rng.uniform(0.3, 2.0, 12)
    tau_ff = rng.uniform(-1, 1, 12)
    dq_t = rng.uniform(-0.5, 0.5, 12)
    cmd = sdk.new_lowcmd()
    sdk.fill_lowcmd(cmd, q_t, dq_t, kp, kd, tau_ff)
    w = _send(part, dds_.LowCmd_, cmd, bridge)
    for _ in range(3):
        f0 = bridge.frame
        q_m = model_to_sdk(f0.joint_pos[0].numpy().astype(np.float64))
        dq_m = model_to_sdk(f0.joint_vel[0].numpy().astype(np.float64))
        bridge.tick()
        law = tau_ff + kp * (q_t - q_m) + kd * (dq_t - dq_m)
        tau = model_to_sdk(bridge.frame.joint_torque[0].numpy().astype(np.float64))
        # MuJoCo's actuator force of the step, from the state at the step's start
        assert np.all(np.abs(tau - law) <= 0.05 + 0.01 * np.abs(law)), (tau, law)
    assert bridge.crc_errors == 0 and bridge.cmds_applied >= 1
    # a command with a wrong CRC is dropped: the motors keep the last valid command
    bad = sdk.new_lowcmd()
    sdk.fill_lowcmd(bad, home - 0.5, np.zeros(12), np.full(12, 60.0), np.zeros(12), np.zeros(12))
    bad.crc ^= 1
    seq = bridge.sub_cmd.seq
    assert _wait(lambda: (w.write(bad) or True) and bridge.sub_cmd.seq > seq)
    bridge.tick()
    assert bridge.crc_errors >= 1 and bridge.last_rejection.startswith("crc")
    # so is one with the right CRC but the wrong head or level flag (the robot checks both)
    for field, value in (("head", [0xFE, 0xEE]), ("level_flag", 0xEE)):
        odd = sdk.new_lowcmd()
        setattr(odd, field, value)
        sdk.fill_lowcmd(odd, home, np.zeros(12), np.full(12, 60.0), np.zeros(12), np.zeros(12))
        seq = bridge.sub_cmd.seq
        assert _wait(lambda m=odd, n=seq: (w.write(m) or True) and bridge.sub_cmd.seq > n)
        bridge.tick()
        assert bridge.last_rejection.startswith(field), bridge.last_rejection
    assert bridge.header_errors >= 2
    np.testing.assert_allclose(bridge._cmd["kp"], kp.astype(np.float32), rtol=1e-6)
    np.testing.assert_allclose(
        np.asarray(bridge.sim.kp[0])[MODEL_FROM_SDK], np.maximum(kp, 1e-6), rtol=1e-5
    )
    part.close()


@pytest.mark.parametrize("bridge", [{"sport_state": True}], indirect=True)
def test_sport_mode_velocity_round_trip_in_the_base_frame(bridge):
    from riskloco.deploy.runner import sport_velocity_body

    dds_ = sdk.require()
    part = sdk.Participant(bridge.cfg.domain_id, "lo")
    sport = part.reader(sdk.TOPIC_SPORTSTATE, dds_.SportModeState_)
    yaw, roll = math.radians(70), math.radians(10)
    qz = np.array([math.cos(yaw / 2), 0, 0, math.sin(yaw / 2)])
    qx = np.array([math.cos(roll / 2), math.sin(roll / 2), 0, 0])
    w1, x1, y1, z1 = qz
    w2, x2, y2, z2 = qx
    quat = np.array(
        [
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        ]
    )
    qpos = bridge.sim.default_qpos.numpy().astype(np.float64).copy()
    qpos[2] = 1.0  # in the air: nothing touches during the steps
    qpos[3:7] = quat
    qvel = np.zeros(18)
    qvel[0:3] = [0.4, -0.3, 0.1]  # world frame
    bridge.sim.reset_worlds(torch.tensor([0]), torch.tensor(qpos[None]), torch.tensor(qvel[None]))
    bridge.frame = bridge.sim.frame()
    n0 = sport.seq
    bridge.tick()
    assert _wait(lambda: sport.seq > n0)
    msg = sport.latest()[0]
    v_b = bridge.frame.base_lin_vel_b[0].numpy().astype(np.float64)
    np.testing.assert_allclose(sport_velocity_body(msg, "world"), v_b, atol=1e-5)
    assert np.linalg.norm(np.asarray(msg.velocity) - v_b) > 0.1  # the rotation mattered
    part.close()


@pytest.mark.parametrize(
    "bridge", [{"sport_mode": "normal", "release_delay_s": 0.3}], indirect=True
)
def test_the_motion_switcher_and_a_built_in_controller(bridge):
    """CheckMode names the mode that owns the motors; meanwhile rt/sportmodestate is
    published, rt/lowcmd is counted but not applied, the sport service answers; ReleaseMode
    takes effect release_delay_s later; SelectMode takes the motors back."""
    dds_ = sdk.require()
    part = sdk.Participant(bridge.cfg.domain_id, "lo")
    ms = sdk.MotionSwitcher(part)
    sport = part.reader(sdk.TOPIC_SPORTSTATE, dds_.SportModeState_)
    assert ms.check_mode() == ("0", "normal")
    n0 = sport.seq
    bridge.tick()
    assert _wait(lambda: sport.seq > n0)  # a sport mode publishes its state
    cmd = sdk.new_lowcmd()
    sdk.fill_lowcmd(cmd, np.zeros(12), np.zeros(12), np.full(12, 30.0), np.ones(12), np.zeros(12))
    _send(part, dds_.LowCmd_, cmd, bridge)
    bridge.tick()
    assert bridge.cmds_in_sport_mode == 1 and bridge.cmds_applied == 0
    assert np.abs(bridge.frame.joint_torque[0].numpy()).max() < 1e-3  # not applied
    assert ms.stand_down() == 0
    t0 = time.perf_counter()
    assert ms._ms.call(sdk.API_RELEASE_MODE)[0] == 0
    assert ms.check_mode()[1] == "normal"  # not yet: it takes release_delay_s
    while ms.check_mode()[1]:
        assert time.perf_counter() - t0 < 2.0
        time.sleep(0.05)
    assert time.perf_counter() - t0 >= 0.3
    with pytest.raises(sdk.RpcTimeout, match="'sport' service"):
        ms.stand_down(timeout=0.5)  # released: the sport service is gone
    n1 = sport.seq
    for _ in range(3):
        bridge.tick()
    time.sleep(0.1)
    assert sport.seq == n1  # a released Go2 publishes no rt/sportmodestate
    _send(part, dds_.LowCmd_, cmd, bridge)
    bridge.tick()
    assert bridge.cmds_applied == 1
    assert ms._ms.call(sdk.API_SELECT_MODE, '{"name": "ai"}')[0] == 0
    assert ms.check_mode()[1] == "ai"
    assert ms._ms.call(sdk.API_VERSION_ID) == (0, "1.0.0.1")
    assert ms._ms.call(4242)[0] == sdk.RPC_ERR_API_NOT_IMPLEMENTED
    part.close()


def test_the_simulated_remote_reaches_lowstate_wireless_remote(bridge):
    dds_ = sdk.require()
    part = sdk.Participant(bridge.cfg.domain_id, "lo")
    low = part.reader(sdk.TOPIC_LOWSTATE, dds_.LowState_)
    remote = part.writer(sdk.TOPIC_SIM_REMOTE, dds_.WirelessController_)
    bridge.tick()
    assert _wait(lambda: low.latest()[0] is not None)
    assert sdk.parse_wireless_remote(low.latest()[0].wireless_remote).empty
    keys = 1 << sdk.REMOTE_KEYS["A"]
    seq = bridge.sub_remote.seq
    assert _wait(
        lambda: (
            (remote.write(sdk.new_joystick(lx=0.25, ly=-0.5, keys=keys)) or True)
            and bridge.sub_remote.seq > seq
        )
    )
    n = low.seq
    bridge.tick()
    assert _wait(lambda: low.seq > n)
    r = sdk.parse_wireless_remote(low.latest()[0].wireless_remote)
    assert (r.lx, r.ly, r.keys) == (0.25, -0.5, keys) and r.pressed("A")
    part.close()
