"""The safety layer between a policy and the Go2's motors (pure logic: no DDS, no clock).

:class:`SafetyLayer` decides, at every control tick, what the motors get. Its states:

``waiting``  before the operator's go (:meth:`SafetyLayer.start_ramp`): **nothing is sent**.
             Valid states are taken (the first one is logged) but start nothing.
``ramp``     from the joint positions of the newest valid state at the go to the home pose,
             linearly over ``ramp_s`` (>= 2 s), with the policy's PD gains.
``running``  the policy's joint targets, clamped (below).
``damping``  latched: ``kp = 0``, ``kd = damping_kd`` on every joint, zero feed-forward. The
             robot sinks slowly to the ground. Entered on: the watchdog (no valid state for
             ``watchdog_s``), excessive tilt (``max_tilt_rad``), an exception, a signal
             (SIGINT, SIGTERM, SIGHUP, SIGQUIT, SIGTSTP), the remote's B, a stop key, the end
             of the run. Never left.

Clamps, on every position target sent (ramp and running):

* joint limits: the target stays ``joint_margin`` inside the Go2's joint range;
* torque: the PD torque the target asks for at the measured state,
  ``kp (q_target - q) - kd dq`` (``dq`` target 0, no feed-forward), stays within
  ``torque_fraction`` x the motor's limit (23.7 / 23.7 / 45.43 N m), by moving the target.
  The motors' own limits still apply; this clamp keeps the command within them.

Every event (state changes, the first clamp of each kind and a count per second after it,
invalid states, the reason for damping) goes to the :class:`EventLog`.
"""

from __future__ import annotations

import json
import logging
import math
import os
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Annotated, Any

import numpy as np

from riskloco.deploy.robot import SDK_FROM_MODEL as _SDK_FROM_MODEL
from riskloco.deploy.robot import SDK_JOINT_NAMES as _SDK_NAMES
from riskloco.domains import Checked, Real
from riskloco.robots.go2 import DEFAULT_JOINT_POS, JOINT_RANGES, TORQUE_LIMITS

__all__ = [
    "SafetyConfig",
    "MotorCommand",
    "EventLog",
    "SafetyLayer",
    "SDK_JOINT_RANGES",
    "SDK_TORQUE_LIMITS",
    "SDK_HOME_POS",
    "tilt_from_quat",
]

SDK_JOINT_RANGES = JOINT_RANGES[_SDK_FROM_MODEL]
"""[12, 2] joint position limits (rad), SDK order."""
SDK_TORQUE_LIMITS = TORQUE_LIMITS[_SDK_FROM_MODEL]
"""[12] motor torque limits (N m), SDK order."""
SDK_HOME_POS = DEFAULT_JOINT_POS[_SDK_FROM_MODEL]
"""[12] the training's home pose, SDK order."""

log = logging.getLogger("riskloco.deploy")


@dataclass(frozen=True)
class SafetyConfig(Checked):
    """Limits of the safety layer (a checked config: every field declares its domain, checked
    at construction)."""

    ramp_s: Annotated[float, Real(2.0)] = 2.0
    """Duration of the start-up ramp from the first measured pose to the home pose (s, >= 2)."""
    watchdog_s: Annotated[float, Real(0.0, 0.5, lo_open=True)] = 0.05
    """Damping when no valid state has arrived for this long (s, in (0, 0.5])."""
    max_tilt_rad: Annotated[float, Real(0.0, math.pi / 2, lo_open=True, hi_open=True)] = 0.8
    """Damping when the base tilts more than this from upright (rad, in (0, pi/2); training
    ends episodes at 1.0)."""
    joint_margin: Annotated[float, Real(0.0, 0.5, hi_open=True)] = 0.05
    """Targets stay this far inside the joint range (rad, in [0, 0.5))."""
    torque_fraction: Annotated[float, Real(0.0, 1.0, lo_open=True)] = 1.0
    """The PD torque a target asks for stays within this fraction of the motor limit (in
    (0, 1])."""
    damping_kd: Annotated[float, Real(0.0, 20.0, lo_open=True)] = 5.0
    """kd of damping mode (N m s/rad, kp = 0; in (0, 20])."""


@dataclass
class MotorCommand:
    """What the 12 motors get (SDK order): ``tau = tau_ff + kp (q - q_m) + kd (dq - dq_m)``."""

    q: np.ndarray
    dq: np.ndarray
    kp: np.ndarray
    kd: np.ndarray
    tau: np.ndarray
    state: str  # the safety state that produced it

    @property
    def is_damping(self) -> bool:
        return bool(np.all(self.kp == 0.0) and np.all(self.kd > 0.0))


