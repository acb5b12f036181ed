"""The Unitree Go1: model file, joint order, home pose, limits and motor model, as a
:class:`~riskloco.robots.spec.RobotSpec` (:data:`SPEC`).

Every figure comes from Unitree's published description of the Go1 (BSD-3, see ``NOTICE``);
``FACTS.md`` lists them with their sources. The joint order, the home pose, the PD gains and
the MDP are the Go2's (the two robots share the leg layout and the 0.213 m thigh and calf),
so the Go1 trains on the same velocity task (``riskloco/Go1Velocity-v0``).
"""

from __future__ import annotations

from pathlib import Path

from riskloco.robots.spec import MotorConfig, RobotSpec

__all__ = ["SPEC", "MOTOR"]

_DIR = Path(__file__).resolve().parent
_LEGS = ("FL", "FR", "RL", "RR")

#: hip (+-0.863), thigh (-0.686, 4.501), calf (-2.818, -0.888) rad, every leg (FACTS.md)
_RANGES = ((-0.863, 0.863), (-0.686, 4.501), (-2.818, -0.888))

MOTOR = MotorConfig(
    saturation=(23.7, 23.7, 35.55),
    effort_limit=(23.7, 23.7, 35.55),
    velocity_limit=(30.1, 30.1, 20.06),
)
"""The Go1's joint motors (FACTS.md): 23.7 N m and 30.1 rad/s at hip and thigh; the calf's
1.5x reduction gives 35.55 N m and 20.06 rad/s."""

SPEC = RobotSpec(
    name="go1",
    mjcf=_DIR / "go1.xml",
    joint_names=tuple(f"{leg}_{p}" for leg in _LEGS for p in ("hip", "thigh", "calf")),
    foot_names=_LEGS,
    # Isaac Lab's Go1 standing pose (FACTS.md [L]): hip +-0.1, thigh 0.8 / 1.0, calf -1.5
    home_pose=(0.1, 0.8, -1.5, -0.1, 0.8, -1.5, 0.1, 1.0, -1.5, -0.1, 1.0, -1.5),
    joint_ranges=_RANGES * 4,
    torque_limits=(23.7, 23.7, 35.55) * 4,
    spawn_height=0.4,
    hip_pos=((0.1881, 0.04675, 0.0), (0.1881, -0.04675, 0.0), (-0.1881, 0.04675, 0.0), (-0.1881, -0.04675, 0.0)),
    thigh_y=(0.08, -0.08, 0.08, -0.08),
    calf_z=-0.213,
    foot_pos=(0.0, 0.0, -0.213),
    motor=MOTOR,
    foot_friction=0.8,
    fast_iterations=4,
    shin_spheres=(((0.0, 0.0, -0.075), 0.012), ((0.0, 0.0, -0.14), 0.012)),
    spawn_probe=((0.19, 0.13), (0.19, -0.13), (-0.19, 0.13), (-0.19, -0.13), (0.25, 0.0)),
    facts=_DIR / "FACTS.md",
)  # fmt: skip
"""The Go1 as the engine and the MDP see it."""
