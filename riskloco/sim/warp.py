"""WarpSim: the Go2 worlds on MuJoCo Warp (``mujoco-warp``), on a CUDA GPU or Warp's CPU device.

The same :class:`~riskloco.sim.engine.Engine` as :class:`~riskloco.sim.BatchSim`, on the same
compiled model (a one-world BatchSim builds it, so both engines always simulate the same
robot and scene), with these differences, all MuJoCo Warp's:

- float32 throughout (the C engine is float64); the state stays on the device and every
  SimFrame field is a torch tensor there (``wp.to_torch`` views, no host copy).
- the solver's warm start is always on (``SimConfig.warmstart=False`` zeroes it before each
  control step, as BatchSim does); no PGS solver, no noslip (the Go2 variants use Newton).
- contacts and constraint rows live in buffers sized up front (``SimConfig.nconmax`` /
  ``njmax`` per world, :func:`buffer_sizes`). An overflow drops contacts and sets a flag; here
  a flagged world is **diverged** (``SimFrame.diverged``), so the env ends its episode. The
  contact buffer is shared by all worlds, so a contact overflow flags every world.
- no automatic reset on instability: a world whose state turns non-finite (or |qvel| > 1e3,
  or MuJoCo Warp's bad-qacc flag) is reported diverged and keeps its state until the env
  resets it (:meth:`reset_worlds` first clears the world with ``mjw.reset_data``'s mask).
- at most 4 contacts per geom pair from a heightfield (the ``rough`` scene).

Both contact variants map onto it unchanged: ``fast`` (pyramidal cone, Newton with
``fast_iterations``, spheres only) and ``accurate`` (elliptic cone, impratio 100, 100
iterations, every primitive).

Per-world parameters are per-world model fields (``put_model(batch_sizes=...)``: geom
friction, actuator gain/bias and force ranges, joint actuator-force ranges, dof damping,
body masses and inertias with the constants ``set_const`` derives from them).

The decimation loop (physics steps plus the per-substep contact and torque records) is
captured once (``SimConfig.graph``, on by default) and replayed each control step: a CUDA
graph on a GPU, Warp's recorded launches on its CPU device (measured here bit-identical to
the eager loop and about 20x faster at 4 worlds, where Python's launch cost dominates). Warp
kernels are compiled on first use and cached under ``~/.cache/warp`` (the first run is slow).
"""

from __future__ import annotations

import contextlib
import time
from dataclasses import replace
from typing import Any

import mujoco
import numpy as np
import torch

from riskloco.domains import check_count
from riskloco.robots import go2
from riskloco.robots.spec import RobotSpec
from riskloco.sim.batch import BatchSim, SimFrame, frame_from_state
from riskloco.sim.config import KD_RANGE, KP_RANGE, SimConfig, check_gains
from riskloco.sim.device import resolve_device

__all__ = ["WarpSim", "import_warp", "buffer_sizes", "versions"]

#: per-world model fields WarpSim writes, and the constants set_const derives from masses
PER_WORLD_FIELDS = (
    "geom_friction",
    "actuator_gainprm",
    "actuator_biasprm",
    "actuator_forcerange",
    "jnt_actfrcrange",
    "dof_damping",
    "body_mass",
    "body_inertia",
    "body_subtreemass",
    "body_invweight0",
    "dof_invweight0",
    "actuator_acc0",
)


def import_warp() -> tuple[Any, Any]:
    """(warp, mujoco_warp), or an ImportError naming the flag and the extra to install."""
    try:
        import mujoco_warp
        import warp
    except ImportError as e:
        raise ImportError(
            "--env.sim.backend warp needs MuJoCo Warp: pip install 'riskloco[warp]' "
            f"(mujoco-warp and warp-lang, pinned in requirements.lock); import failed: {e}"
        ) from None
    warp.config.quiet = True  # no banner
    warp.config.log_level = max(
        int(warp.config.log_level), int(warp.LOG_WARNING)
    )  # no module-load lines
    return warp, mujoco_warp


def versions() -> dict[str, str]:
    """Versions of the warp engine's packages (``missing`` where not installed)."""
    from importlib import metadata

    out = {}
    for name in ("mujoco", "mujoco-warp", "warp-lang"):
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "missing"
    return out