class EventLog:
    """Events as JSON lines (``{"t": wall time, "mono": perf_counter, "event": name, ...}``)
    appended and flushed one by one, so a crash of the program keeps every event before it
    (fsync'd at :meth:`close`); also sent to the ``riskloco.deploy`` logger, and kept in
    :attr:`events`."""

    def __init__(self, path: str | Path | None = None, echo: bool = True):
        self.events: list[dict[str, Any]] = []
        self.path = Path(path) if path is not None else None
        self.echo = echo
        self._f = None
        if self.path is not None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._f = open(self.path, "a", encoding="utf-8")  # noqa: SIM115

    def __call__(self, event: str, **data: Any) -> dict[str, Any]:
        rec = {"t": time.time(), "mono": time.perf_counter(), "event": event, **data}
        self.events.append(rec)
        if self._f is not None:
            # flushed, not fsync'd: an fsync here took up to 60 ms on a busy disk, in the
            # path between a watchdog and the damping command (fsync'd at close instead)
            self._f.write(json.dumps(rec, default=_jsonable) + "\n")
            self._f.flush()
        if self.echo:
            extra = " ".join(f"{k}={_short(v)}" for k, v in data.items())
            log.warning("%s %s", event, extra) if event in _LOUD else log.info(
                "%s %s", event, extra
            )
        return rec

    def named(self, event: str) -> list[dict[str, Any]]:
        return [e for e in self.events if e["event"] == event]

    def close(self) -> None:
        if self._f is not None:
            self._f.flush()
            os.fsync(self._f.fileno())
            self._f.close()
            self._f = None


_LOUD = {
    "damping",
    "watchdog",
    "tilt",
    "exception",
    "interrupt",
    "invalid_state",
    "clamp",
    "refused",
    "signal_ignored",
    "waiting_for_go",
}


def _jsonable(x: Any) -> Any:
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, np.generic):
        return x.item()
    return str(x)


def _short(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, np.ndarray | list | tuple):
        try:
            return "[" + ",".join(f"{float(x):.3g}" for x in np.ravel(v)) + "]"
        except (TypeError, ValueError):
            return "[" + ",".join(str(x) for x in np.ravel(v)) + "]"
    if isinstance(v, dict):
        if len(v) <= 6 and not any(isinstance(x, dict) for x in v.values()):
            return "{" + ", ".join(f"{k}: {_short(x)}" for k, x in v.items()) + "}"
        return "{...}"
    return str(v)


def tilt_from_quat(quat: np.ndarray) -> float:
    """Angle (rad) between the base's z axis and the world's, from a (w, x, y, z) quaternion."""
    w, x, y, z = (float(v) for v in np.asarray(quat, dtype=np.float64) / np.linalg.norm(quat))
    cz = 1.0 - 2.0 * (x * x + y * y)  # world z of the base z axis
    return math.acos(max(-1.0, min(1.0, cz)))


