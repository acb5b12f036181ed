"""The Go2's base linear velocity from its IMU and leg kinematics (``--velocity-source
estimator``): the project's own estimate, for when ``rt/sportmodestate`` is not published
(as on firmware that stops it once the sport mode is released for low-level control).

Two parts, both per ``rt/lowstate`` sample (500 Hz on a Go2, 200 Hz from the sim bridge):

**Leg odometry** (:class:`Go2LegKinematics`). A foot in stance does not move in the world.
The foot is a sphere of radius r that rolls on the ground, so the point that is static is
the calf's material point at the bottom of the sphere, ``p = c + r d`` (c the sphere centre,
d the world's down direction in the base frame, from the IMU quaternion). Its velocity is
``v_base + omega x p + J(q) dq = 0`` (base frame, omega the gyro, J the leg's 3x3 Jacobian
of that point), so each stance foot measures

    v_base_b = -(J(q) dq + omega x p)

The geometry (hip, thigh and calf offsets, joint axes, foot centre and radius) is read from
the project's MJCF (:mod:`riskloco.robots.go2`), not copied; the closed-form kinematics are
checked against MuJoCo's own Jacobians in tests/deploy/test_estimator.py. A foot is in stance
when its ``foot_force`` exceeds :attr:`EstimatorConfig.contact_force`.

**Fusion** (:class:`VelocityEstimator`): a linear Kalman filter on the world-frame velocity
``v_w``. Prediction integrates the accelerometer, ``v_w += (R f_b + g) dt`` (R from the IMU
quaternion, f_b the specific force, g = (0, 0, -9.81)); the update takes the mean of the
stance feet's measurements rotated into the world, with variance ``leg_noise^2 / n``. With
isotropic noise the covariance stays a multiple of the identity, so the filter is three
scalar filters that share one gain. A stance foot whose measurement lies further than
``gate + 3 sigma`` from the prediction (a slipping foot) is left out of that update; when
every stance foot fails the gate they are all used (the prediction is then the likelier to
be wrong). Without a stance foot (a flight phase) the prediction runs alone; after
``lifted_s`` without one (the robot lifted, or hung in a harness) the estimate decays to
zero, so an accelerometer bias does not integrate without bound. The output is
``v_b = R^T v_w``, the velocity of the base frame's origin (the IMU site of the model), the
quantity the policy was trained on.

Not modelled: accelerometer bias (with the legs updating the filter at every sample, a bias
b shifts the estimate by about b dt / K: 0.1 m/s^2 gives under 0.01 m/s at the chosen
gains, see docs/deploy.md), the IMU's lever arm to the base origin, and feet that slip
together.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass
from typing import Annotated, Any

import numpy as np

from riskloco.domains import Checked, Real

__all__ = [
    "EstimatorConfig",
    "Go2LegKinematics",
    "VelocityEstimator",
    "GRAVITY",
    "quat_to_matrix",
]

GRAVITY = 9.81
"""m/s^2 (the sim bridge's accelerometer uses the same value)."""

_SDK_LEGS = ("FR", "FL", "RR", "RL")


_AT_LEAST_0 = Real(0.0)
_ABOVE_0 = Real(0.0, lo_open=True)


@dataclass(frozen=True)
class EstimatorConfig(Checked):
    """The base-velocity estimator's parameters (see docs/deploy.md for how each was set). A
    checked config: every field declares its domain (finite, >= 0 or > 0)."""

    contact_force: Annotated[float, _AT_LEAST_0] = 20.0
    """A foot whose rt/lowstate foot_force exceeds this counts as in stance (raw units; the
    sim bridge reports a stance foot's share of the weight, >= 37 N; on a Go2 check the
    recorded foot_force with a leg lifted)."""
    leg_noise: Annotated[float, _ABOVE_0] = 0.2
    """Standard deviation of one stance foot's velocity measurement (m/s)."""
    accel_noise: Annotated[float, _ABOVE_0] = 0.5
    """Velocity random walk of the accelerometer integration ((m/s)/sqrt(s)): sensor noise,
    tilt error and vibration together."""
    gate: Annotated[float, _AT_LEAST_0] = 0.25
    """A stance foot further than this plus 3 sigma from the prediction is not used (m/s)."""
    rolling_contact: bool = True
    """Take the static point at the bottom of the rolling foot sphere (True) or at its
    centre (False)."""
    max_dt: Annotated[float, _ABOVE_0] = 0.05
    """A gap between samples longer than this (s) is not integrated (the covariance grows)."""
    lifted_s: Annotated[float, _ABOVE_0] = 0.3
    """No foot in stance for longer than this (s; a trot's flight phase is under 0.1 s): the
    robot is taken to be lifted or hung, and the estimate decays to zero."""
    lifted_tau_s: Annotated[float, _ABOVE_0] = 0.2
    """Time constant of that decay (s), so an accelerometer bias cannot integrate without
    bound while no foot touches the ground."""


def quat_to_matrix(quat: Any) -> np.ndarray:
    """The rotation matrix [3, 3] of a (w, x, y, z) quaternion (normalised here)."""
    w, x, y, z = (float(a) for a in quat)
    n = math.sqrt(w * w + x * x + y * y + z * z) or 1.0
    w, x, y, z = w / n, x / n, y / n, z / n
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


class Go2LegKinematics:
    """Closed-form kinematics of the Go2's legs in the base frame, in SDK order (FR, FL, RR,
    RL; joints hip, thigh, calf), from the project's MJCF.

    Each leg: the hip joint turns about the base's x axis at the hip offset; the thigh body
    sits at a y offset in the hip frame and turns about y; the calf sits at a z offset in the
    thigh frame and turns about y; the foot sphere's centre is at an offset in the calf
    frame. The constructor reads these offsets from the compiled model and refuses a model
    whose body frames are rotated or whose joint axes differ (the closed form would no longer
    hold).
    """

    def __init__(self, model: Any = None):
        import mujoco

        if model is None:
            from riskloco.robots.go2 import load_model

            model = load_model("fast")
        hip, thigh, calf, foot, radius = [], [], [], [], []
        for leg in _SDK_LEGS:
            for part, axis, sink in (
                ("hip", (1.0, 0.0, 0.0), hip),
                ("thigh", (0.0, 1.0, 0.0), thigh),
                ("calf", (0.0, 1.0, 0.0), calf),
            ):
                b = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f"{leg}_{part}")
                j = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, f"{leg}_{part}_joint")
                if b < 0 or j < 0:
                    raise ValueError(f"the Go2 model has no body/joint {leg}_{part}")
                if not np.allclose(model.body_quat[b], [1, 0, 0, 0], atol=1e-9):
                    raise ValueError(
                        f"body {leg}_{part} is rotated: the closed form needs identity"
                    )
                if not np.allclose(model.jnt_axis[j], axis, atol=1e-9):
                    raise ValueError(f"joint {leg}_{part}_joint axis {model.jnt_axis[j]} != {axis}")
                if not np.allclose(model.jnt_pos[j], 0.0, atol=1e-12):
                    raise ValueError(f"joint {leg}_{part}_joint is offset from its body frame")
                sink.append(np.array(model.body_pos[b], np.float64))
            g = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, leg)
            if g < 0:
                raise ValueError(f"the Go2 model has no foot geom {leg}")
            foot.append(np.array(model.geom_pos[g], np.float64))
            radius.append(float(model.geom_size[g, 0]))
        self.hip = np.array(hip)  # [4, 3] hip joint origin, base frame
        self.thigh = np.array(thigh)  # [4, 3] thigh origin in the hip frame
        self.calf = np.array(calf)  # [4, 3] calf origin in the thigh frame
        self.foot = np.array(foot)  # [4, 3] foot sphere centre in the calf frame
        self.radius = np.array(radius)  # [4] foot sphere radius
        self._hip = [tuple(map(float, x)) for x in self.hip]
        self._thigh = [tuple(map(float, x)) for x in self.thigh]
        self._calf = [tuple(map(float, x)) for x in self.calf]
        self._foot = [tuple(map(float, x)) for x in self.foot]
        self._radius = [float(x) for x in self.radius]

    def forward(
        self, q: np.ndarray, dq: np.ndarray, down_b: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Points, their velocities relative to the base, and their Jacobians.

        q, dq: [12] joint positions and velocities in SDK order. down_b: [3] the world's
        down direction in the base frame (the projected gravity) for the rolling contact
        point ``centre + r down_b``; None: the sphere centres.

        Returns ``p`` [4, 3] (base frame), ``v`` [4, 3] = ``J dq`` (the velocity of the calf's
        material point at ``p`` relative to the base, base frame) and ``J`` [4, 3, 3]
        (column k: the point's velocity per unit rate of the leg's joint k).
        """
        p, J = self._legs(np.asarray(q, np.float64).reshape(12).tolist(), down_b)
        P = np.array(p).reshape(4, 3)
        Jm = np.array(J).reshape(4, 3, 3).transpose(0, 2, 1)  # rows were columns
        v = np.einsum("lij,lj->li", Jm, np.asarray(dq, np.float64).reshape(4, 3))
        return P, v, Jm

    def _legs(self, q: list[float], down_b: Any) -> tuple[list[float], list[float]]:
        """Plain-float kinematics (a few hundred float operations; numpy's per-call overhead
        on [4, 3] arrays cost 10x more): contact points [12] and, per leg, the Jacobian's
        three columns [4 x 9]."""
        dx = dy = dz = 0.0
        if down_b is not None:
            dx, dy, dz = (float(a) for a in down_b)
        p_out: list[float] = []
        j_out: list[float] = []
        for leg in range(4):
            hx, hy, hz = self._hip[leg]
            tx, ty, tz = self._thigh[leg]
            kx, ky, kz = self._calf[leg]
            fx, fy, fz = self._foot[leg]
            r = self._radius[leg]
            qh, qt, qc = q[3 * leg], q[3 * leg + 1], q[3 * leg + 2]
            ch, sh = math.cos(qh), math.sin(qh)
            ct, st = math.cos(qt), math.sin(qt)
            c12, s12 = math.cos(qt + qc), math.sin(qt + qc)
            # calf origin and foot centre in the hip frame (before the hip's rotation)
            ox = tx + ct * kx + st * kz
            oy = ty + ky
            oz = tz - st * kx + ct * kz
            px = ox + c12 * fx + s12 * fz
            py = oy + fy
            pz = oz - s12 * fx + c12 * fz
            # about x by qh, plus the hip offset: base frame
            Px = px + hx + r * dx
            Py = ch * py - sh * pz + hy + r * dy
            Pz = sh * py + ch * pz + hz + r * dz
            Ox, Oy, Oz = ox + hx, ch * oy - sh * oz + hy, sh * oy + ch * oz + hz
            Tx, Ty, Tz = tx + hx, ch * ty - sh * tz + hy, sh * ty + ch * tz + hz
            # columns: x_hat x (P - hip); a x (P - thigh); a x (P - calf), a = (0, ch, sh)
            ry, rz = Py - hy, Pz - hz
            ux, uy, uz = Px - Tx, Py - Ty, Pz - Tz
            wx, wy, wz = Px - Ox, Py - Oy, Pz - Oz
            p_out += (Px, Py, Pz)
            j_out += (
                0.0, -rz, ry,
                ch * uz - sh * uy, sh * ux, -ch * ux,
                ch * wz - sh * wy, sh * wx, -ch * wx,
            )  # fmt: skip
        return p_out, j_out

    def base_velocity(
        self, q: np.ndarray, dq: np.ndarray, gyro: np.ndarray, down_b: np.ndarray | None = None
    ) -> np.ndarray:
        """[4, 3]: per leg, the base velocity (base frame) if that foot's contact point is
        static in the world: ``-(J dq + omega x p)``."""
        return np.array(self._leg_velocities(q, dq, gyro, down_b))

    def _leg_velocities(
        self, q: Any, dq: Any, gyro: Any, down_b: Any
    ) -> list[tuple[float, float, float]]:
        p, J = self._legs(np.asarray(q, np.float64).reshape(12).tolist(), down_b)
        d = np.asarray(dq, np.float64).reshape(12).tolist()
        w0, w1, w2 = (float(a) for a in gyro)
        out = []
        for leg in range(4):
            a, b, c = d[3 * leg], d[3 * leg + 1], d[3 * leg + 2]
            j = J[9 * leg : 9 * leg + 9]
            x, y, z = p[3 * leg], p[3 * leg + 1], p[3 * leg + 2]
            out.append(
                (
                    -(a * j[0] + b * j[3] + c * j[6] + w1 * z - w2 * y),
                    -(a * j[1] + b * j[4] + c * j[7] + w2 * x - w0 * z),
                    -(a * j[2] + b * j[5] + c * j[8] + w0 * y - w1 * x),
                )
            )
        return out


class VelocityEstimator:
    """Leg odometry fused with the accelerometer (see the module docstring).

    :meth:`update` takes one ``rt/lowstate`` sample's arrays; :meth:`velocity_b` returns the
    latest estimate. Both are safe to call from different threads (the deploy runs
    :meth:`update` in the DDS reader thread at the state rate and reads the estimate at
    50 Hz). Not vectorised over robots: one robot, a few dozen small numpy operations per
    sample (``python -m riskloco.deploy.estimator_bench`` prints the time per call).
    """

    def __init__(self, cfg: EstimatorConfig | None = None, kin: Go2LegKinematics | None = None):
        self.cfg = cfg or EstimatorConfig()
        self.kin = kin or Go2LegKinematics()
        self._lock = threading.Lock()
        self.reset()

    def reset(self) -> None:
        """Forget everything: velocity 0 with a variance of 1 (m/s)^2."""
        with self._lock:
            self._vw = [0.0, 0.0, 0.0]
            self.p = 1.0
            self.t: float | None = None
            self.v_b = [0.0, 0.0, 0.0]
            self.contact = [False] * 4
            self.used = [False] * 4
            self.updates = 0
            self.flight_updates = 0
            self._airborne = 0.0
            self.gated = 0

    def update(
        self,
        t: float,
        q: np.ndarray,
        dq: np.ndarray,
        quat: np.ndarray,
        gyro: np.ndarray,
        accel: np.ndarray,
        foot_force: np.ndarray,
    ) -> np.ndarray:
        """One sample at time ``t`` (s, any monotonic clock): q, dq [12] SDK order; quat [4]
        (w, x, y, z) base to world; gyro [3] rad/s and accel [3] m/s^2 in the base frame;
        foot_force [4] FR, FL, RR, RL. Returns the base velocity [3] in the base frame."""
        cfg = self.cfg
        w, x, y, z = (float(a) for a in quat)
        n = math.sqrt(w * w + x * x + y * y + z * z) or 1.0
        w, x, y, z = w / n, x / n, y / n, z / n
        R = (
            (1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)),
            (2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)),
            (2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)),
        )
        ff = np.asarray(foot_force, np.float64).reshape(4).tolist()
        contact = [f > cfg.contact_force for f in ff]
        # the legs' measurements first (no lock needed: pure functions of the sample)
        legs_b = None
        if any(contact):
            down = (-R[2][0], -R[2][1], -R[2][2]) if cfg.rolling_contact else None  # R^T (0,0,-1)
            legs_b = self.kin._leg_velocities(q, dq, gyro, down)
        f0, f1, f2 = (float(a) for a in accel)
        with self._lock:
            vw = self._vw
            # predict: v_w += (R f_b + g) dt
            if self.t is not None:
                dt = float(t) - self.t
                if 0.0 < dt <= cfg.max_dt:
                    for i in range(3):
                        vw[i] += (R[i][0] * f0 + R[i][1] * f1 + R[i][2] * f2) * dt
                    vw[2] -= GRAVITY * dt
                    self.p += cfg.accel_noise**2 * dt
                elif dt > cfg.max_dt:
                    self.p += cfg.accel_noise**2 * cfg.max_dt
                if legs_b is None and 0.0 < dt <= cfg.max_dt:
                    self._airborne += dt
                    if self._airborne > cfg.lifted_s:  # lifted or hung: decay to zero
                        f = math.exp(-dt / cfg.lifted_tau_s)
                        vw[0], vw[1], vw[2] = vw[0] * f, vw[1] * f, vw[2] * f
            if legs_b is not None:
                self._airborne = 0.0
            self.t = float(t)
            # the prediction in the base frame, R^T v_w
            pb = [R[0][i] * vw[0] + R[1][i] * vw[1] + R[2][i] * vw[2] for i in range(3)]
            used = [False] * 4
            if legs_b is not None:
                self._correct(legs_b, contact, R, vw, pb, used)
            else:
                self.flight_updates += 1
            self.v_b = pb
            self.contact = contact
            self.used = used
            self.updates += 1
            return np.array(pb)

    def _correct(
        self,
        legs_b: Any,
        contact: list[bool],
        R: tuple[tuple[float, float, float], ...],
        vw: list[float],
        pb: list[float],
        used: list[bool],
    ) -> None:
        """The update with the stance legs' velocities ``legs_b`` (base frame), the lock
        held: the feet within the gate of the prediction ``pb`` (all stance feet when none
        is) correct ``vw`` and ``pb`` in place and are marked in ``used``."""
        cfg = self.cfg
        r1 = cfg.leg_noise**2
        limit = cfg.gate + 3.0 * math.sqrt(self.p + r1)
        stance = [k for k in range(4) if contact[k]]
        ok = [
            k
            for k in stance
            if math.dist(legs_b[k], pb) <= limit  # a slipping foot fails this
        ]
        self.gated += len(stance) - len(ok)
        if not ok:  # every stance foot off the prediction: trust the feet
            ok = stance
        m = len(ok)
        zb = [sum(legs_b[k][i] for k in ok) / m for i in range(3)]
        gain = self.p / (self.p + r1 / m)
        innov = [zb[i] - pb[i] for i in range(3)]
        for i in range(3):  # v_w += K R (z_b - R^T v_w)
            vw[i] += gain * (R[i][0] * innov[0] + R[i][1] * innov[1] + R[i][2] * innov[2])
            pb[i] += gain * innov[i]
        self.p = (1.0 - gain) * self.p
        for k in ok:
            used[k] = True

    def update_state(self, state: Any, t: float | None = None) -> np.ndarray:
        """:meth:`update` from a :class:`riskloco.deploy.sdk.Go2State` (time: its arrival
        unless ``t`` is given)."""
        return self.update(
            state.arrival if t is None else t,
            state.q,
            state.dq,
            state.quat,
            state.gyro,
            state.accel,
            state.foot_force,
        )

    def velocity_b(self) -> np.ndarray:
        """The latest estimate [3], base frame (zeros before the first sample)."""
        with self._lock:
            return np.array(self.v_b)

    @property
    def v_w(self) -> np.ndarray:
        """The filter's state [3]: the base velocity in the world frame."""
        with self._lock:
            return np.array(self._vw)

    def snapshot(self) -> dict[str, Any]:
        """The latest estimate with its standard deviation and the contact flags."""
        with self._lock:
            return {
                "v_b": np.array(self.v_b),
                "std": math.sqrt(self.p),
                "contact": np.array(self.contact),
                "used": np.array(self.used),
                "updates": self.updates,
            }
