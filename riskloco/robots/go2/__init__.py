"""The Unitree Go2: model file, joint order, home pose, limits and motor model.

Joint order (MuJoCo model order, used everywhere inside riskloco):
``FL, FR, RL, RR`` legs, each ``(hip, thigh, calf)``. Unitree's SDK order (FR, FL, RR, RL) is
mapped only at the robot boundary (``riskloco.deploy``).

The model (``go2.xml``, figures from Unitree's BSD-3 description, see ``NOTICE``) is the
"accurate" contact variant; :func:`load_spec` derives the "fast" variant from it with MjSpec
edits. Actuation is a PD law inside a DC-motor torque-speed envelope, evaluated by MuJoCo at
every physics step (see :class:`MotorConfig` and :func:`write_gains`); each world of a batch
can carry its own gains while all worlds share one model.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import mujoco
import numpy as np

from riskloco.domains import Checked, Each, Real, check_count

__all__ = [
    "JOINT_NAMES",
    "FOOT_NAMES",
    "DEFAULT_JOINT_POS",
    "INIT_BASE_HEIGHT",
    "TORQUE_LIMITS",
    "JOINT_RANGES",
    "VARIANTS",
    "FAST_ITERATIONS",
    "FOOT_FRICTION",
    "NUM_JOINTS",
    "NUM_CTRL",
    "MotorConfig",
    "model_path",
    "load_spec",
    "load_model",
    "motor_ctrl",
    "write_gains",
]

_DIR = Path(__file__).resolve().parent

LEGS = ("FL", "FR", "RL", "RR")
JOINT_NAMES: tuple[str, ...] = tuple(f"{leg}_{p}" for leg in LEGS for p in ("hip", "thigh", "calf"))
"""The 12 actuated joints in model order (MuJoCo joint names append ``_joint``)."""
FOOT_NAMES: tuple[str, ...] = LEGS
"""Foot geom names, in feet order (a site ``<name>_foot`` sits at each foot centre)."""
NUM_JOINTS = 12
NUM_CTRL = 24
"""ctrl layout: [q_target (12), back-EMF gain c = saturation / velocity_limit (12)]."""

DEFAULT_JOINT_POS = np.array(
    [0.1, 0.8, -1.5, -0.1, 0.8, -1.5, 0.1, 1.0, -1.5, -0.1, 1.0, -1.5], dtype=np.float64
)
"""Home pose (Isaac Lab velocity tasks): hip +0.1 left / -0.1 right, thigh 0.8 front / 1.0
rear, calf -1.5."""
INIT_BASE_HEIGHT = 0.4

TORQUE_LIMITS = np.array([23.7, 23.7, 45.43] * 4, dtype=np.float64)
"""The joints' rated torque per joint (N m, GO2-FACTS): the flat clamp when the motor model
is off (:attr:`MotorConfig.enabled` False)."""

JOINT_RANGES = np.array(
    [
        [-1.0472, 1.0472],
        [-1.5708, 3.4907],
        [-2.7227, -0.83776],
        [-1.0472, 1.0472],
        [-1.5708, 3.4907],
        [-2.7227, -0.83776],
        [-1.0472, 1.0472],
        [-0.5236, 4.5379],
        [-2.7227, -0.83776],
        [-1.0472, 1.0472],
        [-0.5236, 4.5379],
        [-2.7227, -0.83776],
    ],
    dtype=np.float64,
)
"""Joint position limits [12, 2] (rad)."""

VARIANTS = ("fast", "accurate")

FAST_ITERATIONS = 4
"""Solver iterations of the fast variant. Measured with the shipped PPO policy at friction 0.4
(``riskloco bench contacts``, docs/scenarios.md): 2 iterations slip and fall far more than the
accurate variant, 4 match it at about the same env step rate."""

FOOT_FRICTION = 0.8
"""Nominal foot-ground sliding friction. Isaac Lab's Go2 velocity task: robot material 0.8
static / 0.6 dynamic on a 1.0 / 1.0 ground, combined by multiplication (0.8 / 0.6). MuJoCo has
one Coulomb coefficient for sticking and sliding; the static value is taken, as the paper's
Friction scenario varies the static coefficient and maps onto the same number. The feet have
geom priority 1, so a foot-ground contact takes the feet's coefficient whatever the terrain's
(soft terrains carry priority 2 and their own, see riskloco.sim.scenes)."""

FOOT_PRIORITY = 1

# Robot collision filter: robot geoms contype=2/conaffinity=1, terrain contype=1/conaffinity=2.
ROBOT_CONTYPE, ROBOT_CONAFFINITY = 2, 1
TERRAIN_CONTYPE, TERRAIN_CONAFFINITY = 1, 2
OBSTACLE_BIT = 4
"""Extra contype bit of obstacles (grass cones): the fast variant's shin spheres collide with
them only (conaffinity OBSTACLE_BIT, contype 0), so flat-ground physics is unchanged."""

# fast variant: spheres along each shin (pos in the calf body, radius), colliding with
# obstacles only; the accurate variant's calf cylinders collide with everything
_SHIN_SPHERES = (((0.012, 0.0, -0.075), 0.016), ((0.018, 0.0, -0.14), 0.014))


#: a motor figure per (hip, thigh, calf): three positive numbers
_PER_JOINT = Each(Real(0.0, 1e4, lo_open=True), n=3)


@dataclass(frozen=True)
class MotorConfig(Checked):
    """The Go2 joint motor: a DC-motor torque-speed envelope around the PD law, like Isaac
    Lab's ``DCMotor`` actuator for the Go2, evaluated by MuJoCo at every physics step.

    With u = kp (q_target - q) - kd qdot and, per joint, saturation S, velocity limit v and
    effort limit E::

        tau = clip(u, S (-1 - qdot / v), S (1 - qdot / v)),  then clipped to [-E, E]

    (tau_max falls linearly from S at rest to 0 at qdot = v). Beyond |qdot| > v this model
    keeps the straight line (the motor brakes, as a voltage-saturated DC motor does) where
    Isaac Lab truncates the bound at 0; the two agree for |qdot| <= v.

    Defaults per (hip, thigh, calf): Isaac Lab's Go2 actuator has S = E = 23.5 N m and
    v = 30 rad/s for every joint. The Go2's calf joint is rated 45.43 N m (GO2-FACTS, against
    23.7 for hip and thigh): the same motor behind a 45.43 / 23.7 = 1.92x longer reduction.
    The calf therefore gets S = E = 45.43 N m and v = 30 * 23.7 / 45.43 = 15.65 rad/s (the same
    motor power); ``MotorConfig.isaac_lab()`` gives Isaac Lab's uniform 23.5 / 30 instead.

    enabled: False gives the old flat clamp at :data:`TORQUE_LIMITS` and no speed dependence.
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

    def per_joint(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(saturation[12], effort_limit[12], back-EMF gain c[12] = S / v), model order; with
        the motor off: (TORQUE_LIMITS, TORQUE_LIMITS, 0)."""
        if not self.enabled:
            return TORQUE_LIMITS.copy(), TORQUE_LIMITS.copy(), np.zeros(NUM_JOINTS)
        sat = np.tile(np.asarray(self.saturation, dtype=np.float64), 4)
        eff = np.tile(np.asarray(self.effort_limit, dtype=np.float64), 4)
        vel = np.tile(np.asarray(self.velocity_limit, dtype=np.float64), 4)
        return sat, eff, sat / vel


def model_path() -> Path:
    """Path of the Go2 MJCF (the accurate variant; ``load_spec("fast")`` derives the other)."""
    return _DIR / "go2.xml"


def _check_variant(variant: str) -> None:
    if variant not in VARIANTS:
        raise ValueError(f"unknown Go2 variant {variant!r}; allowed: {', '.join(VARIANTS)}")


def load_spec(
    variant: str = "fast",
    *,
    joint_damping: float = 0.1,
    joint_frictionloss: float = 0.2,
    joint_armature: float = 0.01,
    foot_condim: int = 3,
    foot_friction: float = FOOT_FRICTION,
    motor: MotorConfig | None = None,
    fast_iterations: int = FAST_ITERATIONS,
) -> mujoco.MjSpec:
    """The Go2 as an MjSpec in one contact variant (robot only, no ground).

    variant:
      ``"accurate"``: every collision primitive collides; elliptic cone, impratio 100,
      up to 100 iterations (feet condim 6, the rest condim 3).
      ``"fast"``: only spheres collide (feet, 4 trunk/head spheres, one per thigh and calf,
      and two per shin that touch obstacles only, see OBSTACLE_BIT);
      the primitives stay as visuals; pyramidal cone, ``fast_iterations`` Newton iterations
      (default :data:`FAST_ITERATIONS`; 1 is unstable: a standing robot jumps and 2 of 20
      random-action runs diverged), 5 line-search iterations;
      condim 1 on body spheres and ``foot_condim`` (3 by default, 6 allowed) on feet.
    joint_damping / joint_frictionloss / joint_armature: passive joint terms of the 12 leg
      joints (the description's damping of 2.0 makes legs sluggish on top of PD, hence 0.1).
    foot_friction: the feet's sliding friction (they have geom priority, see FOOT_FRICTION).
    motor: the motor model (default :class:`MotorConfig`()); sets the PD actuators'
      forcerange (+-saturation) and the joints' actuatorfrcrange (+-effort limit).
    """
    _check_variant(variant)
    if foot_condim not in (1, 3, 4, 6):
        raise ValueError(f"foot_condim must be one of 1, 3, 4, 6, got {foot_condim}")
    if not (math.isfinite(foot_friction) and foot_friction > 0):
        raise ValueError(f"foot_friction must be > 0, got {foot_friction}")
    check_count("fast_iterations", fast_iterations)
    motor = MotorConfig() if motor is None else motor
    spec = mujoco.MjSpec.from_file(str(model_path()))
    for j in spec.joints:
        if j.type == mujoco.mjtJoint.mjJNT_HINGE:
            j.damping = [joint_damping, 0.0, 0.0]
            j.frictionloss = joint_frictionloss
            j.armature = joint_armature
    sat, eff, _ = motor.per_joint()
    hinges = [j for j in spec.joints if j.type == mujoco.mjtJoint.mjJNT_HINGE]
    for k, j in enumerate(hinges):
        j.actfrclimited = mujoco.mjtLimited.mjLIMITED_TRUE
        j.actfrcrange = [-eff[k], eff[k]]
    pd = {a.name: a for a in spec.actuators if a.name.endswith("_pd")}
    for k, name in enumerate(JOINT_NAMES):
        pd[f"{name}_pd"].forcerange = [-sat[k], sat[k]]
    for g in spec.geoms:
        if g.name in FOOT_NAMES:
            g.priority = FOOT_PRIORITY
            g.friction = [foot_friction, *list(g.friction)[1:]]
    if variant == "fast":
        for g in spec.geoms:
            if g.name in FOOT_NAMES:
                g.condim = foot_condim
            elif g.classname.name == "fast_sphere":
                g.contype, g.conaffinity, g.condim = ROBOT_CONTYPE, ROBOT_CONAFFINITY, 1
            else:  # the description's primitives: visual only
                g.contype, g.conaffinity = 0, 0
        for leg in LEGS:
            calf = spec.body(f"{leg}_calf")
            for k, (pos, r) in enumerate(_SHIN_SPHERES):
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
        spec.option.iterations = fast_iterations
        spec.option.ls_iterations = 5
    return spec


def load_model(variant: str = "fast", **kwargs) -> mujoco.MjModel:
    """Compile :func:`load_spec` (robot only, no ground)."""
    return load_spec(variant, **kwargs).compile()


def motor_ctrl(q_target: np.ndarray, emf: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """ctrl[..., 24] = [q_target (12), back-EMF gain c (12)] (c from :meth:`MotorConfig.per_joint`).

    q_target[..., 12], emf[..., 12] broadcastable.
    """
    q_target = np.asarray(q_target)
    shape = np.broadcast_shapes(q_target.shape, np.shape(emf))
    if out is None:
        out = np.empty(shape[:-1] + (NUM_CTRL,), dtype=np.float64)
    out[..., 0:12] = q_target
    out[..., 12:24] = emf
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
