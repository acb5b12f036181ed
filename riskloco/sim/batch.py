"""BatchSim: N worlds of one robot (the Go2 by default) on one MuJoCo model, stepped together on a thread pool.

Engine: ``mujoco.batch.Batch`` (MuJoCo >= 4.0), the engine's own many-simulations API: each
world is a row of mjSTATE_INTEGRATION (qpos, qvel, ctrl, qacc_warmstart, ...), stepped by
``nthread`` C threads (the GIL is released), with per-world model fields (``expand``) for
the parameters that differ between worlds. It replaced ``mujoco.rollout.Rollout``, which
the design first named, after measuring both here (benchmarks/bench_sim.py, 2 cores, N =
1024: fast 26.4k vs 26.7k env steps/s, accurate 8.4k vs 7.6k): the same step rate within
noise, but Batch keeps each world's solver warm start between calls (rollout returns none,
so passing one means a zero or stale array) and gives per-world model fields (friction)
without N model copies. The warm start carried between control steps was measured to
matter little (Newton iterations of the first substep 5.94 vs 6.03, accurate; 1.87 vs 1.90,
fast); it is kept, as it makes a batch step exactly a continuous mj_step sequence.

Position control inside a DC-motor envelope (riskloco.robots.spec.MotorConfig): the model's
24 actuators make MuJoCo compute, at every physics step,
tau = clip(kp (q_target - q) - kd qdot, S (-1 - qdot/v), S (1 - qdot/v)) clipped to +-E,
from ctrl = [q_target, S/v]; per-world kp and kd are per-world copies of
actuator_gainprm / actuator_biasprm (``Batch.expand``), written at reset only.

Contacts: ``foot_contact`` and ``base_contact`` are True when the contact existed at any
physics step of the control step (a touchdown and lift-off inside one control step counts).

No Python loop over worlds runs in step, reset_worlds or frame: everything is array math.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, fields

import mujoco
import numpy as np
import torch
from mujoco.batch import Batch

from riskloco.domains import check_count
from riskloco.robots import go2
from riskloco.robots.spec import RobotSpec, motor_ctrl, write_gains
from riskloco.sim.config import SimConfig, check_gains
from riskloco.sim.device import foot_positions_t, quat_rotate_inverse_t, quat_rotate_t
from riskloco.sim.scenes import build_scene, ground_height

__all__ = [
    "BatchSim",
    "SimFrame",
    "frame_from_state",
    "quat_rotate",
    "quat_rotate_inverse",
    "foot_positions",
]

# MuJoCo's instability warnings: on any of them it resets that world's data to the model
# defaults (so the state alone would look fine); a rise in their count marks the world
_BAD_WARNINGS = [
    int(w)
    for w in (
        mujoco.mjtWarning.mjWARN_BADQPOS,
        mujoco.mjtWarning.mjWARN_BADQVEL,
        mujoco.mjtWarning.mjWARN_BADQACC,
        mujoco.mjtWarning.mjWARN_BADCTRL,
    )
]
MAX_ABS_QVEL = 1e3


@dataclass
class SimFrame:
    """State of all worlds after a control step (torch, float32 on CPU unless noted; [N, ...])."""

    base_pos_w: torch.Tensor  # [N,3]
    base_quat_w: torch.Tensor  # [N,4] (w,x,y,z)
    base_lin_vel_b: torch.Tensor  # [N,3]
    base_ang_vel_b: torch.Tensor  # [N,3]
    projected_gravity_b: torch.Tensor  # [N,3], (0,0,-1) when level
    joint_pos: torch.Tensor  # [N,12]
    joint_vel: torch.Tensor  # [N,12]
    joint_torque: torch.Tensor  # [N,12] actuator torque at the last physics step
    joint_torque_sq: torch.Tensor  # [N,12] mean over the substeps of torque^2
    foot_contact: torch.Tensor  # [N,4] bool, in contact at any substep of the last step
    foot_pos_w: torch.Tensor  # [N,4,3]
    base_contact: torch.Tensor  # [N] bool, trunk touched anything but the robot at any substep
    diverged: torch.Tensor  # [N] bool: NaN/inf, |qvel| > 1e3, or MuJoCo reset it last step

    def __repr__(self) -> str:
        parts = ", ".join(f"{f.name}{list(getattr(self, f.name).shape)}" for f in fields(self))
        return f"SimFrame({parts})"


# ---------------------------------------------------------------- vectorised kinematics


def quat_rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate v[..., 3] by unit quaternions q[..., 4] (w, x, y, z): R(q) v (NumPy, float64;
    the formula is :func:`riskloco.sim.device.quat_rotate_t`)."""
    return quat_rotate_t(*_f64_pair(q, v)).numpy()


