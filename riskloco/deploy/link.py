"""The deploy's side of the robot, shared by every phase (:mod:`riskloco.deploy.preflight`,
:mod:`riskloco.deploy.go`, :mod:`riskloco.deploy.control`): the DDS participant, its readers
and the ``rt/lowcmd`` writer, what the reader thread does with every ``rt/lowstate`` sample
(the remote's bytes, the velocity estimator), the newest state handed to the safety layer,
the operator's stop requests, and the ``state`` lines."""

from __future__ import annotations

import math
import time
from typing import TYPE_CHECKING, Any

import numpy as np

from riskloco.deploy import sdk
from riskloco.deploy.estimator import VelocityEstimator
from riskloco.deploy.operator import Keyboard, RemoteInput
from riskloco.deploy.safety import EventLog, SafetyLayer, tilt_from_quat

if TYPE_CHECKING:
    from riskloco.deploy.runner import DeployConfig

__all__ = ["RobotLink"]


class RobotLink:
    """The robot as the deploy sees it (DDS through :mod:`riskloco.deploy.sdk`).

    :attr:`low`, :attr:`sport`, :attr:`joy`: the readers of ``rt/lowstate``,
    ``rt/sportmodestate`` and ``rt/wirelesscontroller`` (None before :meth:`connect`);
    :attr:`estimator` runs on every ``rt/lowstate`` sample in the reader thread;
    :attr:`remote` and :attr:`keyboard` are the operator's inputs."""

    def __init__(self, cfg: DeployConfig, safety: SafetyLayer, events: EventLog):
        self.cfg = cfg
        self.safety = safety
        self.events = events
        self.remote = RemoteInput()
        self.keyboard: Keyboard | None = None
        self.estimator = VelocityEstimator(cfg.estimator)
        self.part: Any = None
        self.low: Any = None
        self.sport: Any = None
        self.send_times: list[float] = []
        self.remote_errors = 0
        self.est_rejected = 0  # rt/lowstate samples the estimator refused (invalid)
        self._est_arrival: float | None = None
        self._est_time, self._est_calls, self._est_max = 0.0, 0, 0.0
        self.fed_seq = -1  # the rt/lowstate sequence number the safety layer saw last
        self.last_state: Any = None  # that sample as a Go2State
        self._next_status = float("-inf")

    # ------------------------------------------------------------------ DDS

    def connect(self) -> None:
        """The participant, the three readers and the ``rt/lowcmd`` writer."""
        dds_ = sdk.require()
        self.part = sdk.Participant(self.cfg.domain_id, self.cfg.interface)
        self.low = self.part.reader(sdk.TOPIC_LOWSTATE, dds_.LowState_, self._on_lowstate)
        self.sport = self.part.reader(sdk.TOPIC_SPORTSTATE, dds_.SportModeState_)
        self.joy = self.part.reader(
            sdk.TOPIC_JOYSTICK, dds_.WirelessController_, self._on_wirelesscontroller
        )
        self.pub = self.part.writer(sdk.TOPIC_LOWCMD, dds_.LowCmd_)
        self.msg = sdk.new_lowcmd()

    def close(self) -> None:
        """Close the participant (its reader threads stop)."""
        if self.part is not None:
            self.part.close()

    def _on_lowstate(self, samples: list, arrival: float) -> None:
        """The reader thread, on every batch of rt/lowstate samples: the remote's bytes, then
        the estimator."""
        for msg in samples:
            try:
                self.remote.on_lowstate(msg.wireless_remote, arrival)
            except (ValueError, TypeError):
                self.remote_errors += 1
        self._estimate(samples, arrival)

    def _on_wirelesscontroller(self, samples: list, arrival: float) -> None:
        for msg in samples:
            self.remote.on_topic(msg, arrival)

    def _estimate(self, samples: list, arrival: float) -> None:
        """The estimator on every rt/lowstate sample (the reader thread calls this before the
        newest sample is handed out). A batch of n samples taken at once is spread evenly
        over the time since the previous batch (the samples carry no time the estimator can
        rely on: ``tick``'s unit differs between firmwares)."""
        t0 = time.perf_counter()
        prev = self._est_arrival
        n = len(samples)
        for i, msg in enumerate(samples):
            t = arrival if prev is None else prev + (arrival - prev) * (i + 1) / n
            st = sdk.lowstate_to_state(msg, t)
            if not (st.is_valid()[0] and np.all(np.isfinite(st.accel))):
                self.est_rejected += 1
                continue
            self.estimator.update_state(st)
        self._est_arrival = arrival
        spent = time.perf_counter() - t0
        self._est_time += spent
        self._est_calls += 1
        self._est_max = max(self._est_max, spent)

    def estimator_us(self) -> dict[str, float]:
        """The estimator's time per batch of rt/lowstate samples, decoding included (µs)."""
        return {
            "mean": 1e6 * self._est_time / max(self._est_calls, 1),
            "max": 1e6 * self._est_max,
        }

    def send(self, cmd: Any) -> float:
        """The motors' command (:class:`riskloco.deploy.safety.MotorCommand`) as ``LowCmd_``
        on rt/lowcmd; returns the time the write returned."""
        sdk.fill_lowcmd(self.msg, cmd.q, cmd.dq, cmd.kp, cmd.kd, cmd.tau)
        self.pub.write(self.msg)
        t = time.perf_counter()
        self.send_times.append(t)
        return t

    # ------------------------------------------------------------------ the state

    def feed_safety(self, now: float) -> Any:
        """The newest rt/lowstate sample to the safety layer (once each); returns it as a
        :class:`~riskloco.deploy.sdk.Go2State` (None before any)."""
        msg, arrival, seq = self.low.latest()
        if msg is None:
            return None
        if seq != self.fed_seq:
            self.fed_seq = seq
            self.last_state = sdk.lowstate_to_state(msg, arrival)
            self.safety.observe(now, self.last_state)
        return self.last_state

    def check_state_flows(self, now: float) -> None:
        """RuntimeError when rt/lowstate stopped for ``connect_timeout_s`` while waiting."""
        age = now - self.low.latest()[1]
        if age > self.cfg.connect_timeout_s:
            raise RuntimeError(
                f"{sdk.TOPIC_LOWSTATE} stopped {age:.1f} s ago while waiting (nothing was sent)"
            )

    def status(self, now: float, phase: str) -> None:
        """A ``state`` line every ``status_every_s`` (what the first-run checks look at)."""
        if now < self._next_status:
            return
        self._next_status = now + self.cfg.status_every_s
        st = self.last_state if self.fed_seq >= 0 else None
        if st is None:
            return
        w, x, y, z = np.asarray(st.quat, np.float64) / np.linalg.norm(st.quat)
        roll = math.degrees(math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y)))
        pitch = math.degrees(math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x)))))
        sm, smt, _ = self.sport.latest()
        self.events(
            "state",
            phase=phase,
            q=np.round(st.q, 2),
            roll_deg=round(roll, 1),
            pitch_deg=round(pitch, 1),
            tilt_deg=round(math.degrees(tilt_from_quat(st.quat)), 1),
            foot_force=st.foot_force,
            v_est=np.round(self.estimator.velocity_b(), 3),
            lowstate=self.low.rate_stats(),
            sportmodestate="absent" if sm is None else f"{1e3 * (now - smt):.0f} ms old",
            remote=self.remote.describe(),
        )

    # ------------------------------------------------------------------ the operator's stops

    def stop_request(self) -> str | None:
        """Who asked to stop (the remote's B, a key), or None."""
        if self.remote.stop.is_set():
            return self.remote.stop_source or "remote B"
        if self.keyboard is not None and self.keyboard.stop.is_set():
            return f"key {self.keyboard.stop_key}"
        return None

    def check_stop(self, now: float) -> bool:
        """Damping (and its first command) when the operator asked to stop during the ramp or
        the run; True if so."""
        who = self.stop_request()
        if who is None or self.safety.state not in ("ramp", "running"):
            return False
        reason = "remote_stop" if who.endswith("B") else "keyboard_stop"
        self.safety.damp(now, reason, by=who)
        self.send(self.safety.command(now))
        return True