def buffer_sizes(cfg: SimConfig) -> tuple[int, int]:
    """(nconmax, njmax) per world: the config's, else 48 contacts and 192 constraint rows
    (128 and 384 on the heightfield of the ``rough`` scene). A standing Go2 has 4 foot
    contacts and about 30 rows (12 of them joint friction loss); a fallen one in the accurate
    variant tens of contacts of up to 6 rows each."""
    rough = cfg.scene.kind == "rough"
    nconmax = cfg.nconmax or (128 if rough else 48)
    njmax = cfg.njmax or (384 if rough else 192)
    return int(nconmax), int(njmax)


_KERNELS: dict[str, Any] = {}


def _kernels(wp: Any) -> dict[str, Any]:
    """The engine's own Warp kernels (built once, on first use)."""
    if _KERNELS:
        return _KERNELS

    @wp.kernel
    def record_substep(
        sensordata: wp.array2d(dtype=wp.float32),
        contact_adr: wp.array(dtype=wp.int32),
        tau_adr: wp.array(dtype=wp.int32),
        inv_n: wp.float32,
        first: wp.int32,
        contact_any: wp.array2d(dtype=wp.int32),
        tau_sq: wp.array2d(dtype=wp.float32),
    ):
        # contact_any[w, k]: contact k (4 feet, base) at any substep; tau_sq: mean tau^2
        w = wp.tid()
        for k in range(5):
            hit = wp.int32(0)
            if sensordata[w, contact_adr[k]] > 0.5:
                hit = wp.int32(1)
            if first == 1:
                contact_any[w, k] = hit
            else:
                contact_any[w, k] = wp.max(contact_any[w, k], hit)
        for j in range(12):
            t = sensordata[w, tau_adr[j]]
            if first == 1:
                tau_sq[w, j] = t * t * inv_n
            else:
                tau_sq[w, j] = tau_sq[w, j] + t * t * inv_n

    @wp.kernel
    def ctrl_row(
        seq: wp.array3d(dtype=wp.float32), k: wp.int32, ctrl: wp.array2d(dtype=wp.float32)
    ):
        # ctrl[w, :] = seq[w, k, :] (per-substep targets)
        w, j = wp.tid()
        ctrl[w, j] = seq[w, k, j]

    _KERNELS.update(record_substep=record_substep, ctrl_row=ctrl_row)
    return _KERNELS


def _dev(x, device: torch.device, dtype=torch.float32) -> torch.Tensor:
    return torch.as_tensor(x, dtype=dtype).to(device)


