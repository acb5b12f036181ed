"""Event terms of the velocity-tracking task: ``func(env, ids, **params) -> None``, with a
mode (startup / reset / interval, see :mod:`riskloco.envs.mdp.terms`), declared once in
:func:`terms`. Each writes what it draws to the simulator (MuJoCo state or per-world model
fields) and keeps a copy on the env for inspection (``env.friction``, ``env.kp``, ...).

All draws use the env's generator ``env.gen``, in a fixed order, so a seed fixes them.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import torch

from riskloco.envs.mdp.terms import EventTerm

if TYPE_CHECKING:
    from riskloco.envs.config import VelocityEnvConfig
    from riskloco.envs.velocity import VelocityEnv


def _uniform(env: VelocityEnv, n: int, rng: tuple[float, float], *shape: int) -> torch.Tensor:
    lo, hi = rng
    return lo + (hi - lo) * torch.rand(n, *shape, generator=env.gen, device=env.device)


# ------------------------------------------------------------------------------ startup


def randomize_friction(env: VelocityEnv, ids: torch.Tensor, mu_range) -> None:
    """Sliding friction of every geom of each world, U(mu_range) (the Friction scenario)."""
    env.friction = _uniform(env, ids.numel(), mu_range)
    env.sim.set_friction(env.friction)


def randomize_foot_friction(env: VelocityEnv, ids: torch.Tensor, mu_range) -> None:
    """The feet's sliding friction of each world, U(mu_range)."""
    env.foot_friction = _uniform(env, ids.numel(), mu_range)
    env.sim.set_foot_friction(env.foot_friction)


def randomize_joint_damping(env: VelocityEnv, ids: torch.Tensor, damping_range) -> None:
    """Passive damping of the 12 leg joints of each world, U(damping_range), one per world."""
    n = ids.numel()
    env.joint_damping = _uniform(env, n, damping_range)
    env.sim.set_joint_damping(env.joint_damping[:, None].expand(n, 12))


def add_trunk_mass(env: VelocityEnv, ids: torch.Tensor, mass_range) -> None:
    """Add U(mass_range) kg to each world's trunk."""
    env.trunk_mass_add = _uniform(env, ids.numel(), mass_range)
    base = float(env.sim.model.body("base").mass[0])
    env.sim.set_trunk_mass(base + env.trunk_mass_add)


def scale_motor_strength(env: VelocityEnv, ids: torch.Tensor, scale_range) -> None:
    """Scale each world's motors (saturation, effort limit, back-EMF) by U(scale_range)."""
    env.motor_strength = _uniform(env, ids.numel(), scale_range)
    env.sim.set_motor_strength(env.motor_strength)


# ------------------------------------------------------------------------------ reset


def reset_robot_state(
    env: VelocityEnv,
    ids: torch.Tensor,
    xy_range: float,
    yaw_range: tuple[float, float],
    joint_pos_noise: float,
    base_lin_vel_range: float,
    base_ang_vel_range: float,
) -> None:
    """New initial state: base xy U(+-xy_range), yaw U(yaw_range), level, at the spawn
    height; joints at home + U(+-joint_pos_noise) inside their limits; base xy velocity
    U(+-base_lin_vel_range), angular velocity U(+-base_ang_vel_range); joints at rest."""
    n, g, dev = ids.numel(), env.gen, env.device
    qpos = torch.zeros(n, 19, device=dev)
    qvel = torch.zeros(n, 18, device=dev)
    xy = (torch.rand(n, 2, generator=g, device=dev) * 2 - 1) * xy_range
    qpos[:, :2] = xy
    yaw = yaw_range[0] + (yaw_range[1] - yaw_range[0]) * torch.rand(n, generator=g, device=dev)
    qpos[:, 2] = env.robot.spawn_height if env.flat_ground else env.sim.spawn_height(xy)
    qpos[:, 3] = torch.cos(yaw / 2)
    qpos[:, 6] = torch.sin(yaw / 2)
    jnoise = (torch.rand(n, 12, generator=g, device=dev) * 2 - 1) * joint_pos_noise
    lo, hi = env.joint_ranges[:, 0], env.joint_ranges[:, 1]
    qpos[:, 7:] = torch.maximum(torch.minimum(env.default_joint_pos + jnoise, hi), lo)
    qvel[:, :2] = (torch.rand(n, 2, generator=g, device=dev) * 2 - 1) * base_lin_vel_range
    qvel[:, 3:6] = (torch.rand(n, 3, generator=g, device=dev) * 2 - 1) * base_ang_vel_range
    env.sim.reset_worlds(ids, qpos, qvel)


def randomize_pd_gains(
    env: VelocityEnv, ids: torch.Tensor, kp_range: tuple[float, float], kd_range
) -> None:
    """Per-world PD gains, one kp ~ U(kp_range) and one kd ~ U(kd_range) for all 12 joints
    (domain randomisation; the Gain scenario widens kp_range)."""
    n = ids.numel()
    env.kp[ids] = _uniform(env, n, kp_range, 1).expand(n, 12)
    env.kd[ids] = _uniform(env, n, kd_range, 1).expand(n, 12)
    env.sim.set_pd_gains(env.kp[ids], env.kd[ids], ids=ids)


# ------------------------------------------------------------------------------ interval


def push_by_setting_velocity(env: VelocityEnv, ids: torch.Tensor, velocity: float) -> None:
    """Add a random xy base velocity U(+-velocity) per axis to MuJoCo's qvel (the Push
    scenario)."""
    n = ids.numel()
    dv = torch.zeros(n, 3, device=env.device)
    dv[:, :2] = (torch.rand(n, 2, generator=env.gen, device=env.device) * 2 - 1) * velocity
    env.sim.add_base_velocity(ids, dv)
    env.push_count += n


def terms(cfg: VelocityEnvConfig) -> list[EventTerm]:
    """The task's events: the training's reset randomisation, and the perturbations and
    model mismatch a scenario switches on (a ``None`` range or a zero interval: no term)."""
    p, r = cfg.perturbations, cfg.randomization
    out: list[EventTerm] = []
    for func, rng, name in (
        (randomize_friction, p.friction_range, "mu_range"),
        (randomize_foot_friction, p.foot_friction_range, "mu_range"),
        (randomize_joint_damping, p.joint_damping_range, "damping_range"),
        (add_trunk_mass, p.trunk_mass_add_range, "mass_range"),
        (scale_motor_strength, p.motor_strength_range, "scale_range"),
    ):
        if rng is not None:
            out.append(EventTerm(func, "startup", {name: tuple(rng)}))
    out.append(
        EventTerm(
            reset_robot_state,
            "reset",
            {
                "xy_range": r.xy_range,
                "yaw_range": tuple(r.yaw_range),
                "joint_pos_noise": r.joint_pos_noise,
                "base_lin_vel_range": r.base_lin_vel_range,
                "base_ang_vel_range": r.base_ang_vel_range,
            },
        )
    )
    out.append(
        EventTerm(
            randomize_pd_gains,
            "reset",
            {
                "kp_range": tuple(p.kp_range or r.kp_range),
                "kd_range": tuple(p.kd_range or r.kd_range),
            },
        )
    )
    if p.push_interval_s > 0:
        out.append(
            EventTerm(
                push_by_setting_velocity,
                "interval",
                {"velocity": p.push_velocity},
                interval_s=p.push_interval_s,
                first_s=tuple(p.push_first_s),
                interval_max_s=p.push_interval_max_s,
            )
        )
    return out
