"""The engine interface: what the env, its events and the scenes ask of a simulator.

Two engines implement :class:`Engine`:

``mujoco`` (:class:`riskloco.sim.BatchSim`)
    MuJoCo's C engine stepped in batches by ``mujoco.batch`` threads, float64, CPU only.
    The default.
``warp`` (:class:`riskloco.sim.warp.WarpSim`)
    MuJoCo Warp (``mujoco-warp`` on ``warp-lang``), float32, on a CUDA GPU or Warp's CPU
    device; needs the ``warp`` extra (``pip install riskloco[warp]``).

:func:`make_engine` builds the one ``SimConfig.backend`` names, on ``SimConfig.device``.
Every tensor an engine returns (:class:`~riskloco.sim.batch.SimFrame` fields, ``kp``,
``kd``, ``friction``, ``default_qpos``, ``ground_height``) lies on ``engine.device``; the
tensors it is given may lie anywhere (they are moved to its device). ``qpos`` / ``qvel``
are live views in the engine's own array type (a NumPy array for ``mujoco``, a torch
tensor on ``engine.device`` for ``warp``): read them, write state through
:meth:`Engine.reset_worlds` and :meth:`Engine.add_base_velocity`.

``resolve_device`` (``riskloco.sim.device``, re-exported here) is shared by the engines, the
env and the learner; every engine builds its frame with ``riskloco.sim.batch.frame_from_state``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

import torch

from riskloco.sim.device import resolve_device

if TYPE_CHECKING:
    import mujoco

    from riskloco.robots.spec import RobotSpec
    from riskloco.sim.batch import SimFrame
    from riskloco.sim.config import SimConfig

__all__ = [
    "Engine",
    "BACKENDS",
    "make_engine",
    "resolve_device",
]

BACKENDS = ("mujoco", "warp")
"""The engines ``--env.sim.backend`` chooses between."""


@runtime_checkable
class Engine(Protocol):
    """N Go2 worlds on one model (the surface of docs/CONTRACTS.md, "riskloco.sim.BatchSim").

    Shapes: N = ``num_worlds``; ``ids`` a LongTensor[n] of world indices; parameters given
    for all worlds are [N] (or broadcastable), for some worlds [n].
    """

    cfg: SimConfig
    num_worlds: int
    dt: float
    decimation: int
    control_dt: float
    nq: int
    nv: int
    model: mujoco.MjModel
    """the host MuJoCo model every world shares (per-world fields live in the engine)."""
    physics_seconds: float
    """wall seconds spent stepping physics in :meth:`step` (benchmarks read it)."""
    device: torch.device
    """where the engine's state lies and its tensors are returned."""

    @property
    def default_qpos(self) -> torch.Tensor:
        """[19] level base at (0, 0) at the spawn height, home joint pose."""
        ...

    @property
    def kp(self) -> torch.Tensor:
        """[N, 12] PD stiffness in force."""
        ...

    @property
    def kd(self) -> torch.Tensor:
        """[N, 12] PD damping in force."""
        ...

    @property
    def friction(self) -> torch.Tensor:
        """[N, ngeom, 3] per-world geom friction."""
        ...

    @property
    def qpos(self) -> Any:
        """Live [N, 19] view of the worlds' qpos (read only)."""
        ...

    @property
    def qvel(self) -> Any:
        """Live [N, 18] view of the worlds' qvel (read only)."""
        ...

    def reset_worlds(self, ids, qpos, qvel) -> None:
        """Set qpos[n,19], qvel[n,18] of worlds ids[n]; clears their warm start and the
        contact fields of their next frame."""
        ...

    def set_pd_gains(self, kp, kd, ids=None) -> None:
        """kp[n,12] in (0, 500], kd[n,12] in [0, 50] of worlds ids (default all)."""
        ...

    def set_motor_strength(self, scale, ids=None) -> None:
        """Motor saturation, effort limit and back-EMF of worlds ids scaled by scale[n]."""
        ...

    def set_joint_damping(self, damping, ids=None) -> None:
        """Passive damping of the 12 leg joints of worlds ids, damping[n] or [n, 12]."""
        ...

    def set_trunk_mass(self, mass, ids=None) -> None:
        """Trunk mass[n] (kg) of worlds ids (inertia scaled with it)."""
        ...

    def set_friction(self, mu) -> None:
        """Sliding friction mu[N] of every geom of each world."""
        ...

    def set_foot_friction(self, mu) -> None:
        """Sliding friction mu[N] of the four feet of each world."""
        ...

    def add_base_velocity(self, ids, dv) -> None:
        """Add dv[n,3] (world frame, m/s) to the base linear velocity of worlds ids."""
        ...

    def step(self, joint_targets) -> SimFrame:
        """``decimation`` physics steps holding joint_targets[N,12] (or one row per physics
        step, [N, decimation, 12]); the frame after them."""
        ...

    def frame(self) -> SimFrame:
        """The current state, without stepping."""
        ...

    def ground_height(self, xy) -> torch.Tensor:
        """Terrain height [n] under xy[n, 2]."""
        ...

    def spawn_height(self, xy, clearance: float = 0.0) -> torch.Tensor:
        """Base z [n] to spawn a level robot in the home pose at xy[n, 2]."""
        ...

    def get_data(self, world: int) -> mujoco.MjData:
        """One world's state as a host MjData with mj_forward run (rendering)."""
        ...

    def close(self) -> None: ...


def make_engine(
    cfg: SimConfig, num_worlds: int, seed: int = 0, robot: RobotSpec | None = None
) -> Engine:
    """The engine ``cfg.backend`` names, with ``num_worlds`` worlds of ``robot`` (default: the
    Go2) on ``cfg.device``."""
    if cfg.backend == "mujoco":
        from riskloco.sim.batch import BatchSim

        if resolve_device(cfg.device).type != "cpu":
            raise ValueError(
                f"--env.sim.device {cfg.device!r}: the mujoco backend runs on the CPU only; "
                f"use --env.sim.backend warp for a GPU"
            )
        return BatchSim(cfg, num_worlds=num_worlds, seed=seed, robot=robot)
    if cfg.backend == "warp":
        from riskloco.sim.warp import WarpSim

        return WarpSim(cfg, num_worlds=num_worlds, seed=seed, robot=robot)
    raise ValueError(  # SimConfig's domain already refuses this; a guard for direct callers
        f"--env.sim.backend must be one of {', '.join(BACKENDS)}, got {cfg.backend!r}"
    )
