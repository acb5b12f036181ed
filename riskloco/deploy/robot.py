"""The robot boundary: joint-order mapping, a robot interface, a simulated robot behind it,
and a controller that runs an exported (ONNX) or PyTorch policy at 50 Hz.

Inside riskloco joints are in MuJoCo model order (FL, FR, RL, RR legs); Unitree's SDK uses
FR, FL, RR, RL. :data:`SDK_FROM_MODEL` and :data:`MODEL_FROM_SDK` map between them and are
used only here.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from riskloco.robots.go2 import DEFAULT_JOINT_POS, JOINT_NAMES

SDK_JOINT_NAMES: tuple[str, ...] = tuple(
    f"{leg}_{p}" for leg in ("FR", "FL", "RR", "RL") for p in ("hip", "thigh", "calf")
)
#: sdk_vector = model_vector[SDK_FROM_MODEL]
SDK_FROM_MODEL = np.array([JOINT_NAMES.index(n) for n in SDK_JOINT_NAMES])
#: model_vector = sdk_vector[MODEL_FROM_SDK]
MODEL_FROM_SDK = np.array([SDK_JOINT_NAMES.index(n) for n in JOINT_NAMES])


@dataclass
class RobotState:
    """What the policy needs, in SDK joint order (as a real Go2 reports it)."""

    base_lin_vel_b: np.ndarray  # [3] (e.g. from motion capture or an estimator)
    base_ang_vel_b: np.ndarray  # [3] gyro
    projected_gravity_b: np.ndarray  # [3] from the IMU orientation
    joint_pos: np.ndarray  # [12] SDK order
    joint_vel: np.ndarray  # [12] SDK order


class Robot(Protocol):
    control_dt: float

    def read_state(self) -> RobotState: ...

    def send_joint_targets(self, q_sdk: np.ndarray, kp: float, kd: float) -> None: ...


class PolicyController:
    """Builds the 48-dim observation, runs the policy, returns SDK-order joint targets.

    ``policy`` maps obs[1, 48] (float32 numpy) to actions[1, 12]; use :class:`OnnxPolicy` for
    an exported file or wrap a :func:`riskloco.rl.checkpoint.load_policy` policy.
    """

    def __init__(self, policy, action_scale: float = 0.25):
        self.policy = policy
        self.action_scale = action_scale
        self.last_action = np.zeros(12, dtype=np.float32)

    def observation(self, s: RobotState, command: np.ndarray) -> np.ndarray:
        q = s.joint_pos[MODEL_FROM_SDK] - DEFAULT_JOINT_POS
        dq = s.joint_vel[MODEL_FROM_SDK]
        obs = np.concatenate(
            [s.base_lin_vel_b, s.base_ang_vel_b, s.projected_gravity_b, command, q, dq, self.last_action]
        )
        return obs.astype(np.float32)[None]

    def __call__(self, s: RobotState, command: np.ndarray) -> np.ndarray:
        a = np.asarray(self.policy(self.observation(s, command)), dtype=np.float32).reshape(12)
        self.last_action = a
        q_model = DEFAULT_JOINT_POS + self.action_scale * a
        return q_model[SDK_FROM_MODEL]


class OnnxPolicy:
    """An exported policy (``riskloco export``) run with onnxruntime; normaliser included."""

    def __init__(self, path: str):
        import onnxruntime as ort

        self.session = ort.InferenceSession(path, providers=["CPUExecutionProvider"])
        self.input = self.session.get_inputs()[0].name

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        return self.session.run(None, {self.input: obs.astype(np.float32)})[0]


class SimRobot:
    """A simulated Go2 (one MuJoCo world) behind the :class:`Robot` interface."""

    def __init__(self, variant: str = "fast", scene: str = "plane", seed: int = 0):
        import torch

        from riskloco.sim import BatchSim, SceneConfig, SimConfig

        self._torch = torch
        self.sim = BatchSim(SimConfig(variant=variant, scene=SceneConfig(kind=scene)), num_worlds=1, seed=seed)
        self.control_dt = self.sim.control_dt
        qpos = torch.zeros(1, 19)
        qpos[0, 2] = 0.4
        qpos[0, 3] = 1.0
        qpos[0, 7:] = torch.as_tensor(DEFAULT_JOINT_POS, dtype=torch.float32)
        self.sim.reset_worlds(torch.tensor([0]), qpos, torch.zeros(1, 18))
        self.frame = self.sim.frame()

    def read_state(self) -> RobotState:
        f = self.frame
        jp = f.joint_pos[0].numpy().astype(np.float64)
        jv = f.joint_vel[0].numpy().astype(np.float64)
        return RobotState(
            base_lin_vel_b=f.base_lin_vel_b[0].numpy(),
            base_ang_vel_b=f.base_ang_vel_b[0].numpy(),
            projected_gravity_b=f.projected_gravity_b[0].numpy(),
            joint_pos=jp[SDK_FROM_MODEL],
            joint_vel=jv[SDK_FROM_MODEL],
        )

    def send_joint_targets(self, q_sdk: np.ndarray, kp: float = 25.0, kd: float = 0.5) -> None:
        t = self._torch
        self.sim.set_pd_gains(t.full((1, 12), float(kp)), t.full((1, 12), float(kd)))
        q_model = np.asarray(q_sdk, dtype=np.float32)[MODEL_FROM_SDK]
        self.frame = self.sim.step(t.as_tensor(q_model)[None])
