"""The robot boundary: SDK joint order, the controller's observation, the sim robot, ONNX."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch

from riskloco.deploy.robot import (
    MODEL_FROM_SDK,
    SDK_FROM_MODEL,
    SDK_JOINT_NAMES,
    OnnxPolicy,
    PolicyController,
    RobotState,
    SimRobot,
    TorchPolicy,
    model_to_sdk,
    run_controller,
    sdk_to_model,
)
from riskloco.robots.go2 import DEFAULT_JOINT_POS, JOINT_NAMES


def test_joint_order_mapping():
    assert SDK_JOINT_NAMES[:3] == ("FR_hip", "FR_thigh", "FR_calf")
    assert SDK_JOINT_NAMES[3:6] == ("FL_hip", "FL_thigh", "FL_calf")
    assert SDK_FROM_MODEL[0] == 3  # the SDK's first joint, FR_hip, is model joint 3
    assert JOINT_NAMES[3] == "FR_hip"
    assert MODEL_FROM_SDK[JOINT_NAMES.index("FL_hip")] == 3  # FL_hip is SDK joint 3
    assert [JOINT_NAMES[i] for i in SDK_FROM_MODEL] == list(SDK_JOINT_NAMES)
    assert [SDK_JOINT_NAMES[i] for i in MODEL_FROM_SDK] == list(JOINT_NAMES)
    q = np.arange(12.0)
    np.testing.assert_array_equal(sdk_to_model(model_to_sdk(q)), q)
    np.testing.assert_array_equal(model_to_sdk(sdk_to_model(q)), q)
    batch = np.random.default_rng(0).normal(size=(5, 12))
    np.testing.assert_array_equal(sdk_to_model(model_to_sdk(batch)), batch)
    assert model_to_sdk(q)[0] == 3.0  # FR_hip's value sits at model index 3


def _state_from_env(env) -> RobotState:
    f = env.frame
    return RobotState(
        base_lin_vel_b=f.base_lin_vel_b[0].numpy(),
        base_ang_vel_b=f.base_ang_vel_b[0].numpy(),
        projected_gravity_b=f.projected_gravity_b[0].numpy(),
        joint_pos=model_to_sdk(f.joint_pos[0].numpy()),
        joint_vel=model_to_sdk(f.joint_vel[0].numpy()),
    )


def test_controller_observation_is_the_training_observation():
    from riskloco.envs.config import VelocityEnvConfig
    from riskloco.envs.mdp import observations
    from riskloco.envs.velocity import VelocityEnv

    base = VelocityEnvConfig()
    env = VelocityEnv(replace(base, num_envs=1, noise=replace(base.noise, enabled=False)))
    env.reset()
    g = torch.Generator().manual_seed(0)
    for _ in range(3):
        env.step(0.5 * torch.randn(1, 12, generator=g))
    ctrl = PolicyController(lambda obs: np.zeros((1, 12), np.float32))
    ctrl.last_action = env.actions[0].numpy().copy()
    obs = ctrl.observation(_state_from_env(env), env.commands[0].numpy())
    ref = observations.compute(env).numpy()
    assert obs.shape == (1, 48) and obs.dtype == np.float32
    np.testing.assert_allclose(obs, ref, atol=1e-5)


def test_controller_maps_actions_to_sdk_targets():
    a = np.linspace(-1, 1, 12).astype(np.float32)
    ctrl = PolicyController(lambda obs: a[None])
    s = RobotState(np.zeros(3), np.zeros(3), np.array([0, 0, -1.0]), np.zeros(12), np.zeros(12))
    q_sdk = ctrl(s, np.array([0.5, 0.0, 0.0]))
    np.testing.assert_allclose(sdk_to_model(q_sdk), DEFAULT_JOINT_POS + 0.25 * a, atol=1e-6)
    np.testing.assert_allclose(ctrl.last_action, a)
    np.testing.assert_allclose(ctrl.observation(s, np.zeros(3))[0, 36:], a)
    ctrl.reset()
    assert not ctrl.last_action.any()


def test_sim_robot_runs_a_checkpoint(checkpoint):
    from riskloco.rl.checkpoint import load_policy

    robot = SimRobot()
    assert robot.control_dt == pytest.approx(0.02)
    s0 = robot.read_state()
    np.testing.assert_allclose(s0.joint_pos, model_to_sdk(DEFAULT_JOINT_POS), atol=1e-5)
    ctrl = PolicyController(load_policy(checkpoint))
    assert isinstance(ctrl.policy, TorchPolicy)
    states = run_controller(robot, ctrl, np.array([0.5, 0.0, 0.0]), steps=20)
    assert len(states) == 20
    for s in states:
        for v in (
            s.base_lin_vel_b,
            s.base_ang_vel_b,
            s.projected_gravity_b,
            s.joint_pos,
            s.joint_vel,
        ):
            assert np.isfinite(v).all()
    assert robot.sim.qpos[0, 2] > 0.1  # still above the ground


def test_onnx_policy_matches_torch(checkpoint, tmp_path):
    from riskloco.rl.checkpoint import load_policy
    from riskloco.rl.export import export_onnx

    path = export_onnx(checkpoint, tmp_path / "policy.onnx", verbose=False)
    onnx_pol = OnnxPolicy(path)
    torch_pol = load_policy(checkpoint)
    obs = np.random.default_rng(0).normal(scale=2.0, size=(64, 48)).astype(np.float32)
    np.testing.assert_allclose(onnx_pol(obs), torch_pol(torch.as_tensor(obs)).numpy(), atol=1e-5)
    # the same SDK targets through the controller, from a real robot state
    s = SimRobot().read_state()
    cmd = np.array([0.3, 0.0, 0.1])
    np.testing.assert_allclose(
        PolicyController(onnx_pol)(s, cmd), PolicyController(torch_pol)(s, cmd), atol=1e-5
    )
