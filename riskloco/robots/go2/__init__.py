"""The Unitree Go2: model file, joint order, home pose and limits.

Joint order (MuJoCo model order, used everywhere inside riskloco):
``FL, FR, RL, RR`` legs, each ``(hip, thigh, calf)``. Unitree's SDK order (FR, FL, RR, RL) is
mapped only at the robot boundary (``riskloco.deploy``).

The model (``go2.xml``, figures from Unitree's BSD-3 description, see ``NOTICE``) is the
"accurate" contact variant; :func:`load_spec` derives the "fast" variant from it with MjSpec
edits. Actuation is a PD law evaluated by MuJoCo at every physics step with the gains in
``ctrl`` (see :func:`pd_ctrl`), so each world of a batch can carry its own gains while all
worlds share one model.
"""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np

__all__ = [
    "JOINT_NAMES",
    "FOOT_NAMES",
    "DEFAULT_JOINT_POS",
    "INIT_BASE_HEIGHT",
    "TORQUE_LIMITS",
    "JOINT_RANGES",
    "VARIANTS",
    "NUM_JOINTS",
    "NUM_CTRL",
    "model_path",
    "load_spec",
    "load_model",
    "pd_ctrl",
]

_DIR = Path(__file__).resolve().parent

LEGS = ("FL", "FR", "RL", "RR")
JOINT_NAMES: tuple[str, ...] = tuple(f"{leg}_{p}" for leg in LEGS for p in ("hip", "thigh", "calf"))
"""The 12 actuated joints in model order (MuJoCo joint names append ``_joint``)."""
FOOT_NAMES: tuple[str, ...] = LEGS
"""Foot geom names, in feet order (a site ``<name>_foot`` sits at each foot centre)."""
NUM_JOINTS = 12
NUM_CTRL = 36
"""ctrl layout: [kp*q_target (12), kp (12), kd (12)]."""

DEFAULT_JOINT_POS = np.array(
    [0.1, 0.8, -1.5, -0.1, 0.8, -1.5, 0.1, 1.0, -1.5, -0.1, 1.0, -1.5], dtype=np.float64
)
"""Home pose (Isaac Lab velocity tasks): hip +0.1 left / -0.1 right, thigh 0.8 front / 1.0
rear, calf -1.5."""
INIT_BASE_HEIGHT = 0.4

TORQUE_LIMITS = np.array([23.7, 23.7, 45.43] * 4, dtype=np.float64)
"""Symmetric torque limit per joint (N m), applied by MuJoCo via ``actuatorfrcrange``."""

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

# Robot collision filter: robot geoms contype=2/conaffinity=1, terrain contype=1/conaffinity=2.
ROBOT_CONTYPE, ROBOT_CONAFFINITY = 2, 1
TERRAIN_CONTYPE, TERRAIN_CONAFFINITY = 1, 2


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
) -> mujoco.MjSpec:
    """The Go2 as an MjSpec in one contact variant (robot only, no ground).

    variant:
      ``"accurate"``: every collision primitive collides; elliptic cone, impratio 100,
      up to 100 iterations (feet condim 6, the rest condim 3).
      ``"fast"``: only spheres collide (feet, 4 trunk/head spheres, one per thigh and calf);
      the primitives stay as visuals; pyramidal cone, 2 Newton iterations (1 is unstable
      here, see below), 5 line-search iterations;
      condim 1 on body spheres and ``foot_condim`` (3 by default, 6 allowed) on feet.
    joint_damping / joint_frictionloss / joint_armature: passive joint terms of the 12 leg
      joints (the description's damping of 2.0 makes legs sluggish on top of PD, hence 0.1).
    """
    _check_variant(variant)
    if foot_condim not in (1, 3, 4, 6):
        raise ValueError(f"foot_condim must be one of 1, 3, 4, 6, got {foot_condim}")
    spec = mujoco.MjSpec.from_file(str(model_path()))
    for j in spec.joints:
        if j.type == mujoco.mjtJoint.mjJNT_HINGE:
            j.damping = [joint_damping, 0.0, 0.0]
            j.frictionloss = joint_frictionloss
            j.armature = joint_armature
    if variant == "fast":
        for g in spec.geoms:
            if g.name in FOOT_NAMES:
                g.condim = foot_condim
            elif g.classname.name == "fast_sphere":
                g.contype, g.conaffinity, g.condim = ROBOT_CONTYPE, ROBOT_CONAFFINITY, 1
            else:  # the description's primitives: visual only
                g.contype, g.conaffinity = 0, 0
        spec.option.cone = mujoco.mjtCone.mjCONE_PYRAMIDAL
        spec.option.impratio = 1.0
        # 2 Newton iterations, not 1: measured on this model, 1 iteration lets a standing
        # robot jump to 0.56 m within 5 s and diverges (NaN qacc) in 2 of 20 random-action
        # runs of 10 s; 2 iterations fixed both for about 18% of the step rate.
        spec.option.iterations = 2
        spec.option.ls_iterations = 5
    return spec


def load_model(variant: str = "fast", **kwargs) -> mujoco.MjModel:
    """Compile :func:`load_spec` (robot only, no ground)."""
    return load_spec(variant, **kwargs).compile()


def pd_ctrl(
    q_target: np.ndarray, kp: np.ndarray, kd: np.ndarray, out: np.ndarray | None = None
) -> np.ndarray:
    """ctrl[..., 36] for the PD actuators: [kp*q_target, kp, kd].

    q_target, kp, kd: [..., 12] (broadcastable). MuJoCo then applies, at every physics step,
    tau = clip(kp (q_target - q) - kd qdot, -TORQUE_LIMITS, TORQUE_LIMITS).
    """
    q_target = np.asarray(q_target)
    shape = np.broadcast_shapes(q_target.shape, np.shape(kp), np.shape(kd))
    if out is None:
        out = np.empty(shape[:-1] + (NUM_CTRL,), dtype=np.float64)
    np.multiply(kp, q_target, out=out[..., 0:12])
    out[..., 12:24] = kp
    out[..., 24:36] = kd
    return out
