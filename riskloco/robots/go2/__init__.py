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

from pathlib import Path

import mujoco
import numpy as np

from riskloco.robots.spec import (
    FOOT_PRIORITY,
    OBSTACLE_BIT,
    ROBOT_CONAFFINITY,
    ROBOT_CONTYPE,
    TERRAIN_CONAFFINITY,
    TERRAIN_CONTYPE,
    VARIANTS,
    MotorConfig,
    RobotSpec,
    motor_ctrl,
    write_gains,
)

__all__ = [
    "SPEC",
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
    "FOOT_PRIORITY",
    "OBSTACLE_BIT",
    "ROBOT_CONTYPE",
    "ROBOT_CONAFFINITY",
    "TERRAIN_CONTYPE",
    "TERRAIN_CONAFFINITY",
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

# fast variant: spheres along each shin (pos in the calf body, radius), colliding with
# obstacles only; the accurate variant's calf cylinders collide with everything
_SHIN_SPHERES = (((0.012, 0.0, -0.075), 0.016), ((0.018, 0.0, -0.14), 0.014))


def model_path() -> Path:
    """Path of the Go2 MJCF (the accurate variant; ``load_spec("fast")`` derives the other)."""
    return _DIR / "go2.xml"


SPEC = RobotSpec(
    name="go2",
    mjcf=_DIR / "go2.xml",
    joint_names=JOINT_NAMES,
    foot_names=FOOT_NAMES,
    home_pose=tuple(float(x) for x in DEFAULT_JOINT_POS),
    joint_ranges=tuple((float(lo), float(hi)) for lo, hi in JOINT_RANGES),
    torque_limits=tuple(float(x) for x in TORQUE_LIMITS),
    spawn_height=INIT_BASE_HEIGHT,
    # leg geometry from GO2-FACTS (FL, FR, RL, RR): hip joints in the trunk, thigh joints in
    # the hips, calf joints below the thighs, the foot centre in the calf
    hip_pos=((0.1934, 0.0465, 0.0), (0.1934, -0.0465, 0.0), (-0.1934, 0.0465, 0.0), (-0.1934, -0.0465, 0.0)),
    thigh_y=(0.0955, -0.0955, 0.0955, -0.0955),
    calf_z=-0.213,
    foot_pos=(-0.002, 0.0, -0.213),
    motor=MotorConfig(),
    foot_friction=FOOT_FRICTION,
    fast_iterations=FAST_ITERATIONS,
    shin_spheres=_SHIN_SPHERES,
    facts=_DIR / "NOTICE",
)  # fmt: skip
"""The Go2 as the engine and the MDP see it (:class:`~riskloco.robots.spec.RobotSpec`)."""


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
    """The Go2 as an MjSpec in one contact variant (robot only, no ground):
    :meth:`RobotSpec.load_spec <riskloco.robots.spec.RobotSpec.load_spec>` of :data:`SPEC`.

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
    return SPEC.load_spec(
        variant,
        joint_damping=joint_damping,
        joint_frictionloss=joint_frictionloss,
        joint_armature=joint_armature,
        foot_condim=foot_condim,
        foot_friction=foot_friction,
        motor=motor,
        fast_iterations=fast_iterations,
    )


def load_model(variant: str = "fast", **kwargs) -> mujoco.MjModel:
    """Compile :func:`load_spec` (robot only, no ground)."""
    return load_spec(variant, **kwargs).compile()
