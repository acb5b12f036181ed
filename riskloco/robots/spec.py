"""A robot is a spec: what the engine and the MDP need to know about one quadruped.

:class:`RobotSpec` names the model file (MJCF), the joint and foot names, the trunk body,
the home pose, the joint and torque limits, the spawn height, the motor model
(:class:`MotorConfig`) and the leg geometry the simulator's forward kinematics uses. A
robot folder (``riskloco/robots/<name>/``) holds its MJCF, a facts file with the sources
of its figures and a module that builds its ``SPEC``; :func:`riskloco.robots.get_robot`
finds it by name. Nothing outside the folder imports the robot's constants: the engine
(:class:`riskloco.sim.BatchSim`) is handed the spec, the env reads it from its sim.

The MJCF follows one convention, which :meth:`RobotSpec.load_spec` relies on:

* 12 hinge joints ``<joint>_joint`` in the spec's joint order (legs ``FL, FR, RL, RR``,
  each ``hip, thigh, calf``), after one free joint of the trunk body;
* 24 actuators: ``<joint>_pd`` (a PD law on ``ctrl[0:12]``, gains in gainprm/biasprm) and
  ``<joint>_emf`` (back-EMF, ``-qdot ctrl[12:24]``), see :func:`motor_ctrl`;
* a foot sphere geom named after each foot in ``<leg>_calf`` and a site ``<foot>_foot``;
* sensors ``<foot>_contact``, ``base_contact`` and ``<joint>_torque``;
* a default class ``fast_sphere`` for the spheres the "fast" contact variant collides with.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated

import mujoco
import numpy as np

from riskloco.domains import Checked, Each, Real, check_count

__all__ = [
    "VARIANTS",
    "MotorConfig",
    "RobotSpec",
    "motor_ctrl",
    "write_gains",
    "ROBOT_CONTYPE",
    "ROBOT_CONAFFINITY",
    "TERRAIN_CONTYPE",
    "TERRAIN_CONAFFINITY",
    "OBSTACLE_BIT",
    "FOOT_PRIORITY",
]

VARIANTS = ("fast", "accurate")
"""The contact variants every robot has (see :meth:`RobotSpec.load_spec`)."""

# Collision filter of every robot: robot geoms contype=2/conaffinity=1, terrain
# contype=1/conaffinity=2 (the robot collides with the terrain, never with itself).
ROBOT_CONTYPE, ROBOT_CONAFFINITY = 2, 1
TERRAIN_CONTYPE, TERRAIN_CONAFFINITY = 1, 2
OBSTACLE_BIT = 4
"""Extra contype bit of obstacles (grass cones): the fast variant's shin spheres collide with
them only (conaffinity OBSTACLE_BIT, contype 0), so flat-ground physics is unchanged."""

FOOT_PRIORITY = 1
"""Geom priority of the feet: a foot-ground contact takes the feet's friction."""

#: a motor figure per (hip, thigh, calf): three positive numbers
_PER_JOINT = Each(Real(0.0, 1e4, lo_open=True), n=3)


