"""The deploy loop's pieces that need no DDS: policy loading, observation inputs from the
robot's messages, the joystick, the hardware reward, the motor law of the bridge."""

from __future__ import annotations

import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from riskloco.deploy.bridge import KP_FLOOR, motor_law_to_pd
from riskloco.deploy.operator import JoystickCommand
from riskloco.deploy.runner import (
    KEY_BITS,
    HardwareReward,
    load_deploy_policy,
    projected_gravity,
    sport_velocity_body,
)
from riskloco.policies import shipped_family

PPO = next(p for p in shipped_family() if p.endswith("ppo.pt"))


def _random_quats(n: int, seed: int = 0) -> np.ndarray:
    q = np.random.default_rng(seed).normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def test_load_checkpoint_takes_the_training_gains():
    lp = load_deploy_policy(PPO)
    assert (lp.kp, lp.kd, lp.action_scale) == (25.0, 0.5, 0.25)
    out = lp.policy(torch.zeros(1, 48))
    assert tuple(out.shape) == (1, 12)
    lp2 = load_deploy_policy(PPO, kp=20.0, kd=0.6)
    assert (lp2.kp, lp2.kd) == (20.0, 0.6)


def test_load_onnx_and_bad_inputs(tmp_path):
    from riskloco.rl.export import export_onnx

    onnx = export_onnx(PPO, tmp_path / "ppo.onnx", verbose=False)
    lp = load_deploy_policy(onnx)
    assert (lp.kp, lp.kd, lp.action_scale) == (25.0, 0.5, 0.25)
    obs = np.random.default_rng(0).normal(size=(1, 48)).astype(np.float32)
    ref = load_deploy_policy(PPO).policy(torch.as_tensor(obs)).numpy()
    np.testing.assert_allclose(lp.policy(obs), ref, atol=1e-5)
    with pytest.raises(ValueError, match="not found"):
        load_deploy_policy(tmp_path / "missing.pt")
    (tmp_path / "x.txt").write_text("x")
    with pytest.raises(ValueError, match=r"\.onnx or \.pt"):
        load_deploy_policy(tmp_path / "x.txt")
    with pytest.raises(ValueError, match="kp="):
        load_deploy_policy(PPO, kp=1000.0)


def test_projected_gravity_matches_the_simulator():
    from riskloco.sim.batch import quat_rotate_inverse

    q = _random_quats(50)
    ref = quat_rotate_inverse(q, np.broadcast_to([0.0, 0.0, -1.0], (50, 3)))
    got = np.array([projected_gravity(x) for x in q])
    np.testing.assert_allclose(got, ref, atol=1e-12)