def quat_rotate_inverse(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """R(q)^T v for unit quaternions q[..., 4] (w, x, y, z) and v[..., 3] (NumPy, float64)."""
    return quat_rotate_inverse_t(*_f64_pair(q, v)).numpy()


def foot_positions(qpos: np.ndarray, robot: RobotSpec | None = None) -> np.ndarray:
    """World positions [N, 4, 3] of the foot sphere centres from qpos[N, 19] (forward
    kinematics of the hip (x axis), thigh and calf (y axis) chain of ``robot``'s leg
    geometry; default the Go2; NumPy, float64, by :func:`riskloco.sim.device.foot_positions_t`)."""
    return foot_positions_t(_f64(qpos), robot or go2.SPEC).numpy()


def _f64(x) -> torch.Tensor:
    return torch.from_numpy(np.array(x, dtype=np.float64))


def _f64_pair(q, v) -> tuple[torch.Tensor, torch.Tensor]:
    """q[..., 4] and v[..., 3] broadcast over their leading axes, as float64 tensors."""
    q, v = np.asarray(q, dtype=np.float64), np.asarray(v, dtype=np.float64)
    lead = np.broadcast_shapes(q.shape[:-1], v.shape[:-1])
    return _f64(np.broadcast_to(q, (*lead, 4))), _f64(np.broadcast_to(v, (*lead, 3)))


def frame_from_state(
    qpos: torch.Tensor,
    qvel: torch.Tensor,
    *,
    torque: torch.Tensor,
    torque_sq: torch.Tensor,
    contact: torch.Tensor,
    contact_valid: torch.Tensor,
    flagged: torch.Tensor,
    robot: RobotSpec,
    dtype: torch.dtype = torch.float32,
) -> SimFrame:
    """The :class:`SimFrame` of N worlds' state, one formula for every engine.

    qpos [N,19], qvel [N,18], torque and torque_sq [N,12] (the last substep's actuator torque,
    the substeps' mean of its square), contact [N,5] bool (four feet then the trunk, at any
    substep), contact_valid [N] bool (False for a world reset since its step), flagged [N]
    bool (the engine's own instability report), all torch on one device. The frame holds
    copies (float fields as ``dtype``), never views of the engine's buffers; a world is
    diverged when its state is not finite, some |qvel| exceeds ``MAX_ABS_QVEL``, or it was
    flagged.
    """
    quat = qpos[:, 3:7]
    nrm = torch.linalg.norm(quat, dim=1, keepdim=True)
    quat = quat / torch.where(nrm > 0, nrm, torch.ones_like(nrm))
    down = torch.tensor([0.0, 0.0, -1.0], dtype=qpos.dtype, device=qpos.device)
    finite = torch.isfinite(qpos).all(dim=1) & torch.isfinite(qvel).all(dim=1)
    fast = torch.nan_to_num(qvel, nan=0.0).abs().amax(dim=1) > MAX_ABS_QVEL
    contact = contact.bool() & contact_valid[:, None]

    def f(x: torch.Tensor) -> torch.Tensor:  # a copy, whatever the dtype
        return x.to(dtype, copy=True)

    return SimFrame(
        base_pos_w=f(qpos[:, 0:3]),
        base_quat_w=f(quat),
        base_lin_vel_b=f(quat_rotate_inverse_t(quat, qvel[:, 0:3])),
        base_ang_vel_b=f(qvel[:, 3:6]),
        projected_gravity_b=f(quat_rotate_inverse_t(quat, down.expand(qpos.shape[0], 3))),
        joint_pos=f(qpos[:, 7:19]),
        joint_vel=f(qvel[:, 6:18]),
        joint_torque=f(torque),
        joint_torque_sq=f(torque_sq),
        foot_contact=contact[:, :4],
        foot_pos_w=f(foot_positions_t(torch.nan_to_num(qpos), robot)),
        base_contact=contact[:, 4],
        diverged=~finite | fast | flagged.bool(),
    )


def _as_numpy(x, dtype=np.float64) -> np.ndarray:
    if isinstance(x, torch.Tensor):
        x = x.detach().cpu().numpy()
    return np.asarray(x, dtype=dtype)


def _t(x: np.ndarray) -> torch.Tensor:
    return torch.from_numpy(np.ascontiguousarray(x, dtype=np.float32))


class BatchSim:
    """N worlds of one robot sharing one model (see docs/CONTRACTS.md).

    ``BatchSim(SimConfig(...), num_worlds=N, seed=0, robot=spec)``; ``robot`` is a
    :class:`~riskloco.robots.spec.RobotSpec` (default: the Go2's, ``robots.go2.SPEC``);
    every world starts at ``default_qpos``. ``seed`` is recorded for reproducibility; the simulator itself draws
    nothing at random (the scene's own seed fixes its terrain), so equal inputs give equal
    outputs, whatever the thread count.
    """

    #: where its state lies and its tensors are returned (riskloco.sim.engine.Engine)
    device = torch.device("cpu")

    def __init__(
        self, cfg: SimConfig, num_worlds: int, seed: int = 0, robot: RobotSpec | None = None
    ):
        if not isinstance(cfg, SimConfig):
            raise TypeError(f"cfg must be a SimConfig, got {type(cfg).__name__}")
        check_count("num_worlds", num_worlds)
        self.cfg = cfg
        self.robot: RobotSpec = robot or go2.SPEC
        self.seed = int(seed)
        self.num_worlds = int(num_worlds)
        self.dt = float(cfg.dt)
        self.decimation = int(cfg.decimation)
        self.control_dt = self.dt * self.decimation
        #: wall seconds spent inside MuJoCo's rollout by :meth:`step` (benchmarks read it)
        self.physics_seconds = 0.0
        self.nthread = int(cfg.nthread or os.cpu_count() or 1)

        spec = self.robot.load_spec(
            cfg.variant,
            joint_damping=cfg.joint_damping,
            joint_frictionloss=cfg.joint_frictionloss,
            foot_condim=cfg.foot_condim,
            foot_friction=cfg.foot_friction,
            motor=cfg.motor,
            fast_iterations=cfg.fast_iterations,
        )
        spec.option.timestep = self.dt
        build_scene(spec, cfg.scene)
        self.spec = spec
        self.model: mujoco.MjModel = spec.compile()
        m = self.model
        self.nq, self.nv = int(m.nq), int(m.nv)
        r = self.robot
        assert self.nq == r.nq and self.nv == r.nv and m.nu == r.nu, (r.name, m.nq, m.nv, m.nu)

        # sensor layout
        def sens(name: str) -> slice:
            s = m.sensor(name)
            return slice(int(s.adr[0]), int(s.adr[0] + s.dim[0]))

        self._s_foot = [sens(f"{f}_contact").start for f in r.foot_names]
        self._s_base = sens("base_contact").start
        self._s_tau = np.array([sens(f"{j}_torque").start for j in r.joint_names])

        N = self.num_worlds
        self._batch = Batch(m, N, nthread=self.nthread)
        self._qpos = self._batch.bind("qpos")
        self._qvel = self._batch.bind("qvel")
        self._ctrl = self._batch.bind("ctrl")
        self._warm = self._batch.bind("qacc_warmstart")
        self._warn_seen = np.zeros(N, dtype=np.int64)
        self._rec_out: dict | None = None

        q0 = np.zeros(self.nq)
        q0[2] = float(self.spawn_height(np.zeros((1, 2)))[0])
        q0[3] = 1.0
        q0[7:] = r.default_joint_pos
        self._default_qpos = q0
        self._qpos[:] = q0
        self._qvel[:] = 0.0

        _, _, emf = cfg.motor.per_joint(r.torque_limit_array)
        self._emf0 = emf
        self._emf = np.broadcast_to(emf, (N, 12)).copy()
        self._gainprm = self._batch.expand("actuator_gainprm")
        self._biasprm = self._batch.expand("actuator_biasprm")
        self._kp = np.full((N, 12), cfg.kp)
        self._kd = np.full((N, 12), cfg.kd)
        self._write_gains()
        self._targets = np.broadcast_to(r.default_joint_pos, (N, 12)).copy()
        self._write_ctrl()

        # per-substep outputs of the last step (zeros until the first step)
        self._sensor_last = np.zeros((N, m.nsensordata))
        self._contact_any = np.zeros((N, 5), dtype=bool)  # 4 feet, base; any substep
        self._tau_sq = np.zeros((N, 12))
        self._contact_valid = np.zeros(N, dtype=bool)
        self._unstable = np.zeros(N, dtype=bool)  # an instability warning rose last step
        self._friction = None  # per-world geom_friction, expanded on first set_friction

    # ------------------------------------------------------------------ properties

    @property
    def default_qpos(self) -> torch.Tensor:
        """[19]: level base at (0, 0) at ``spawn_height`` (the robot's, 0.4 m for the Go2 on
        flat ground), home joint pose."""
        return torch.from_numpy(self._default_qpos.astype(np.float32))

    @property
    def kp(self) -> torch.Tensor:
        return _t(self._kp)

    @property
    def kd(self) -> torch.Tensor:
        return _t(self._kd)

    # ------------------------------------------------------------------ terrain helpers

    def ground_height_np(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        return ground_height(self.cfg.scene, x, y)

    def ground_height(self, xy) -> torch.Tensor:
        """Terrain height [n] under xy[n, 2] (world frame; grass obstacles ignored)."""
        xy = _as_numpy(xy)
        return _t(ground_height(self.cfg.scene, xy[..., 0], xy[..., 1]))

    def spawn_height(self, xy, clearance: float = 0.0) -> torch.Tensor:
        """Base z [n] to spawn a level robot in the home pose at xy[n, 2] so that no foot
        starts below the terrain: the robot's spawn height above the ground under the base,
        raised by how much the ground under any nominal foot position rises above it."""
        xy = _as_numpy(xy)
        x, y = xy[..., 0], xy[..., 1]
        g0 = ground_height(self.cfg.scene, x, y)
        rise = np.zeros_like(g0)
        for fx, fy in self.robot.spawn_probe:
            rise = np.maximum(rise, ground_height(self.cfg.scene, x + fx, y + fy) - g0)
        return _t(g0 + self.robot.spawn_height + rise + clearance)

    # ------------------------------------------------------------------ control

    def _write_ctrl(self, ids: np.ndarray | None = None) -> None:
        if ids is None:
            motor_ctrl(self._targets, self._emf, out=self._ctrl)
        else:
            self._ctrl[ids] = motor_ctrl(self._targets[ids], self._emf[ids])

    def _write_gains(self, ids: np.ndarray | None = None) -> None:
        if ids is None:
            write_gains(self._gainprm, self._biasprm, self._kp, self._kd, self._emf)
            return
        g, b = self._gainprm[ids], self._biasprm[ids]
        write_gains(g, b, self._kp[ids], self._kd[ids], self._emf[ids])
        self._gainprm[ids], self._biasprm[ids] = g, b

    def set_pd_gains(self, kp, kd, ids=None) -> None:
        """PD gains kp[n,12] in (0, 500], kd[n,12] in [0, 50] (or broadcastable) of worlds
        ``ids`` (default: all N). They reach MuJoCo as the PD actuators' gainprm/biasprm."""
        if ids is None:
            ids_np = None
            n = self.num_worlds
        else:
            ids_np = self._ids(ids)
            n = ids_np.size
            if n == 0:
                return
        kp = np.broadcast_to(_as_numpy(kp), (n, 12))
        kd = np.broadcast_to(_as_numpy(kd), (n, 12))
        check_gains(kp, kd)
        sel = slice(None) if ids_np is None else ids_np
        self._kp[sel] = kp
        self._kd[sel] = kd
        self._write_gains(ids_np)

    def set_motor_strength(self, scale, ids=None) -> None:
        """Scale the motors of worlds ``ids`` (default all): saturation, effort limit and
        back-EMF gain by scale[n] > 0 (so the no-load speed stays), as per-world
        actuator_forcerange / jnt_actfrcrange. 1 restores the model's."""
        ids_np = np.arange(self.num_worlds) if ids is None else self._ids(ids)
        scale = np.broadcast_to(_as_numpy(scale), (ids_np.size,))
        if not np.all(np.isfinite(scale)) or np.any(scale <= 0):
            raise ValueError("motor strength scales must be finite and > 0")
        fr = self._batch.expand("actuator_forcerange")
        jr = self._batch.expand("jnt_actfrcrange")
        fr[ids_np] = self.model.actuator_forcerange[None] * scale[:, None, None]
        jr[ids_np] = self.model.jnt_actfrcrange[None] * scale[:, None, None]
        self._emf[ids_np] = self._emf0[None] * scale[:, None]
        self._write_gains(ids_np)
        self._write_ctrl(ids_np)

    def set_joint_damping(self, damping, ids=None) -> None:
        """Passive damping (N m s/rad) of the 12 leg joints of worlds ``ids`` (default all),
        damping[n] >= 0 or [n, 12], as per-world dof_damping."""
        ids_np = np.arange(self.num_worlds) if ids is None else self._ids(ids)
        d = np.broadcast_to(_as_numpy(damping).reshape(ids_np.size, -1), (ids_np.size, 12))
        if not np.all(np.isfinite(d)) or np.any(d < 0):
            raise ValueError("joint damping must be finite and >= 0")
        dd = self._batch.expand("dof_damping")
        dd[ids_np, 6:] = d

    def set_trunk_mass(self, mass, ids=None) -> None:
        """Mass (kg) of the trunk body of worlds ``ids`` (default all), mass[n] > 0, as
        per-world body_mass (inertia scaled with it); the derived constants follow
        (``Batch.set_const``)."""
        ids_np = np.arange(self.num_worlds) if ids is None else self._ids(ids)
        mass = np.broadcast_to(_as_numpy(mass), (ids_np.size,))
        if not np.all(np.isfinite(mass)) or np.any(mass <= 0):
            raise ValueError("trunk mass must be finite and > 0")
        b = self.model.body(self.robot.trunk_body).id
        bm = self._batch.expand("body_mass")
        bi = self._batch.expand("body_inertia")
        bm[ids_np, b] = mass
        bi[ids_np, b] = self.model.body_inertia[b][None] * (mass / self.model.body_mass[b])[:, None]
        self._batch.set_const(ids_np)

    def set_friction(self, mu) -> None:
        """Per-world sliding friction mu[N] > 0: every geom of world i gets sliding friction
        mu[i], so every contact in world i has mu[i] (MuJoCo takes the coefficients of the
        geom with the higher priority, else the larger). Torsional and rolling coefficients
        stay as modelled."""
        mu = np.broadcast_to(_as_numpy(mu), (self.num_worlds,))
        if not np.all(np.isfinite(mu)) or np.any(mu <= 0):
            raise ValueError("friction coefficients must be finite and > 0")
        if self._friction is None:
            self._friction = self._batch.expand("geom_friction")
        self._friction[:, :, 0] = mu[:, None]

    def set_foot_friction(self, mu) -> None:
        """Per-world sliding friction mu[N] > 0 of the four feet only (they have geom
        priority, so it is the foot-ground coefficient; other contacts keep theirs)."""
        mu = np.broadcast_to(_as_numpy(mu), (self.num_worlds,))
        if not np.all(np.isfinite(mu)) or np.any(mu <= 0):
            raise ValueError("friction coefficients must be finite and > 0")
        if self._friction is None:
            self._friction = self._batch.expand("geom_friction")
        feet = [self.model.geom(f).id for f in self.robot.foot_names]
        self._friction[:, feet, 0] = mu[:, None]

    @property
    def friction(self) -> torch.Tensor:
        """[N, ngeom, 3] per-world geom friction (the model's when never set)."""
        if self._friction is None:
            return _t(
                np.broadcast_to(
                    self.model.geom_friction, (self.num_worlds, *self.model.geom_friction.shape)
                )
            )
        return _t(self._friction)

    # ------------------------------------------------------------------ state writes

    def _ids(self, ids) -> np.ndarray:
        ids = _as_numpy(ids, np.int64).reshape(-1)
        if ids.size and (ids.min() < 0 or ids.max() >= self.num_worlds):
            raise IndexError(
                f"world ids must lie in [0, {self.num_worlds}), got {ids.min()}..{ids.max()}"
            )
        return ids

    def reset_worlds(self, ids, qpos, qvel) -> None:
        """Set qpos[n,19], qvel[n,18] of worlds ids[n]; clears their warm start; the next
        frame has contact fields False for them. The base quaternion is normalised."""
        ids = self._ids(ids)
        if ids.size == 0:
            return
        qpos = _as_numpy(qpos).reshape(ids.size, self.nq).copy()
        qvel = _as_numpy(qvel).reshape(ids.size, self.nv)
        qpos[:, 3:7] /= np.linalg.norm(qpos[:, 3:7], axis=1, keepdims=True)
        self._qpos[ids] = qpos
        self._qvel[ids] = qvel
        self._warm[ids] = 0.0
        self._targets[ids] = qpos[:, 7:19]
        self._write_ctrl(ids)
        self._contact_valid[ids] = False
        self._contact_any[ids] = False
        self._unstable[ids] = False
        self._tau_sq[ids] = 0.0
        self._sensor_last[ids] = 0.0

    def add_base_velocity(self, ids, dv) -> None:
        """Add dv[n,3] (world frame, m/s) to the base linear velocity of worlds ids[n]."""
        ids = self._ids(ids)
        if ids.size == 0:
            return
        np.add.at(self._qvel, (ids, slice(0, 3)), _as_numpy(dv).reshape(ids.size, 3))

    # ------------------------------------------------------------------ stepping

    def step(self, joint_targets) -> SimFrame:
        """Hold joint_targets[N,12] for ``decimation`` physics steps (PD by MuJoCo each step),
        or apply joint_targets[N,decimation,12], one row per physics step (used for delays
        that are not a whole number of control steps)."""
        N = self.num_worlds
        tgt = _as_numpy(joint_targets)
        control = None
        if tgt.ndim == 3:
            if tgt.shape != (N, self.decimation, 12):
                raise ValueError(
                    f"per-substep joint targets must have shape ({N}, {self.decimation}, 12), "
                    f"got {tgt.shape}"
                )
            control = motor_ctrl(tgt, self._emf[:, None, :])
            self._targets[:] = tgt[:, -1]
        else:
            self._targets[:] = tgt.reshape(N, 12)
        self._write_ctrl()
        if not self.cfg.warmstart:
            self._warm[:] = 0.0
        t0 = time.perf_counter()
        if control is None:
            out = self._batch.rollout(self.decimation, record=("sensordata",), out=self._rec_out)
        else:
            out = self._batch.rollout(
                self.decimation,
                control=control,
                control_spec=int(mujoco.mjtState.mjSTATE_CTRL),
                record=("sensordata",),
                out=self._rec_out,
            )
        self.physics_seconds += time.perf_counter() - t0
        self._rec_out = out
        sd = out["sensordata"]  # [N, decimation, nsensordata]
        self._sensor_last[:] = sd[:, -1]
        self._contact_any[:, :4] = (sd[:, :, self._s_foot] > 0.5).any(axis=1)
        self._contact_any[:, 4] = (sd[:, :, self._s_base] > 0.5).any(axis=1)
        tau = sd[:, :, self._s_tau]
        self._tau_sq[:] = np.mean(tau * tau, axis=1)
        self._contact_valid[:] = True
        warn = self._batch.warning[:, _BAD_WARNINGS, 1].astype(np.int64).sum(axis=1)
        self._unstable[:] = warn > self._warn_seen
        self._warn_seen[:] = warn
        return self.frame()

    def frame(self) -> SimFrame:
        """The current state as a SimFrame, without stepping."""
        return frame_from_state(
            torch.from_numpy(self._qpos),
            torch.from_numpy(self._qvel),
            torque=torch.from_numpy(self._sensor_last[:, self._s_tau]),
            torque_sq=torch.from_numpy(self._tau_sq),
            contact=torch.from_numpy(self._contact_any),
            contact_valid=torch.from_numpy(self._contact_valid),
            flagged=torch.from_numpy(self._unstable),
            robot=self.robot,
        )

    # ------------------------------------------------------------------ raw access

    @property
    def qpos(self) -> np.ndarray:
        """Live [N,19] view of the worlds' qpos (write through reset_worlds)."""
        return self._qpos

    @property
    def qvel(self) -> np.ndarray:
        """Live [N,18] view of the worlds' qvel."""
        return self._qvel

    def get_data(self, world: int) -> mujoco.MjData:
        """One world's MjData with mj_forward run (for rendering, debugging)."""
        d = self._batch.get_data(int(world))
        mujoco.mj_forward(self._batch.get_model(int(world)), d)
        return d

    def close(self) -> None:
        self._batch = None