class SafetyLayer:
    """State machine and clamps (see the module docstring). Times are seconds on any
    monotonic clock the caller uses for both ``now`` and the states' arrival times.

    Args:
        kp, kd: the policy's PD gains (scalars or [12], SDK order).
        config: limits.
        events: where events go.
    """

    def __init__(
        self, kp: Any, kd: Any, config: SafetyConfig | None = None, events: EventLog | None = None
    ):
        self.cfg = config or SafetyConfig()
        self.kp = np.broadcast_to(np.asarray(kp, np.float64), (12,)).copy()
        self.kd = np.broadcast_to(np.asarray(kd, np.float64), (12,)).copy()
        if np.any(self.kp <= 0) or np.any(self.kd < 0):
            raise ValueError(f"policy gains must have kp > 0 and kd >= 0, got kp={kp}, kd={kd}")
        self.events = events if events is not None else EventLog(echo=False)
        self.state = "waiting"
        self.damping_reason: str | None = None
        self.ramp_start_t: float | None = None
        self.q_start: np.ndarray | None = None
        self.last_state_t: float = float("-inf")
        self.last_q: np.ndarray | None = None
        self.clamp_counts = {"joint_limit": 0, "torque": 0}
        self._clamp_window: dict[str, tuple[float, int]] = {}
        self._invalid = 0
        m = self.cfg.joint_margin
        self.q_lo = SDK_JOINT_RANGES[:, 0] + m
        self.q_hi = SDK_JOINT_RANGES[:, 1] - m
        self.tau_max = SDK_TORQUE_LIMITS * self.cfg.torque_fraction

    # ------------------------------------------------------------------ inputs

    def observe(self, now: float, state: Any) -> bool:
        """Take a state (a :class:`~riskloco.deploy.sdk.Go2State`); returns False (and logs
        it) when it is invalid, in which case it does not feed the watchdog."""
        ok, why = state.is_valid()
        if not ok:
            self._invalid += 1
            if self._invalid == 1 or self._invalid % 50 == 0:
                self.events("invalid_state", reason=why, count=self._invalid)
            return False
        first = self.last_q is None
        self.last_state_t = float(state.arrival)
        self.last_q = np.asarray(state.q, np.float64).copy()
        self._last_dq = np.asarray(state.dq, np.float64).copy()
        if first:
            self.events("first_state", q=self.last_q, tick=int(getattr(state, "tick", 0)))
        if self.state in ("ramp", "running"):
            tilt = tilt_from_quat(state.quat)
            if tilt > self.cfg.max_tilt_rad:
                self.damp(now, "tilt", tilt_rad=tilt, limit_rad=self.cfg.max_tilt_rad)
        return True

    def start_ramp(self, now: float) -> None:
        """The operator's go: the ramp starts from the newest valid state's joint positions.
        Raises RuntimeError (nothing is sent) unless the layer is waiting and that state is
        younger than ``watchdog_s``."""
        if self.state != "waiting":
            raise RuntimeError(f"the ramp starts only from waiting, not from {self.state}")
        if self.last_q is None or now - self.last_state_t > self.cfg.watchdog_s:
            age = now - self.last_state_t
            raise RuntimeError(
                f"no valid state younger than {1e3 * self.cfg.watchdog_s:.0f} ms at the go "
                f"(newest: {1e3 * age:.0f} ms old); nothing was sent"
            )
        self.q_start = self.last_q.copy()
        self.ramp_start_t = now
        self.state = "ramp"
        self.events("ramp_start", duration_s=self.cfg.ramp_s, q=self.q_start, target=SDK_HOME_POS)

    @property
    def sent_anything(self) -> bool:
        """True once the ramp started (a command may have gone out)."""
        return self.ramp_start_t is not None

    def check_watchdog(self, now: float) -> bool:
        """Switch to damping when the newest valid state is older than ``watchdog_s``; True
        if the layer is (now) damping for that reason."""
        if self.state in ("ramp", "running") and now - self.last_state_t > self.cfg.watchdog_s:
            self.damp(
                now, "watchdog", state_age_s=now - self.last_state_t, limit_s=self.cfg.watchdog_s
            )
        return self.state == "damping" and self.damping_reason == "watchdog"

    def damp(self, now: float, reason: str, **data: Any) -> None:
        """Latch damping mode (idempotent: the first reason is kept)."""
        if self.state == "damping":
            return
        prev = self.state
        self.state = "damping"
        self.damping_reason = reason
        if reason in ("watchdog", "tilt", "exception", "interrupt"):
            self.events(reason, **data)
        self.events("damping", reason=reason, previous=prev, kd=self.cfg.damping_kd, **data)

    @property
    def ramp_done(self) -> bool:
        return self.state == "running"

    def ramp_fraction(self, now: float) -> float:
        if self.ramp_start_t is None:
            return 0.0
        return min(1.0, max(0.0, (now - self.ramp_start_t) / self.cfg.ramp_s))

    # ------------------------------------------------------------------ output

    def command(self, now: float, policy_target: np.ndarray | None = None) -> MotorCommand | None:
        """The command for this tick: None while waiting (send nothing); the ramp's target
        until it ends (then the state becomes ``running``); ``policy_target`` (SDK order,
        required when running) clamped; damping when latched."""
        z = np.zeros(12)
        if self.state == "waiting":
            return None
        if self.state == "damping":
            q = self.last_q if self.last_q is not None else z
            return MotorCommand(
                q.copy(), z, z.copy(), np.full(12, self.cfg.damping_kd), z.copy(), "damping"
            )
        if self.state == "ramp":
            s = self.ramp_fraction(now)
            target = (1.0 - s) * self.q_start + s * SDK_HOME_POS
            if s >= 1.0:
                self.state = "running"
                self.events("ramp_done", q=self.last_q)
            cmd_state = "ramp"
        else:
            if policy_target is None:
                raise ValueError("running needs a policy target")
            target = np.asarray(policy_target, np.float64).reshape(12)
            cmd_state = "running"
        target = self.clamp(now, target)
        return MotorCommand(target, z, self.kp.copy(), self.kd.copy(), z.copy(), cmd_state)

    def clamp(self, now: float, target: np.ndarray) -> np.ndarray:
        """Joint-limit then torque clamp of a position target [12] (SDK order)."""
        if not np.all(np.isfinite(target)):
            raise ValueError(f"non-finite joint target {target}")
        t1 = np.clip(target, self.q_lo, self.q_hi)
        if np.any(t1 != target):
            self._count_clamp(now, "joint_limit", np.flatnonzero(t1 != target))
        q, dq = self.last_q, self._last_dq
        # kp (t - q) - kd dq in [-tau_max, tau_max]
        lo = q + (-self.tau_max + self.kd * dq) / self.kp
        hi = q + (self.tau_max + self.kd * dq) / self.kp
        t2 = np.clip(t1, lo, hi)
        if np.any(t2 != t1):
            self._count_clamp(now, "torque", np.flatnonzero(t2 != t1))
        return t2

    def _count_clamp(self, now: float, kind: str, joints: np.ndarray) -> None:
        self.clamp_counts[kind] += 1
        start, n = self._clamp_window.get(kind, (float("-inf"), 0))
        if now - start >= 1.0:  # the first clamp of a kind, then at most one event a second
            self.events(
                "clamp",
                kind=kind,
                joints=[_SDK_NAMES[j] for j in joints],
                ticks_since_last=n,
                total=self.clamp_counts[kind],
            )
            self._clamp_window[kind] = (now, 0)
        else:
            self._clamp_window[kind] = (start, n + 1)

    def summary(self) -> dict[str, Any]:
        return {
            "state": self.state,
            "damping_reason": self.damping_reason,
            "clamps": dict(self.clamp_counts),
            "invalid_states": self._invalid,
            "config": asdict(self.cfg),
        }