@dataclass(frozen=True)
class MotorConfig(Checked):
    """A joint motor: a DC-motor torque-speed envelope around the PD law, like Isaac Lab's
    ``DCMotor`` actuator, evaluated by MuJoCo at every physics step.

    With u = kp (q_target - q) - kd qdot and, per joint, saturation S, velocity limit v and
    effort limit E::

        tau = clip(u, S (-1 - qdot / v), S (1 - qdot / v)),  then clipped to [-E, E]

    (tau_max falls linearly from S at rest to 0 at qdot = v). Beyond |qdot| > v this model
    keeps the straight line (the motor brakes, as a voltage-saturated DC motor does) where
    Isaac Lab truncates the bound at 0; the two agree for |qdot| <= v.

    The defaults are the Go2's (every robot's spec carries its own, ``RobotSpec.motor``).
    Isaac Lab's Go2 actuator has S = E = 23.5 N m and v = 30 rad/s for every joint. The
    Go2's calf joint is rated 45.43 N m (GO2-FACTS, against 23.7 for hip and thigh): the
    same motor behind a 45.43 / 23.7 = 1.92x longer reduction. The calf therefore gets
    S = E = 45.43 N m and v = 30 * 23.7 / 45.43 = 15.65 rad/s (the same motor power);
    ``MotorConfig.isaac_lab()`` gives Isaac Lab's uniform 23.5 / 30 instead.

    enabled: False gives a flat clamp at the robot's torque limits and no speed dependence.
    saturation: S per (hip, thigh, calf), N m.
    effort_limit: E per (hip, thigh, calf), N m.
    velocity_limit: v per (hip, thigh, calf), rad/s.
    """

    enabled: bool = True
    """the torque-speed model (False: a flat clamp at the torque limits)."""
    saturation: Annotated[tuple[float, float, float], _PER_JOINT] = (23.5, 23.5, 45.43)
    """S per (hip, thigh, calf): torque bound at rest (N m)."""
    effort_limit: Annotated[tuple[float, float, float], _PER_JOINT] = (23.5, 23.5, 45.43)
    """E per (hip, thigh, calf): absolute torque limit (N m)."""
    velocity_limit: Annotated[tuple[float, float, float], _PER_JOINT] = (
        30.0,
        30.0,
        30.0 * 23.7 / 45.43,
    )
    """v per (hip, thigh, calf): speed at which the torque bound reaches 0 (rad/s)."""

    @staticmethod
    def isaac_lab() -> MotorConfig:
        """Isaac Lab's Go2 actuator: 23.5 N m and 30 rad/s on every joint."""
        return MotorConfig(
            saturation=(23.5,) * 3, effort_limit=(23.5,) * 3, velocity_limit=(30.0,) * 3
        )

    def per_joint(
        self, torque_limits: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(saturation[12], effort_limit[12], back-EMF gain c[12] = S / v), model order; with
        the motor off: (torque_limits, torque_limits, 0), ``torque_limits[12]`` the robot's
        rated torques (:attr:`RobotSpec.torque_limits`; None: the effort limits)."""
        if not self.enabled:
            if torque_limits is None:
                torque_limits = np.tile(np.asarray(self.effort_limit, dtype=np.float64), 4)
            lim = np.asarray(torque_limits, dtype=np.float64)
            return lim.copy(), lim.copy(), np.zeros(lim.shape[-1])
        sat = np.tile(np.asarray(self.saturation, dtype=np.float64), 4)
        eff = np.tile(np.asarray(self.effort_limit, dtype=np.float64), 4)
        vel = np.tile(np.asarray(self.velocity_limit, dtype=np.float64), 4)
        return sat, eff, sat / vel


@dataclass(frozen=True)
class RobotSpec:
    """One 12-joint quadruped (see the module docstring for the MJCF convention).

    Sizes: ``home_pose[12]``, ``joint_ranges[12][2]``, ``torque_limits[12]`` in joint
    order; ``hip_pos[4][3]`` (hip joint in the trunk frame), ``thigh_y[4]`` (thigh joint in
    the hip frame, y), ``calf_z`` (calf joint below the thigh joint), ``foot_pos[3]`` (foot
    centre in the calf frame), in foot order.
    """

    name: str
    """short name, that of its folder (``go2``)."""
    mjcf: Path
    """the model file: the "accurate" contact variant (``load_spec("fast")`` derives the other)."""
    joint_names: tuple[str, ...]
    """the 12 actuated joints in model order (MuJoCo joint names append ``_joint``)."""
    foot_names: tuple[str, ...]
    """foot geom names, in feet order (a site ``<name>_foot`` sits at each foot centre)."""
    home_pose: tuple[float, ...]
    """the nominal standing joint pose (rad)."""
    joint_ranges: tuple[tuple[float, float], ...]
    """joint position limits (rad)."""
    torque_limits: tuple[float, ...]
    """the joints' rated torque (N m): the flat clamp when the motor model is off."""
    spawn_height: float
    """base height of a level robot in the home pose on flat ground (m)."""
    hip_pos: tuple[tuple[float, float, float], ...]
    thigh_y: tuple[float, ...]
    calf_z: float
    foot_pos: tuple[float, float, float]
    motor: MotorConfig = field(default_factory=MotorConfig)
    """the robot's motor model (SimConfig.motor of its task by default)."""
    foot_friction: float = 0.8
    """nominal foot-ground sliding friction (the feet have geom priority)."""
    fast_iterations: int = 4
    """solver iterations of the fast contact variant."""
    shin_spheres: tuple[tuple[tuple[float, float, float], float], ...] = ()
    """fast variant: (pos in the calf body, radius) of spheres along each shin that collide
    with obstacles only."""
    trunk_body: str = "base"
    """the body of the free joint (its mass is what the mass worlds change)."""
    spawn_probe: tuple[tuple[float, float], ...] = (
        (0.2, 0.14),
        (0.2, -0.14),
        (-0.2, 0.14),
        (-0.2, -0.14),
        (0.29, 0.0),
    )
    """xy offsets (m, trunk frame at zero yaw) under the feet and head where the spawn height
    is raised to clear rising ground."""
    facts: Path | None = None
    """the facts file with the sources of the figures."""

    def __post_init__(self) -> None:
        n = len(self.joint_names)
        if n != 12 or len(self.foot_names) != 4:
            raise ValueError(
                f"robot {self.name!r}: the MDP drives 12-joint quadrupeds (4 legs x hip, thigh, "
                f"calf); got {n} joints and {len(self.foot_names)} feet"
            )
        for what, value, shape in (
            ("home_pose", self.home_pose, (12,)),
            ("joint_ranges", self.joint_ranges, (12, 2)),
            ("torque_limits", self.torque_limits, (12,)),
            ("hip_pos", self.hip_pos, (4, 3)),
            ("thigh_y", self.thigh_y, (4,)),
            ("foot_pos", self.foot_pos, (3,)),
        ):
            if np.shape(value) != shape:
                raise ValueError(f"robot {self.name!r}: {what} must have shape {shape}")
        lo, hi = np.asarray(self.joint_ranges).T
        q = np.asarray(self.home_pose)
        if not np.all((lo <= q) & (q <= hi)):
            raise ValueError(f"robot {self.name!r}: the home pose lies outside the joint ranges")

    # -- sizes and arrays ---------------------------------------------------------------------
    @property
    def num_joints(self) -> int:
        return len(self.joint_names)

    @property
    def nq(self) -> int:
        """qpos size: the free joint (7) and the hinges."""
        return 7 + self.num_joints

    @property
    def nv(self) -> int:
        return 6 + self.num_joints

    @property
    def nu(self) -> int:
        """ctrl size: [q_target (12), back-EMF gain (12)]."""
        return 2 * self.num_joints

    @property
    def legs(self) -> tuple[str, ...]:
        return tuple(dict.fromkeys(j.split("_")[0] for j in self.joint_names))

    @property
    def default_joint_pos(self) -> np.ndarray:
        """[12] float64 copy of the home pose."""
        return np.asarray(self.home_pose, dtype=np.float64)

    @property
    def joint_range_array(self) -> np.ndarray:
        """[12, 2] float64."""
        return np.asarray(self.joint_ranges, dtype=np.float64)

    @property
    def torque_limit_array(self) -> np.ndarray:
        """[12] float64."""
        return np.asarray(self.torque_limits, dtype=np.float64)

    # -- the model ------------------------------------------------------------------------------
    def load_spec(
        self,
        variant: str = "fast",
        *,
        joint_damping: float = 0.1,
        joint_frictionloss: float = 0.2,
        joint_armature: float = 0.01,
        foot_condim: int = 3,
        foot_friction: float | None = None,
        motor: MotorConfig | None = None,
        fast_iterations: int | None = None,
    ) -> mujoco.MjSpec:
        """The robot as an MjSpec in one contact variant (robot only, no ground).

        variant:
          ``"accurate"``: every collision primitive collides, as the MJCF gives it.
          ``"fast"``: only spheres collide (feet, the ``fast_sphere`` geoms, and the
          :attr:`shin_spheres`, which touch obstacles only, see OBSTACLE_BIT); the primitives
          stay as visuals; pyramidal cone, ``fast_iterations`` Newton iterations (default
          :attr:`fast_iterations`), 5 line-search iterations; condim 1 on body spheres and
          ``foot_condim`` (3 by default, 6 allowed) on feet.
        joint_damping / joint_frictionloss / joint_armature: passive terms of the 12 leg joints.
        foot_friction: the feet's sliding friction (default :attr:`foot_friction`).
        motor: the motor model (default :attr:`motor`); sets the PD actuators' forcerange
          (+-saturation) and the joints' actuatorfrcrange (+-effort limit).
        """
        if variant not in VARIANTS:
            raise ValueError(
                f"unknown {self.name} variant {variant!r}; allowed: {', '.join(VARIANTS)}"
            )
        if foot_condim not in (1, 3, 4, 6):
            raise ValueError(f"foot_condim must be one of 1, 3, 4, 6, got {foot_condim}")
        foot_friction = self.foot_friction if foot_friction is None else foot_friction
        if not (math.isfinite(foot_friction) and foot_friction > 0):
            raise ValueError(f"foot_friction must be > 0, got {foot_friction}")
        fast_iterations = self.fast_iterations if fast_iterations is None else fast_iterations
        check_count("fast_iterations", fast_iterations)
        motor = self.motor if motor is None else motor
        spec = mujoco.MjSpec.from_file(str(self.mjcf))
        hinges = [j for j in spec.joints if j.type == mujoco.mjtJoint.mjJNT_HINGE]
        for j in hinges:
            j.damping = [joint_damping, 0.0, 0.0]
            j.frictionloss = joint_frictionloss
            j.armature = joint_armature
        sat, eff, _ = motor.per_joint(self.torque_limit_array)
        for k, j in enumerate(hinges):
            j.actfrclimited = mujoco.mjtLimited.mjLIMITED_TRUE
            j.actfrcrange = [-eff[k], eff[k]]
        pd = {a.name: a for a in spec.actuators if a.name.endswith("_pd")}
        for k, name in enumerate(self.joint_names):
            pd[f"{name}_pd"].forcerange = [-sat[k], sat[k]]
        for g in spec.geoms:
            if g.name in self.foot_names:
                g.priority = FOOT_PRIORITY
                g.friction = [foot_friction, *list(g.friction)[1:]]
        if variant == "fast":
            self._fast_contacts(spec, foot_condim, fast_iterations)
        return spec

    def _fast_contacts(self, spec: mujoco.MjSpec, foot_condim: int, iterations: int) -> None:
        """The fast variant's MjSpec edits (see :meth:`load_spec`), in place."""
        for g in spec.geoms:
            if g.name in self.foot_names:
                g.condim = foot_condim
            elif g.classname.name == "fast_sphere":
                g.contype, g.conaffinity, g.condim = ROBOT_CONTYPE, ROBOT_CONAFFINITY, 1
            else:  # the description's primitives: visual only
                g.contype, g.conaffinity = 0, 0
        for leg in self.legs:
            calf = spec.body(f"{leg}_calf")
            for k, (pos, r) in enumerate(self.shin_spheres):
                calf.add_geom(
                    name=f"{leg}_shin{k}",
                    type=mujoco.mjtGeom.mjGEOM_SPHERE,
                    size=[r, 0, 0],
                    pos=list(pos),
                    contype=0,
                    conaffinity=OBSTACLE_BIT,
                    condim=1,
                    group=3,
                    rgba=[0.9, 0.5, 0.1, 0.4],
                )
        spec.option.cone = mujoco.mjtCone.mjCONE_PYRAMIDAL
        spec.option.impratio = 1.0
        spec.option.iterations = iterations
        spec.option.ls_iterations = 5

    def load_model(self, variant: str = "fast", **kwargs) -> mujoco.MjModel:
        """Compile :meth:`load_spec` (robot only, no ground)."""
        return self.load_spec(variant, **kwargs).compile()


def motor_ctrl(q_target: np.ndarray, emf: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """ctrl[..., 24] = [q_target (12), back-EMF gain c (12)] (c from :meth:`MotorConfig.per_joint`).

    q_target[..., 12], emf[..., 12] broadcastable.
    """
    q_target = np.asarray(q_target)
    shape = np.broadcast_shapes(q_target.shape, np.shape(emf))
    n = shape[-1]
    if out is None:
        out = np.empty(shape[:-1] + (2 * n,), dtype=np.float64)
    out[..., 0:n] = q_target
    out[..., n : 2 * n] = emf
    return out


def write_gains(
    gainprm: np.ndarray, biasprm: np.ndarray, kp: np.ndarray, kd: np.ndarray, emf: np.ndarray
) -> None:
    """Write PD gains into actuator parameter arrays, in place.

    gainprm, biasprm: ``model.actuator_gainprm`` / ``actuator_biasprm`` ([nu, 10]) or a batch's
    per-world copies ([N, nu, 10]); kp, kd, emf: [..., 12] broadcastable to their leading
    shape. The PD actuator k then applies kp ctrl - kp q - (kd - c) qdot, and the back-EMF
    actuator -c qdot (c carried in ctrl), so that the unclamped sum is kp (q* - q) - kd qdot.
    """
    kp = np.asarray(kp, dtype=np.float64)
    kd = np.asarray(kd, dtype=np.float64)
    emf = np.asarray(emf, dtype=np.float64)
    gainprm[..., 0:12, 0] = kp
    biasprm[..., 0:12, 0] = 0.0
    biasprm[..., 0:12, 1] = -kp
    biasprm[..., 0:12, 2] = -(kd - emf)
