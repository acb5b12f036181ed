"""Devices and device-side kinematics shared by the engines, the env and the learner.

:func:`resolve_device` turns ``cpu`` / ``cuda`` / ``cuda:N`` into a torch.device checked against
the machine, naming the flag it came from when it cannot be used. The torch kinematics are the
only ones: every engine's SimFrame (``riskloco.sim.batch.frame_from_state``) and the NumPy
helpers of ``riskloco.sim.batch`` (float64, for the deploy side and tests) compute with them.
"""

from __future__ import annotations

from typing import Any

import torch

__all__ = ["resolve_device", "quat_rotate_t", "quat_rotate_inverse_t", "foot_positions_t"]


def resolve_device(device: str, flag: str = "--env.sim.device") -> torch.device:
    """``cpu``, ``cuda`` or ``cuda:N`` as a torch.device, checked against the machine.

    Raises ValueError naming ``flag`` when the text is not a device or names a CUDA device
    this machine lacks.
    """
    text = str(device).strip().lower()
    try:
        dev = torch.device(text)
    except (RuntimeError, ValueError):
        raise ValueError(f"{flag} must be cpu, cuda or cuda:N, got {device!r}") from None
    if dev.type == "cpu":
        if dev.index not in (None, 0):
            raise ValueError(f"{flag} must be cpu, cuda or cuda:N, got {device!r}")
        return torch.device("cpu")
    if dev.type != "cuda":
        raise ValueError(f"{flag} must be cpu, cuda or cuda:N, got {device!r}")
    if not torch.cuda.is_available():
        raise ValueError(
            f"{flag} {device!r} asks for a CUDA GPU, but torch sees none on this machine "
            f"(torch {torch.__version__}, CUDA build: {torch.version.cuda or 'no'}); "
            f"use {flag} cpu"
        )
    count = torch.cuda.device_count()
    index = 0 if dev.index is None else dev.index
    if index >= count:
        raise ValueError(
            f"{flag} {device!r}: this machine has {count} CUDA device(s) (cuda:0..cuda:{count - 1})"
        )
    return torch.device("cuda", index)


# ---------------------------------------------------------------- torch kinematics


def quat_rotate_t(q: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """R(q) v for unit quaternions q[..., 4] (w, x, y, z) and v[..., 3] (torch)."""
    w = q[..., :1]
    u = q[..., 1:4]
    t = 2.0 * torch.linalg.cross(u, v.expand_as(u))
    return v + w * t + torch.linalg.cross(u, t)


def quat_rotate_inverse_t(q: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """R(q)^T v for unit quaternions q[..., 4] (w, x, y, z) and v[..., 3] (torch)."""
    w = q[..., :1]
    u = -q[..., 1:4]
    t = 2.0 * torch.linalg.cross(u, v.expand_as(u))
    return v + w * t + torch.linalg.cross(u, t)


def foot_positions_t(qpos: torch.Tensor, robot: Any = None) -> torch.Tensor:
    """World positions [N, 4, 3] of the foot sphere centres from qpos[N, 19] (torch; the
    same hip-thigh-calf chain as ``riskloco.sim.batch.foot_positions``, with ``robot``'s
    leg geometry, a :class:`riskloco.robots.spec.RobotSpec`; default the Go2)."""
    if robot is None:
        from riskloco.robots import go2

        robot = go2.SPEC
    G = {"hip_pos": robot.hip_pos, "thigh_y": robot.thigh_y, "calf_z": robot.calf_z,
         "foot_pos": robot.foot_pos}  # fmt: skip
    dev, dt = qpos.device, qpos.dtype
    q = qpos[:, 7:19].reshape(-1, 4, 3)
    ch, sh = torch.cos(q[..., 0]), torch.sin(q[..., 0])
    ct, st = torch.cos(q[..., 1]), torch.sin(q[..., 1])
    cc, sc = torch.cos(q[..., 2]), torch.sin(q[..., 2])
    fx, fz = float(G["foot_pos"][0]), float(G["foot_pos"][2])
    x1 = fx * cc + fz * sc
    z1 = float(G["calf_z"]) - fx * sc + fz * cc
    x2 = x1 * ct + z1 * st
    y2 = torch.as_tensor(G["thigh_y"], dtype=dt, device=dev).expand_as(x2)
    z2 = -x1 * st + z1 * ct
    hip = torch.as_tensor(G["hip_pos"], dtype=dt, device=dev)
    p = torch.stack([x2, y2 * ch - z2 * sh, y2 * sh + z2 * ch], dim=-1) + hip
    quat = qpos[:, None, 3:7]
    quat = quat / torch.linalg.norm(quat, dim=-1, keepdim=True).clamp_min(1e-12)
    return qpos[:, None, 0:3] + quat_rotate_t(quat.expand(-1, 4, 4), p)
