"""The robot's signals as the policy and the env's reward terms see them: gravity in the base
frame from the IMU quaternion, the sport-mode velocity in the base frame, and the training
reward scored on the robot (:class:`HardwareReward` over :class:`RobotSignals`), which the
bandit's blocks (:mod:`riskloco.deploy.bandit_block`) sum."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = [
    "SPORT_VELOCITY_FRAMES",
    "projected_gravity",
    "sport_velocity_body",
    "RobotFrame",
    "RobotSignals",
    "HardwareReward",
]

SPORT_VELOCITY_FRAMES = ("world", "body")
"""Frames rt/sportmodestate's velocity may be in (:func:`sport_velocity_body`): world (as
Unitree's own MuJoCo bridge publishes it; rotated into the base frame) or body."""


def projected_gravity(quat: np.ndarray) -> np.ndarray:
    """Unit gravity in the base frame, R(q)^T (0, 0, -1), for a (w, x, y, z) quaternion."""
    w, x, y, z = np.asarray(quat, np.float64) / np.linalg.norm(quat)
    return np.array([-2 * (x * z - w * y), -2 * (y * z + w * x), -(1 - 2 * (x * x + y * y))])


def sport_velocity_body(msg: Any, frame: str = "world") -> np.ndarray:
    """``SportModeState_.velocity`` in the base frame: rotated by R(q)^T with the message's
    own IMU quaternion when it is a world-frame velocity."""
    v = np.asarray(msg.velocity, np.float64)
    if frame == "body":
        return v
    w, x, y, z = np.asarray(msg.imu_state.quaternion, np.float64)
    n = math.sqrt(w * w + x * x + y * y + z * z) or 1.0
    w, x, y, z = w / n, x / n, y / n, z / n
    R = np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )
    return R.T @ v


@dataclass(frozen=True)
class RobotFrame:
    """The part of :class:`riskloco.sim.SimFrame` the reward terms read, from the robot's
    signals (one world: ``[1, ...]`` float64 tensors): ``base_lin_vel_b[1,3]`` (the velocity
    source), ``base_ang_vel_b[1,3]`` (the IMU gyro), ``projected_gravity_b[1,3]`` (from the
    IMU quaternion), ``joint_torque_sq[1,12]`` (the motors' ``tau_est`` squared)."""

    base_lin_vel_b: Any
    base_ang_vel_b: Any
    projected_gravity_b: Any
    joint_torque_sq: Any


@dataclass(frozen=True)
class RobotSignals:
    """One control step of a robot as the env's reward terms
    (:mod:`riskloco.envs.mdp.rewards`) see an env: the attributes of
    :class:`riskloco.envs.velocity.VelocityEnv` they read that a Go2 can measure, for one
    world. ``commands[1,3]``, ``actions[1,12]`` (the policy's last action),
    ``last_actions[1,12]`` (the one before), ``frame`` (:class:`RobotFrame`). What the robot
    cannot measure (``joint_acc``, ``feet_first_contact``, ``feet_last_air_time``) is
    absent, so a term that reads it fails loudly instead of scoring a made-up value."""

    commands: Any
    actions: Any
    last_actions: Any
    frame: RobotFrame

    @classmethod
    def from_robot(
        cls,
        cmd: np.ndarray,
        v_b: np.ndarray,
        gyro: np.ndarray,
        grav: np.ndarray,
        action: np.ndarray,
        last_action: np.ndarray,
        tau_est: np.ndarray,
    ) -> RobotSignals:
        """From the deploy loop's numpy signals: the command (vx, vy, yaw rate), the base
        velocity [3], gyro [3], projected gravity [3], the action and the one before [12],
        the motors' torque estimate [12]."""
        import torch

        def row(x: Any) -> Any:
            return torch.as_tensor(np.asarray(x, np.float64).reshape(1, -1))

        tau = np.asarray(tau_est, np.float64)
        frame = RobotFrame(row(v_b), row(gyro), row(grav), row(tau**2))
        return cls(row(cmd), row(action), row(last_action), frame)


class HardwareReward:
    """The training reward scored on the robot: the env's own reward terms
    (:func:`riskloco.envs.mdp.terms.reward_terms` of a
    :class:`riskloco.envs.config.RewardsConfig`, their functions, weights and parameters) fed
    :class:`RobotSignals`, per control step, ``sum_k weight_k * term_k * dt``, clipped at
    >= 0 when the config says so (as in training).

    Every declared term is in one of two explicit lists, and a term in neither refuses the
    construction (a new env term must be placed):

    * :data:`SIGNALS`: scored, and the robot signal behind each;
    * :data:`LEFT_OUT`: not scored, and why (the difference from the training reward).
    """

    SIGNALS: dict[str, str] = {
        "track_lin_vel_xy": "the velocity source's v_b (xy) against the command",
        "track_ang_vel_z": "the IMU gyro (z) against the command's yaw rate",
        "ang_vel_xy_l2": "the IMU gyro (xy)",
        "flat_orientation_l2": "the projected gravity from the IMU quaternion (xy)",
        "action_rate_l2": "the policy's last two actions",
        "joint_torques_l2": "the motors' tau_est at the tick (training: the mean over the "
        "physics substeps of the simulated torque squared)",
    }
    """Terms scored on the robot -> the signal they read (in the order they are summed)."""

    LEFT_OUT: dict[str, str] = {
        "lin_vel_z_l2": "the on-board estimate's vertical velocity is not trusted",
        "joint_acc_l2": "50 Hz differences of joint velocity are noise",
        "feet_air_time": "touchdowns would need a calibrated foot-force threshold",
    }
    """Terms the robot cannot score -> why."""

    TERMS = tuple(SIGNALS)

    def __init__(self, dt: float, rewards: Any = None):
        from riskloco.envs.config import RewardsConfig
        from riskloco.envs.mdp.terms import reward_terms

        self.cfg = rewards or RewardsConfig()
        self.dt = float(dt)
        declared = {t.name: t for t in reward_terms(self.cfg)}
        unplaced = set(declared) - set(self.SIGNALS) - set(self.LEFT_OUT)
        unknown = (set(self.SIGNALS) | set(self.LEFT_OUT)) - set(declared)
        if unplaced or unknown:
            raise ValueError(
                f"HardwareReward's term lists do not match {type(self.cfg).__name__}: "
                f"declared but in neither SIGNALS nor LEFT_OUT: {sorted(unplaced)}; listed but "
                f"not declared: {sorted(unknown)}"
            )
        self.term = {k: declared[k] for k in self.TERMS}
        self.w = {k: t.weight for k, t in self.term.items()}

    def terms(
        self,
        cmd: np.ndarray,
        v_b: np.ndarray,
        gyro: np.ndarray,
        grav: np.ndarray,
        action: np.ndarray,
        last_action: np.ndarray,
        tau_est: np.ndarray,
    ) -> dict[str, float]:
        """Each scored term's unweighted value for one step (the signals as
        :meth:`RobotSignals.from_robot` takes them)."""
        env = RobotSignals.from_robot(cmd, v_b, gyro, grav, action, last_action, tau_est)
        return {k: float(t.func(env, **t.params)[0]) for k, t in self.term.items()}

    def __call__(self, **signals: np.ndarray) -> float:
        """The step's reward: the weighted sum of :meth:`terms` times ``dt``."""
        t = self.terms(**signals)
        r = sum(self.w[k] * v for k, v in t.items()) * self.dt
        return max(r, 0.0) if self.cfg.clip_negative_total else r