class WarpSim:
    """N Go2 worlds on MuJoCo Warp (see the module docstring and docs/CONTRACTS.md).

    ``WarpSim(SimConfig(backend="warp", device="cpu" | "cuda[:N]", ...), num_worlds=N,
    seed=0)``. Like BatchSim it draws nothing at random: equal inputs give equal outputs.
    """

    def __init__(
        self, cfg: SimConfig, num_worlds: int, seed: int = 0, robot: RobotSpec | None = None
    ):
        if not isinstance(cfg, SimConfig):
            raise TypeError(f"cfg must be a SimConfig, got {type(cfg).__name__}")
        check_count("num_worlds", num_worlds)
        self._wp, self._mjw = import_warp()
        self.device = resolve_device(cfg.device)
        self._wp_device = "cpu" if self.device.type == "cpu" else f"cuda:{self.device.index}"
        self.cfg = cfg
        self.seed = int(seed)
        self.num_worlds = int(num_worlds)
        self.dt = float(cfg.dt)
        self.decimation = int(cfg.decimation)
        self.control_dt = self.dt * self.decimation
        self.physics_seconds = 0.0
        #: seconds the first control step took (Warp compiles its kernels then)
        self.first_step_seconds: float | None = None

        # one host world: the compiled model, terrain helpers and rendering data
        self._host = BatchSim(
            replace(cfg, backend="mujoco", device="cpu", nthread=1), 1, seed, robot=robot
        )
        self.robot = rb = self._host.robot
        self.model: mujoco.MjModel = self._host.model
        m = self.model
        self.nq, self.nv = int(m.nq), int(m.nv)
        self.nconmax, self.njmax = buffer_sizes(cfg)

        def sens(name: str) -> int:
            return int(m.sensor(name).adr[0])

        contact_adr = [sens(f"{f}_contact") for f in rb.foot_names] + [sens("base_contact")]
        tau_adr = [sens(f"{j}_torque") for j in rb.joint_names]
        self._tau_idx = torch.as_tensor(tau_adr, device=self.device)
        self._build(contact_adr, tau_adr)
        self._bind()
        self._init_state()

    def _build(self, contact_adr: list[int], tau_adr: list[int]) -> None:
        """The Warp model (per-world fields), data and the engine's own buffers."""
        wp, mjw, m, N = self._wp, self._mjw, self.model, self.num_worlds
        with wp.ScopedDevice(self._wp_device):
            self._m = mjw.put_model(m, batch_sizes={f: N for f in PER_WORLD_FIELDS})
            self._m.opt.warn_overflow = 0  # overflows are read per world below, not printed
            self._d = mjw.make_data(m, nworld=N, nconmax=self.nconmax, njmax=self.njmax)
            self._contact_adr = wp.array(np.asarray(contact_adr, np.int32), dtype=wp.int32)
            self._tau_adr = wp.array(np.asarray(tau_adr, np.int32), dtype=wp.int32)
            self._contact_any_wp = wp.zeros((N, 5), dtype=wp.int32)
            self._tau_sq_wp = wp.zeros((N, 12), dtype=wp.float32)
            self._ctrl_seq_wp = wp.zeros((N, self.decimation, go2.NUM_CTRL), dtype=wp.float32)
            self._stream = wp.get_stream() if self.device.type == "cuda" else None
        self._k = _kernels(wp)

    def _bind(self) -> None:
        """Zero-copy torch views of the Warp arrays the engine reads and writes."""
        wp, mjw = self._wp, self._mjw
        d, t = self._d, wp.to_torch
        self._qpos, self._qvel, self._ctrl = t(d.qpos), t(d.qvel), t(d.ctrl)
        self._warm, self._sensordata, self._overflow = (
            t(d.qacc_warmstart),
            t(d.sensordata),
            t(d.overflow),
        )
        self._gainprm, self._biasprm = t(self._m.actuator_gainprm), t(self._m.actuator_biasprm)
        self._forcerange = t(self._m.actuator_forcerange)
        self._actfrcrange = t(self._m.jnt_actfrcrange)
        self._dof_damping = t(self._m.dof_damping)
        self._body_mass, self._body_inertia = t(self._m.body_mass), t(self._m.body_inertia)
        self._geom_friction = t(self._m.geom_friction)
        self._contact_any = t(self._contact_any_wp)
        self._tau_sq = t(self._tau_sq_wp)
        self._ctrl_seq = t(self._ctrl_seq_wp)
        self._diverge_mask = int(
            mjw.OverflowType.ALL
            & ~mjw.OverflowType.ITERATIONS
            & ~mjw.OverflowType.LS_ITERATIONS
            & ~mjw.OverflowType.CONTACT_MATCH
        )
        """the overflow flags that end an episode (an iteration cap reached is not one)."""

    def _init_state(self) -> None:
        """Every world at the default pose, the config's gains, the model's parameters."""
        cfg, m, N, dev = self.cfg, self.model, self.num_worlds, self.device
        self._default_qpos = _dev(self._host._default_qpos, dev)
        self._qpos[:] = self._default_qpos
        self._qvel[:] = 0.0
        _, _, emf = cfg.motor.per_joint()
        self._emf0 = _dev(emf, dev)
        self._emf = self._emf0.expand(N, 12).clone()
        self._fr0 = _dev(m.actuator_forcerange, dev)
        self._jr0 = _dev(m.jnt_actfrcrange, dev)
        self._kp = torch.full((N, 12), float(cfg.kp), device=dev)
        self._kd = torch.full((N, 12), float(cfg.kd), device=dev)
        self._write_gains(None)
        self._targets = _dev(self.robot.default_joint_pos, dev).expand(N, 12).clone()
        self._write_ctrl(None)
        self._contact_valid = torch.zeros(N, dtype=torch.bool, device=dev)
        self._friction_set = False
        self._graphs: dict[bool, Any] = {}
        #: capture the decimation loop as one graph (cfg.graph): a CUDA graph on a GPU, Warp's
        #: recorded launches on its CPU device (bit-identical to eager, without Python's
        #: per-kernel launch cost)
        self._capture = bool(cfg.graph)
        self._ran: set[bool] = set()
        self._all = torch.arange(N, device=dev)

    # ------------------------------------------------------------------ properties

    @property
    def default_qpos(self) -> torch.Tensor:
        """[19] level base at (0, 0) at the spawn height, home joint pose (on ``device``)."""
        return self._default_qpos.clone()

    @property
    def kp(self) -> torch.Tensor:
        return self._kp.clone()

    @property
    def kd(self) -> torch.Tensor:
        return self._kd.clone()

    @property
    def friction(self) -> torch.Tensor:
        """[N, ngeom, 3] per-world geom friction."""
        return self._geom_friction.clone()

    @property
    def qpos(self) -> torch.Tensor:
        """Live [N,19] float32 view of the worlds' qpos on ``device`` (write through
        reset_worlds)."""
        return self._qpos

    @property
    def qvel(self) -> torch.Tensor:
        """Live [N,18] float32 view of the worlds' qvel on ``device``."""
        return self._qvel

    # ------------------------------------------------------------------ terrain helpers

    def ground_height(self, xy) -> torch.Tensor:
        """Terrain height [n] under xy[n, 2] (computed on the host from the scene's exact
        functions; the flat-ground env never calls it in its step)."""
        return self._host.ground_height(xy).to(self.device)

    def spawn_height(self, xy, clearance: float = 0.0) -> torch.Tensor:
        """As :meth:`BatchSim.spawn_height`, on ``device``."""
        return self._host.spawn_height(xy, clearance).to(self.device)

    # ------------------------------------------------------------------ Warp sections

    @contextlib.contextmanager
    def _warp(self):
        """Warp work after torch's pending writes, and torch's reads after Warp's work (on
        CUDA the two run on different streams; on the CPU everything is synchronous)."""
        wp = self._wp
        if self._stream is None:
            with wp.ScopedDevice(self._wp_device):
                yield
            return
        torch.cuda.current_stream(self.device).synchronize()
        with wp.ScopedDevice(self._wp_device), wp.ScopedStream(self._stream):
            yield
        wp.synchronize_stream(self._stream)

    # ------------------------------------------------------------------ control

    def _ids(self, ids) -> torch.Tensor:
        ids = torch.as_tensor(ids, dtype=torch.long).reshape(-1).to(self.device)
        if ids.numel() and (int(ids.min()) < 0 or int(ids.max()) >= self.num_worlds):
            raise IndexError(
                f"world ids must lie in [0, {self.num_worlds}), got "
                f"{int(ids.min())}..{int(ids.max())}"
            )
        return ids

    def _write_ctrl(self, ids: torch.Tensor | None) -> None:
        """ctrl = [q_target (12), back-EMF gain (12)] (go2.motor_ctrl's layout)."""
        if ids is None:
            self._ctrl[:, 0:12] = self._targets
            self._ctrl[:, 12:24] = self._emf
        else:
            self._ctrl[ids, 0:12] = self._targets[ids]
            self._ctrl[ids, 12:24] = self._emf[ids]

    def _write_gains(self, ids: torch.Tensor | None) -> None:
        """The PD actuators' gainprm/biasprm from kp, kd and the back-EMF gain, the rule of
        :func:`riskloco.robots.go2.write_gains` on device tensors."""
        sel = slice(None) if ids is None else ids
        kp, kd, emf = self._kp[sel], self._kd[sel], self._emf[sel]
        g, b = self._gainprm, self._biasprm
        g[sel, 0:12, 0] = kp
        b[sel, 0:12, 0] = 0.0
        b[sel, 0:12, 1] = -kp
        b[sel, 0:12, 2] = -(kd - emf)

    def set_pd_gains(self, kp, kd, ids=None) -> None:
        """PD gains kp[n,12] in (0, 500], kd[n,12] in [0, 50] (or broadcastable) of worlds
        ``ids`` (default all), as per-world gainprm/biasprm."""
        ids_t = None if ids is None else self._ids(ids)
        n = self.num_worlds if ids_t is None else ids_t.numel()
        if n == 0:
            return
        kp = _dev(kp, self.device).expand(n, 12)
        kd = _dev(kd, self.device).expand(n, 12)
        bad = ~(torch.isfinite(kp) & torch.isfinite(kd))
        bad |= (kp <= KP_RANGE[0]) | (kp > KP_RANGE[1]) | (kd < KD_RANGE[0]) | (kd > KD_RANGE[1])
        if bool(bad.any()):  # one scalar read back; the message from the one rule
            check_gains(kp.cpu().numpy(), kd.cpu().numpy())
        sel = slice(None) if ids_t is None else ids_t
        self._kp[sel] = kp
        self._kd[sel] = kd
        self._write_gains(ids_t)

    def set_motor_strength(self, scale, ids=None) -> None:
        """Scale the motors of worlds ``ids`` (default all): saturation, effort limit and
        back-EMF gain by scale[n] > 0, as per-world actuator_forcerange / jnt_actfrcrange."""
        ids_t = self._all if ids is None else self._ids(ids)
        scale = _dev(scale, self.device).expand(ids_t.numel())
        if not bool(torch.isfinite(scale).all()) or bool((scale <= 0).any()):
            raise ValueError("motor strength scales must be finite and > 0")
        self._forcerange[ids_t] = self._fr0[None] * scale[:, None, None]
        self._actfrcrange[ids_t] = self._jr0[None] * scale[:, None, None]
        self._emf[ids_t] = self._emf0[None] * scale[:, None]
        self._write_gains(ids_t)
        self._write_ctrl(ids_t)

    def set_joint_damping(self, damping, ids=None) -> None:
        """Passive damping of the 12 leg joints of worlds ``ids`` (default all), damping[n]
        >= 0 or [n, 12], as per-world dof_damping."""
        ids_t = self._all if ids is None else self._ids(ids)
        n = ids_t.numel()
        d = _dev(damping, self.device).reshape(n, -1).expand(n, 12)
        if not bool(torch.isfinite(d).all()) or bool((d < 0).any()):
            raise ValueError("joint damping must be finite and >= 0")
        self._dof_damping[ids_t, 6:] = d

    def set_trunk_mass(self, mass, ids=None) -> None:
        """Trunk mass[n] > 0 (kg) of worlds ``ids`` (default all), inertia scaled with it; the
        derived constants follow (``mjw.set_const``)."""
        ids_t = self._all if ids is None else self._ids(ids)
        mass = _dev(mass, self.device).expand(ids_t.numel())
        if not bool(torch.isfinite(mass).all()) or bool((mass <= 0).any()):
            raise ValueError("trunk mass must be finite and > 0")
        b = self.model.body("base").id
        inertia0 = _dev(self.model.body_inertia[b], self.device)
        self._body_mass[ids_t, b] = mass
        self._body_inertia[ids_t, b] = (
            inertia0[None] * (mass / float(self.model.body_mass[b]))[:, None]
        )
        with self._warp():
            self._mjw.set_const(self._m, self._d)

    def set_friction(self, mu) -> None:
        """Sliding friction mu[N] > 0 of every geom of each world (torsional and rolling as
        modelled)."""
        mu = _dev(mu, self.device).expand(self.num_worlds)
        if not bool(torch.isfinite(mu).all()) or bool((mu <= 0).any()):
            raise ValueError("friction coefficients must be finite and > 0")
        self._geom_friction[:, :, 0] = mu[:, None]

    def set_foot_friction(self, mu) -> None:
        """Sliding friction mu[N] > 0 of the four feet of each world."""
        mu = _dev(mu, self.device).expand(self.num_worlds)
        if not bool(torch.isfinite(mu).all()) or bool((mu <= 0).any()):
            raise ValueError("friction coefficients must be finite and > 0")
        feet = [self.model.geom(f).id for f in self.robot.foot_names]
        self._geom_friction[:, feet, 0] = mu[:, None]

    # ------------------------------------------------------------------ state writes

    def reset_worlds(self, ids, qpos, qvel) -> None:
        """Clear worlds ids[n] (``mjw.reset_data`` under a mask: warm start, contacts,
        overflow flags, sensors), then set their qpos[n,19] (quaternion normalised) and
        qvel[n,18]; the next frame has contact fields False for them."""
        ids = self._ids(ids)
        n = ids.numel()
        if n == 0:
            return
        qpos = _dev(qpos, self.device).reshape(n, self.nq).clone()
        qvel = _dev(qvel, self.device).reshape(n, self.nv)
        qpos[:, 3:7] = qpos[:, 3:7] / torch.linalg.norm(qpos[:, 3:7], dim=1, keepdim=True)
        mask = torch.zeros(self.num_worlds, dtype=torch.bool, device=self.device)
        mask[ids] = True
        with self._warp():
            self._mjw.reset_data(self._m, self._d, reset=self._wp.from_torch(mask))
        self._qpos[ids] = qpos
        self._qvel[ids] = qvel
        self._warm[ids] = 0.0
        self._targets[ids] = qpos[:, 7:19]
        self._write_ctrl(ids)
        self._contact_valid[ids] = False
        self._contact_any[ids] = 0
        self._tau_sq[ids] = 0.0
        self._sensordata[ids] = 0.0

    def add_base_velocity(self, ids, dv) -> None:
        """Add dv[n,3] (world frame, m/s) to the base linear velocity of worlds ids[n]
        (repeated ids add up)."""
        ids = self._ids(ids)
        if ids.numel() == 0:
            return
        dv = _dev(dv, self.device).reshape(ids.numel(), 3)
        lin = self._qvel[:, 0:3]
        lin.index_add_(0, ids, dv)

    # ------------------------------------------------------------------ stepping

    def _substeps(self, per_substep: bool) -> None:
        """The decimation loop: physics steps and the per-substep records (Warp only, so it
        can be captured as one graph)."""
        wp, k, d = self._wp, self._k, self._d
        N = self.num_worlds
        inv_n = 1.0 / self.decimation
        for s in range(self.decimation):
            if per_substep:
                wp.launch(
                    k["ctrl_row"],
                    dim=(N, go2.NUM_CTRL),
                    inputs=[self._ctrl_seq_wp, s],
                    outputs=[d.ctrl],
                )
            self._mjw.step(self._m, d)
            wp.launch(
                k["record_substep"],
                dim=N,
                inputs=[d.sensordata, self._contact_adr, self._tau_adr, inv_n, int(s == 0)],
                outputs=[self._contact_any_wp, self._tau_sq_wp],
            )

    def _run(self, per_substep: bool) -> None:
        wp = self._wp
        use_graph = self._capture
        with self._warp():
            graph = self._graphs.get(per_substep)
            if use_graph and graph is None and per_substep in self._ran:
                # kernels are compiled by the eager first call; capture the loop once
                with wp.ScopedCapture(device=self._wp_device, stream=self._stream) as cap:
                    self._substeps(per_substep)
                graph = self._graphs[per_substep] = cap.graph
            if graph is not None:
                wp.capture_launch(graph, stream=self._stream)
            else:
                self._substeps(per_substep)
                self._ran.add(per_substep)

    def step(self, joint_targets) -> SimFrame:
        """Hold joint_targets[N,12] for ``decimation`` physics steps, or apply
        joint_targets[N,decimation,12], one row per physics step."""
        N = self.num_worlds
        tgt = _dev(joint_targets, self.device)
        per_substep = tgt.ndim == 3
        if per_substep:
            if tuple(tgt.shape) != (N, self.decimation, 12):
                raise ValueError(
                    f"per-substep joint targets must have shape ({N}, {self.decimation}, 12), "
                    f"got {tuple(tgt.shape)}"
                )
            self._ctrl_seq[:, :, 0:12] = tgt
            self._ctrl_seq[:, :, 12:24] = self._emf[:, None, :]
            self._targets[:] = tgt[:, -1]
        else:
            self._targets[:] = tgt.reshape(N, 12)
        self._write_ctrl(None)
        if not self.cfg.warmstart:
            self._warm.zero_()
        self._overflow.zero_()  # flags of this control step only
        t0 = time.perf_counter()
        self._run(per_substep)
        dt = time.perf_counter() - t0
        self.physics_seconds += dt
        if self.first_step_seconds is None:
            self.first_step_seconds = dt
        self._contact_valid[:] = True
        return self.frame()

    def frame(self) -> SimFrame:
        """The current state as a SimFrame on ``device``, without stepping."""
        return frame_from_state(
            self._qpos,
            self._qvel,
            torque=self._sensordata[:, self._tau_idx],
            torque_sq=self._tau_sq,
            contact=self._contact_any,
            contact_valid=self._contact_valid,
            flagged=(self._overflow & self._diverge_mask) != 0,
            robot=self.robot,
        )

    # ------------------------------------------------------------------ raw access

    def get_data(self, world: int) -> mujoco.MjData:
        """One world's state in a host MjData with mj_forward run (rendering, debugging;
        the host model carries the nominal parameters, not the world's own)."""
        w = int(world)
        d = mujoco.MjData(self.model)
        d.qpos[:] = self._qpos[w].double().cpu().numpy()
        d.qvel[:] = self._qvel[w].double().cpu().numpy()
        d.ctrl[:] = self._ctrl[w].double().cpu().numpy()
        mujoco.mj_forward(self.model, d)
        return d

    def close(self) -> None:
        self._graphs.clear()
        self._host.close()