def test_sport_velocity_is_rotated_into_the_base_frame():
    from riskloco.sim.batch import quat_rotate, quat_rotate_inverse

    q = _random_quats(20, seed=1)
    v_b = np.random.default_rng(2).normal(size=(20, 3))
    v_w = quat_rotate(q, v_b)
    for i in range(20):
        msg = SimpleNamespace(velocity=v_w[i].tolist(), imu_state=SimpleNamespace(quaternion=q[i]))
        np.testing.assert_allclose(sport_velocity_body(msg, "world"), v_b[i], atol=1e-12)
        msg_b = SimpleNamespace(
            velocity=v_b[i].tolist(), imu_state=SimpleNamespace(quaternion=q[i])
        )
        np.testing.assert_allclose(sport_velocity_body(msg_b, "body"), v_b[i])
    # a robot turned 90 degrees left walking forward moves along world +y
    yaw = np.array([math.cos(math.pi / 4), 0.0, 0.0, math.sin(math.pi / 4)])
    msg = SimpleNamespace(velocity=[0.0, 0.5, 0.0], imu_state=SimpleNamespace(quaternion=yaw))
    np.testing.assert_allclose(sport_velocity_body(msg), [0.5, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(
        quat_rotate_inverse(yaw[None], np.array([[0.0, 0.5, 0.0]]))[0], [0.5, 0, 0], atol=1e-12
    )


def test_joystick_mapping_deadzone_timeout_and_stop_key():
    js = JoystickCommand(max_cmd=(1.0, 0.5, 1.0), deadzone=0.05, timeout_s=0.5)
    m = SimpleNamespace(lx=0.5, ly=0.8, rx=-0.4, ry=0.0, keys=0)
    cmd, stop = js(m, 0.01)
    np.testing.assert_allclose(
        cmd, [0.8, -0.25, 0.4]
    )  # stick right -> -y; right stick left -> +yaw
    assert not stop
    cmd, _ = js(SimpleNamespace(lx=0.03, ly=-0.02, rx=0.0, ry=0.0, keys=0), 0.01)
    np.testing.assert_array_equal(cmd, 0.0)
    cmd, _ = js(SimpleNamespace(lx=0.0, ly=3.0, rx=0.0, ry=0.0, keys=0), 0.01)
    assert cmd[0] == 1.0  # clipped to full deflection
    cmd, _ = js(m, 0.6)  # stale: stop moving
    np.testing.assert_array_equal(cmd, 0.0)
    _, stop = js(SimpleNamespace(lx=0, ly=0, rx=0, ry=0, keys=1 << KEY_BITS["B"]), 0.01)
    assert stop
    _, stop = js(SimpleNamespace(lx=0, ly=0, rx=0, ry=0, keys=1 << KEY_BITS["A"]), 0.01)
    assert not stop


def test_hardware_reward_terms_and_weights():
    r = HardwareReward(0.02)
    z3, z12 = np.zeros(3), np.zeros(12)
    perfect = r(
        cmd=np.array([0.5, 0, 0.2]),
        v_b=np.array([0.5, 0, 0]),
        gyro=np.array([0, 0, 0.2]),
        grav=np.array([0, 0, -1.0]),
        action=z12,
        last_action=z12,
        tau_est=z12,
    )
    assert perfect == pytest.approx((1.5 + 0.75) * 0.02)
    t = r.terms(
        cmd=np.array([0.5, 0, 0]),
        v_b=z3,
        gyro=np.array([0.3, 0.4, 0.0]),
        grav=np.array([0.1, 0, -0.99]),
        action=np.ones(12),
        last_action=z12,
        tau_est=np.full(12, 2.0),
    )
    assert t["track_lin_vel_xy"] == pytest.approx(math.exp(-0.25 / 0.25))
    assert t["ang_vel_xy_l2"] == pytest.approx(0.25)
    assert t["flat_orientation_l2"] == pytest.approx(0.01)
    assert t["action_rate_l2"] == pytest.approx(12.0)
    assert t["joint_torques_l2"] == pytest.approx(48.0)
    assert set(t) == set(HardwareReward.TERMS)
    # a step that only pays penalties is clipped at 0, as in training
    bad = r(
        cmd=np.array([1.0, 0, 0]),
        v_b=np.array([-1.0, 0, 0]),
        gyro=np.array([5.0, 5.0, 3.0]),
        grav=np.array([0.5, 0, -0.8]),
        action=np.ones(12) * 3,
        last_action=-np.ones(12) * 3,
        tau_est=np.full(12, 20.0),
    )
    assert bad == 0.0


def test_motor_law_reaches_the_pd_actuator_exactly():
    rng = np.random.default_rng(0)
    for _ in range(50):
        q, dq, q_m, dq_m = rng.normal(size=(4, 12))
        kp = rng.uniform(0, 60, 12)
        kp[:3] = 0.0  # damping slots
        kd = rng.uniform(0, 5, 12)
        tau = rng.normal(size=12)
        tgt, kp_e, kd_e = motor_law_to_pd(q, dq, kp, kd, tau, q_m)
        law = tau + kp * (q - q_m) + kd * (dq - dq_m)
        pd = kp_e * (tgt - q_m) - kd_e * dq_m
        np.testing.assert_allclose(pd, law, atol=1e-9, rtol=1e-9)
        assert np.all(kp_e >= KP_FLOOR)
    # motors switched off give no torque, whatever the message says
    tgt, kp_e, kd_e = motor_law_to_pd(q, dq, kp, kd, tau, q_m, on=np.zeros(12, bool))
    np.testing.assert_allclose(kp_e * (tgt - q_m) - kd_e * dq_m, 0.0, atol=1e-12)


# ------------------------------------------------------------------ the reward is the env's


def _signals(rng: np.random.Generator) -> dict[str, np.ndarray]:
    return {
        "cmd": rng.normal(size=3),
        "v_b": rng.normal(size=3),
        "gyro": rng.normal(size=3),
        "grav": rng.normal(size=3),
        "action": rng.normal(size=12).astype(np.float32).astype(np.float64),
        "last_action": rng.normal(size=12).astype(np.float32).astype(np.float64),
        "tau_est": rng.normal(size=12) * 5.0,
    }


def test_hardware_reward_gives_the_hand_computed_formulas():
    """Identical signals through the env's term functions and through the six formulas
    written out by hand: the same numbers. torch's reductions and exp round differently
    from numpy's and math's in the last bits (measured: at most 4e-15 relative), so
    "the same" is rel 1e-13."""
    from riskloco.envs.config import RewardsConfig

    cfg, dt = RewardsConfig(), 0.02
    r = HardwareReward(dt, cfg)
    sig = cfg.tracking_sigma
    rng = np.random.default_rng(0)
    for _ in range(200):
        s = _signals(rng)
        by_hand = {
            "track_lin_vel_xy": math.exp(-float(np.sum((s["cmd"][:2] - s["v_b"][:2]) ** 2)) / sig),
            "track_ang_vel_z": math.exp(-float((s["cmd"][2] - s["gyro"][2]) ** 2) / sig),
            "ang_vel_xy_l2": float(np.sum(s["gyro"][:2] ** 2)),
            "flat_orientation_l2": float(np.sum(s["grav"][:2] ** 2)),
            "action_rate_l2": float(np.sum((s["action"] - s["last_action"]) ** 2)),
            "joint_torques_l2": float(np.sum(s["tau_est"] ** 2)),
        }
        got = r.terms(**s)
        assert list(got) == list(by_hand)
        for k, v in by_hand.items():
            assert got[k] == pytest.approx(v, rel=1e-13, abs=1e-300), k
        total = sum(getattr(cfg, k) * v for k, v in by_hand.items()) * dt
        assert r(**s) == pytest.approx(max(total, 0.0), rel=1e-13, abs=1e-15)


def test_hardware_reward_follows_the_env_config_and_term_functions(monkeypatch):
    """A weight or a parameter changed on RewardsConfig, or the env's term function
    itself, changes the deploy reward: it is the env's term, not a copy."""
    from dataclasses import replace

    import riskloco.envs.mdp.rewards as env_rewards
    from riskloco.envs.config import RewardsConfig

    s = _signals(np.random.default_rng(1))
    s["cmd"], s["v_b"], s["gyro"][2] = np.array([0.5, 0.0, 0.2]), np.array([0.5, 0.0, 0.0]), 0.2
    base = RewardsConfig()
    r0 = HardwareReward(0.02, base)
    heavier = HardwareReward(0.02, replace(base, track_lin_vel_xy=3.0))
    assert heavier(**s) == pytest.approx(r0(**s) + 1.5 * 1.0 * 0.02)
    off = dict(s, v_b=np.zeros(3))  # 0.5 m/s off the command: error 0.25
    wider = HardwareReward(0.02, replace(base, tracking_sigma=1.0))
    assert r0.terms(**off)["track_lin_vel_xy"] == pytest.approx(math.exp(-1.0))
    assert wider.terms(**off)["track_lin_vel_xy"] == pytest.approx(math.exp(-0.25))
    s2 = dict(s, gyro=np.array([0.3, 0.4, 0.0]))
    lower = HardwareReward(0.02, replace(base, ang_vel_xy_l2=-1.0))
    assert lower.terms(**s2)["ang_vel_xy_l2"] == pytest.approx(0.25)
    assert lower.w["ang_vel_xy_l2"] == -1.0 and r0.w["ang_vel_xy_l2"] == base.ang_vel_xy_l2
    # a left-out term's weight changes nothing
    assert HardwareReward(0.02, replace(base, joint_acc_l2=-5.0))(**s) == r0(**s)
    # the env's function is what deploy calls
    monkeypatch.setattr(env_rewards, "flat_orientation_l2", lambda env: torch.full((1,), 7.0))
    assert HardwareReward(0.02, base).terms(**s)["flat_orientation_l2"] == 7.0


def test_hardware_reward_places_every_declared_term():
    from riskloco.deploy.runner import RobotSignals
    from riskloco.envs.config import REWARD_TERM_NAMES
    from riskloco.envs.mdp import rewards as env_rewards

    assert set(HardwareReward.SIGNALS) | set(HardwareReward.LEFT_OUT) == set(REWARD_TERM_NAMES)
    assert not set(HardwareReward.SIGNALS) & set(HardwareReward.LEFT_OUT)

    class Unplaced(HardwareReward):
        LEFT_OUT = {"joint_acc_l2": "x", "feet_air_time": "x"}

    with pytest.raises(ValueError, match="lin_vel_z_l2"):
        Unplaced(0.02)
    # what a robot cannot measure is absent, not zero
    env = RobotSignals.from_robot(**_signals(np.random.default_rng(2)))
    for name in ("joint_acc_l2", "feet_air_time"):
        with pytest.raises(AttributeError):
            term = getattr(env_rewards, name)
            term(env) if name == "joint_acc_l2" else term(env, threshold=0.5, min_command=0.1)


# ------------------------------------------------------------------ the policy fits the Go2 env


def test_deploy_reads_the_go2_env_sizes(tmp_path, monkeypatch):
    from riskloco.deploy import runner
    from riskloco.envs import GO2_ENV_ID
    from riskloco.envs.velocity import VelocityEnv
    from riskloco.rl.export import export_onnx

    assert runner.go2_policy_sizes() == (GO2_ENV_ID, VelocityEnv.num_obs, VelocityEnv.num_actions)
    onnx = export_onnx(PPO, tmp_path / "ppo.onnx", verbose=False)
    monkeypatch.setattr(runner, "go2_policy_sizes", lambda: (GO2_ENV_ID, 47, 12))
    with pytest.raises(ValueError, match=r"ppo\.pt expects obs 48 and actions 12.*has obs 47"):
        load_deploy_policy(PPO)
    with pytest.raises(ValueError, match=r"ONNX policy .*ppo\.onnx expects obs 48 .*obs 47"):
        load_deploy_policy(onnx)
    monkeypatch.setattr(runner, "go2_policy_sizes", lambda: ("riskloco/Other-v0", 48, 12))
    with pytest.raises(ValueError, match="trained on riskloco/Go2Velocity-v0.*Other-v0"):
        load_deploy_policy(PPO)


# ------------------------------------------------------------------ the bandit's blocks


def test_deploy_blocks_are_the_selector_s_schedule():
    """The loop's bandit step on synthetic ticks: every block of T steps sums the
    HardwareReward of its steps, updates the bandit (BlockSchedule), logs the block, and
    the next arm starts from the last action."""
    from riskloco.bandit.selector import BlockSchedule
    from riskloco.deploy.control import Tick
    from riskloco.deploy.robot import RobotState
    from riskloco.deploy.runner import DeployConfig, Deployer

    lp = load_deploy_policy(PPO)
    dep = Deployer(DeployConfig(), [lp, lp], select="eb-ucb", block_steps=3)
    blocks, loop = dep.bandit_blocks, dep.control
    assert isinstance(blocks.schedule, BlockSchedule) and blocks.schedule.bandit is blocks.bandit
    assert loop.blocks is blocks and blocks.reward is dep.reward
    dep.events.echo = False
    loop.arm = blocks.start()
    rng = np.random.default_rng(3)
    want, rewards = [], []
    for step in range(7):
        s = _signals(rng)
        st = SimpleNamespace(gyro=s["gyro"], tau_est=s["tau_est"], quat=np.array([1.0, 0, 0, 0]))
        rs = RobotState(s["v_b"], s["gyro"], s["grav"], np.zeros(12), np.zeros(12))
        tick = Tick(0.0, 0.0, st, command=s["cmd"])
        ctrl = loop.controllers[loop.arm]
        ctrl.last_action = s["action"].astype(np.float32)
        loop.prev_action = s["last_action"].astype(np.float32)
        rewards.append(
            dep.reward(
                cmd=s["cmd"], v_b=s["v_b"], gyro=s["gyro"], grav=s["grav"],
                action=ctrl.last_action.astype(np.float64),
                last_action=loop.prev_action.astype(np.float64), tau_est=s["tau_est"],
            )
        )  # fmt: skip
        arm_before = loop.arm
        loop._block_step(tick, rs)
        if (step + 1) % 3 == 0:
            want.append((arm_before, sum(rewards[-3:])))
            np.testing.assert_array_equal(
                loop.controllers[loop.arm].last_action, s["action"].astype(np.float32)
            )
    assert [(b["arm"], b["steps"]) for b in dep.blocks] == [(a, 3) for a, _ in want]
    assert [b["return"] for b in dep.blocks] == [r for _, r in want]
    assert dep.blocks[-1]["counts"] == np.asarray(blocks.bandit.counts).tolist()
    assert sum(blocks.bandit.counts) == 2 and blocks.schedule.steps == 1
    assert [e["event"] for e in dep.events.events].count("block_start") == 3


@pytest.fixture(scope="module")
def conditioned_go2(tmp_path_factory):
    """One iteration of alpha-DPPO on 8 Go2 worlds, and its ONNX export (inputs obs, alpha)."""
    from dataclasses import replace

    from riskloco.rl.config import Go2EnvConfig, PolicyConfig, PPOConfig, RunnerConfig, TrainConfig
    from riskloco.rl.export import export_onnx
    from riskloco.rl.runner import train

    root = tmp_path_factory.mktemp("conditioned")
    cfg = TrainConfig(algo="alpha-dppo", total_steps=8 * 8, env=Go2EnvConfig(num_envs=8),
                      policy=PolicyConfig(hidden_dims=(16, 16)), ppo=PPOConfig(num_steps=8),
                      runner=RunnerConfig(log_dir=str(root), run_name="c", progress=False,
                                          tensorboard=False))  # fmt: skip
    cfg = replace(cfg, alpha_dppo=replace(cfg.alpha_dppo, num_quantiles=8))
    pt = Path(train(cfg)) / "checkpoints" / "last.pt"
    return pt, export_onnx(pt, root / "c.onnx", verbose=False)


def test_a_conditioned_policy_deploys_at_its_level_from_pt_and_onnx(conditioned_go2):
    pt, onnx = conditioned_go2
    obs = np.random.default_rng(0).normal(size=(1, 48)).astype(np.float32)
    for a in (0.05, 1.0):
        ref = load_deploy_policy(f"{pt}@{a}").policy(torch.as_tensor(obs)).numpy()
        lp = load_deploy_policy(f"{onnx}@{a}")
        assert lp.name.endswith(f"@{a:g}")
        np.testing.assert_allclose(lp.policy(obs), ref, atol=1e-5)
    low = load_deploy_policy(f"{onnx}@0.05").policy(obs)
    assert not np.allclose(low, load_deploy_policy(f"{onnx}@1").policy(obs))
    with pytest.raises(ValueError, match=r"give its risk level as FILE\.onnx@ALPHA"):
        load_deploy_policy(onnx)


def test_a_plain_onnx_policy_refuses_a_level(ppo_onnx):
    with pytest.raises(ValueError, match="only an alpha-conditioned ONNX policy"):
        load_deploy_policy(f"{ppo_onnx}@0.25")
