"""The robot boundary: joint-order mapping, a robot interface, a simulated robot behind it,
and a controller that runs an exported (ONNX) or PyTorch policy at 50 Hz.

Inside riskloco joints are in MuJoCo model order (FL, FR, RL, RR legs); Unitree's SDK uses
FR, FL, RR, RL. :data:`SDK_FROM_MODEL` and :data:`MODEL_FROM_SDK` map between them and are
used only here.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from riskloco.robots.go2 import DEFAULT_JOINT_POS, INIT_BASE_HEIGHT, JOINT_NAMES

__all__ = [
    "SDK_JOINT_NAMES",
    "SDK_FROM_MODEL",
    "MODEL_FROM_SDK",
    "model_to_sdk",
    "sdk_to_model",
    "RobotState",
    "Robot",
    "PolicyController",
    "TorchPolicy",
    "OnnxPolicy",
    "SimRobot",
    "run_controller",
]

SDK_JOINT_NAMES: tuple[str, ...] = tuple(
    f"{leg}_{p}" for leg in ("FR", "FL", "RR", "RL") for p in ("hip", "thigh", "calf")
)
#: sdk_vector = model_vector[SDK_FROM_MODEL]
SDK_FROM_MODEL = np.array([JOINT_NAMES.index(n) for n in SDK_JOINT_NAMES])
#: model_vector = sdk_vector[MODEL_FROM_SDK]
MODEL_FROM_SDK = np.array([SDK_JOINT_NAMES.index(n) for n in JOINT_NAMES])


def model_to_sdk(q_model: np.ndarray) -> np.ndarray:
    """[..., 12] in model order -> SDK order."""
    return np.asarray(q_model)[..., SDK_FROM_MODEL]


def sdk_to_model(q_sdk: np.ndarray) -> np.ndarray:
    """[..., 12] in SDK order -> model order."""
    return np.asarray(q_sdk)[..., MODEL_FROM_SDK]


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


class TorchPolicy:
    """A :func:`riskloco.rl.checkpoint.load_policy` policy (or any torch module
    ``obs[N, O] -> actions[N, A]``) behind the numpy interface of :class:`OnnxPolicy`."""

    def __init__(self, module: Any):
        import torch

        self._torch = torch
        self.module = module

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        torch = self._torch
        with torch.no_grad():
            out = self.module(torch.as_tensor(np.asarray(obs, dtype=np.float32)))
        return out.detach().cpu().numpy()


def _numpy_policy(policy: Any) -> Any:
    try:
        import torch
    except ImportError:  # pragma: no cover
        return policy
    return TorchPolicy(policy) if isinstance(policy, torch.nn.Module) else policy


class PolicyController:
    """Builds the 48-dim observation, runs the policy, returns SDK-order joint targets.

    ``policy`` maps obs[1, 48] (float32 numpy) to actions[1, 12]; use :class:`OnnxPolicy` for
    an exported file; a torch module (e.g. :func:`riskloco.rl.checkpoint.load_policy`) is
    wrapped in :class:`TorchPolicy`. The observation and the action mapping are the training
    env's (``riskloco.envs.mdp.observations``, ``action_scale``, ``clip_actions``), without
    observation noise.
    """

    def __init__(self, policy, action_scale: float = 0.25, clip_actions: float = 100.0):
        self.policy = _numpy_policy(policy)
        self.action_scale = float(action_scale)
        self.clip_actions = float(clip_actions)
        self.last_action = np.zeros(12, dtype=np.float32)

    def reset(self) -> None:
        """Forget the last action (call when a new episode starts)."""
        self.last_action = np.zeros(12, dtype=np.float32)

    def observation(self, s: RobotState, command: np.ndarray) -> np.ndarray:
        """obs[1, 48] float32: base lin vel, base ang vel, projected gravity, command (vx, vy,
        yaw rate), joint pos - default, joint vel (model order), last action."""
        command = np.asarray(command, dtype=np.float64).reshape(3)
        q = sdk_to_model(np.asarray(s.joint_pos, dtype=np.float64)) - DEFAULT_JOINT_POS
        dq = sdk_to_model(np.asarray(s.joint_vel, dtype=np.float64))
        obs = np.concatenate(
            [
                np.asarray(s.base_lin_vel_b, dtype=np.float64).reshape(3),
                np.asarray(s.base_ang_vel_b, dtype=np.float64).reshape(3),
                np.asarray(s.projected_gravity_b, dtype=np.float64).reshape(3),
                command,
                q,
                dq,
                self.last_action.astype(np.float64),
            ]
        )
        return obs.astype(np.float32)[None]

    def __call__(self, s: RobotState, command: np.ndarray) -> np.ndarray:
        """Joint position targets [12] in SDK order for the current state and command."""
        a = np.asarray(self.policy(self.observation(s, command)), dtype=np.float32).reshape(12)
        a = np.clip(np.nan_to_num(a), -self.clip_actions, self.clip_actions)
        self.last_action = a
        q_model = DEFAULT_JOINT_POS + self.action_scale * a.astype(np.float64)
        return model_to_sdk(q_model)


class OnnxPolicy:
    """An exported policy (``riskloco export``) run with onnxruntime; normaliser included.
    An alpha-conditioned one (inputs ``obs`` and ``alpha``) runs at the risk level ``alpha``
    it is given here; a plain one takes none.

    Raises:
        ValueError: a conditioned model without ``alpha``, or a plain one with it."""

    def __init__(self, path: str | Path, alpha: float | None = None):
        import onnxruntime as ort

        opts = ort.SessionOptions()
        opts.intra_op_num_threads = 1  # a 48 -> 12 MLP: threads only add wake-up latency
        opts.inter_op_num_threads = 1
        self.session = ort.InferenceSession(
            str(path), sess_options=opts, providers=["CPUExecutionProvider"]
        )
        names = [i.name for i in self.session.get_inputs()]
        self.input = names[0]
        self.conditioned = names[1:] == ["alpha"]
        if self.conditioned and alpha is None:
            raise ValueError(
                f"{path}: an alpha-conditioned ONNX policy (inputs obs and alpha) is a policy "
                "for every alpha: give its risk level as FILE.onnx@ALPHA (e.g. @0.25)"
            )
        if not self.conditioned and alpha is not None:
            raise ValueError(
                f"{path}@{alpha:g}: only an alpha-conditioned ONNX policy (inputs obs and "
                f"alpha) takes @ALPHA; this one's inputs are {names}"
            )
        self.alpha = alpha

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        x = np.asarray(obs, dtype=np.float32)
        feed = {self.input: x}
        if self.conditioned:
            feed["alpha"] = np.full((x.shape[0], 1), self.alpha, dtype=np.float32)
        return self.session.run(None, feed)[0]


class SimRobot:
    """A simulated Go2 (one MuJoCo world) behind the :class:`Robot` interface, standing in
    the home pose at reset."""

    def __init__(self, variant: str = "fast", scene: str = "plane", seed: int = 0):
        import torch

        from riskloco.sim import BatchSim, SceneConfig, SimConfig

        self._torch = torch
        self.sim = BatchSim(
            SimConfig(variant=variant, scene=SceneConfig(kind=scene)), num_worlds=1, seed=seed
        )
        self.scene = scene
        self.control_dt = self.sim.control_dt
        self._gains: tuple[float, float] | None = None
        self.reset()

    def reset(self) -> None:
        torch = self._torch
        qpos = torch.zeros(1, 19)
        xy = torch.zeros(1, 2)
        qpos[0, 2] = (
            INIT_BASE_HEIGHT if self.scene == "plane" else float(self.sim.spawn_height(xy)[0])
        )
        qpos[0, 3] = 1.0
        qpos[0, 7:] = torch.as_tensor(DEFAULT_JOINT_POS, dtype=torch.float32)
        self.sim.reset_worlds(torch.tensor([0]), qpos, torch.zeros(1, 18))
        self.frame = self.sim.frame()

    def read_state(self) -> RobotState:
        f = self.frame
        jp = f.joint_pos[0].numpy().astype(np.float64)
        jv = f.joint_vel[0].numpy().astype(np.float64)
        return RobotState(
            base_lin_vel_b=f.base_lin_vel_b[0].numpy().astype(np.float64),
            base_ang_vel_b=f.base_ang_vel_b[0].numpy().astype(np.float64),
            projected_gravity_b=f.projected_gravity_b[0].numpy().astype(np.float64),
            joint_pos=model_to_sdk(jp),
            joint_vel=model_to_sdk(jv),
        )

    def send_joint_targets(self, q_sdk: np.ndarray, kp: float = 25.0, kd: float = 0.5) -> None:
        """Hold ``q_sdk`` (SDK order) with PD gains (kp, kd) for one control step."""
        t = self._torch
        gains = (float(kp), float(kd))
        if gains != self._gains:
            self.sim.set_pd_gains(t.full((1, 12), gains[0]), t.full((1, 12), gains[1]))
            self._gains = gains
        q_model = sdk_to_model(np.asarray(q_sdk, dtype=np.float32).reshape(12))
        self.frame = self.sim.step(t.as_tensor(q_model, dtype=t.float32)[None])


def run_controller(
    robot: Robot,
    controller: PolicyController,
    command: np.ndarray,
    steps: int,
    kp: float = 25.0,
    kd: float = 0.5,
) -> list[RobotState]:
    """``steps`` control steps of read state -> policy -> send targets (no wall-clock
    pacing: a real robot's ``send_joint_targets`` keeps time). Returns the states read."""
    states = []
    for _ in range(int(steps)):
        s = robot.read_state()
        states.append(s)
        robot.send_joint_targets(controller(s, command), kp, kd)
    return states
