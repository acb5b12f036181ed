"""The whole ``Deployer.run`` without DDS: the SDK's boundary (participant, readers, writer,
motion switcher, ``LowCmd_``) replaced by a fake robot standing still in the home pose that
publishes ``rt/lowstate`` at 500 Hz from a thread of its own, as the DDS reader does. The
pre-flight checks, the operator's goes, the tick pipeline, the bandit's blocks, the damping
hold and the recorder run as they do on the robot (the DDS tests in test_loopback.py run
them against the sim bridge when the robot extra is installed)."""

from __future__ import annotations

import threading
import time
from types import SimpleNamespace

import numpy as np
import pytest

from riskloco.deploy import sdk
from riskloco.deploy.dds import LatestSample
from riskloco.deploy.runner import DeployConfig, Deployer, DeployRefused, LoadedPolicy
from riskloco.deploy.safety import SDK_HOME_POS, EventLog, SafetyConfig

_REMOTE = [0] * 40  # the remote's bytes in LowState_ (all zero: no remote)


def _lowstate(tick: int) -> SimpleNamespace:
    """A ``LowState_`` of a Go2 standing still in the home pose (what lowstate_to_state reads)."""
    motors = [SimpleNamespace(q=float(q), dq=0.0, tau_est=0.0) for q in SDK_HOME_POS]
    imu = SimpleNamespace(
        quaternion=[1.0, 0.0, 0.0, 0.0], gyroscope=[0.0] * 3, accelerometer=[0.0, 0.0, 9.81]
    )
    return SimpleNamespace(
        motor_state=motors, imu_state=imu, foot_force=[30.0] * 4, tick=tick,
        wireless_remote=list(_REMOTE),
    )  # fmt: skip


class _Reader(LatestSample):
    """:class:`riskloco.deploy.sdk.LatestReader` without DDS; ``rate_hz`` > 0 publishes
    :func:`_lowstate` from a thread, through the hook first (:meth:`LatestSample.deliver`)."""

    def __init__(self, on_samples=None, rate_hz: float = 0.0):
        super().__init__(on_samples)
        self._stop = threading.Event()
        self._thread = None
        if rate_hz > 0:
            self._thread = threading.Thread(target=self._run, args=(rate_hz,), daemon=True)
            self._thread.start()

    def _run(self, rate_hz: float) -> None:
        while not self._stop.wait(1.0 / rate_hz):
            self.deliver([_lowstate(self.seq)], time.perf_counter())

    def rate_stats(self) -> dict[str, float]:
        return {"samples": self.seq, "rate_hz": 500.0, "max_gap_ms": 0.0}

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(1.0)


class _Writer:
    def __init__(self):
        self.cmds: list[dict[str, np.ndarray]] = []

    def write(self, msg) -> None:
        self.cmds.append(dict(msg.arrays))


class _Robot:
    """The fake SDK boundary: what the deploy sent (:attr:`writer`), the motion switcher's
    mode (``mode``: the built-in controller's name until ``releases_after`` ReleaseMode calls)."""

    def __init__(self, mode: str = "", releases_after: int = 1):
        self.mode, self.releases_after, self.releases = mode, releases_after, 0
        self.writer = _Writer()
        self.readers: list[_Reader] = []
        self.closed = False
        robot = self

        class Participant:
            def __init__(self, domain_id, interface):
                pass

            def reader(self, name, msg_type, on_samples=None):
                r = _Reader(on_samples, 500.0 if name == sdk.TOPIC_LOWSTATE else 0.0)
                robot.readers.append(r)
                return r

            def writer(self, name, msg_type):
                assert name == sdk.TOPIC_LOWCMD
                return robot.writer

            def close(self):
                robot.closed = True
                for r in robot.readers:
                    r.close()

        class MotionSwitcher:
            def __init__(self, part):
                pass

            def check_mode(self, timeout=3.0):
                return ("", robot.mode)

            def stand_down(self, timeout=1.0):
                return 0

            def release_mode(self, timeout=3.0):
                robot.releases += 1
                if robot.releases >= robot.releases_after:
                    robot.mode = ""
                return 0

        self.Participant, self.MotionSwitcher = Participant, MotionSwitcher

    def patch(self, monkeypatch) -> None:
        types = SimpleNamespace(
            LowState_=object, SportModeState_=object, WirelessController_=object, LowCmd_=object
        )
        monkeypatch.setattr(sdk, "require", lambda: types)
        monkeypatch.setattr(sdk, "Participant", self.Participant)
        monkeypatch.setattr(sdk, "MotionSwitcher", self.MotionSwitcher)
        monkeypatch.setattr(sdk, "new_lowcmd", lambda: SimpleNamespace(arrays={}))

        def fill(msg, q, dq, kp, kd, tau, mode=sdk.MODE_SERVO):
            msg.arrays = {k: np.array(v, np.float64) for k, v in zip("q dq kp kd tau".split(), (q, dq, kp, kd, tau))}  # fmt: skip
            return msg

        monkeypatch.setattr(sdk, "fill_lowcmd", fill)


def _policy(name: str, action: float) -> LoadedPolicy:
    return LoadedPolicy(
        lambda obs: np.full((1, 12), action, np.float32), name, 25.0, 0.5, 0.25, 100.0
    )


def _fast_ramp() -> SafetyConfig:
    """The safety layer's limits with a 0.1 s ramp (a robot's floor is 2 s; the fake robot
    already stands in the home pose, so the ramp's length changes nothing but the test's)."""
    s = SafetyConfig(watchdog_s=0.5)
    object.__setattr__(s, "ramp_s", 0.1)
    return s


def _cfg(tmp_path, **kw) -> DeployConfig:
    base = dict(
        interface="lo", stand_s=0.0, damping_hold_s=0.1, yes=True, keyboard=False,
        duration_s=0.5, record=str(tmp_path / "rec.npz"),
        safety=_fast_ramp(), source_timeout_s=3.0,
    )  # fmt: skip
    base.update(kw)
    return DeployConfig(**base)


_TIMING = {"overrun", "clamp"}  # events a loaded machine may add anywhere


def _names(events: EventLog) -> list[str]:
    return [e["event"] for e in events.events if e["event"] not in _TIMING]


def test_a_run_goes_through_every_phase_and_records_its_blocks(tmp_path, monkeypatch):
    """Two policies under eb-ucb, blocks of 5 steps: the pre-flight events in order, the
    ramp, the stand and the policy, blocks that tile the policy's ticks (the record's arm
    column is the blocks' arms, in order), the end of the run in damping held, the record
    written, the participant closed."""
    robot = _Robot()
    robot.patch(monkeypatch)
    events = EventLog(echo=False)
    cfg = _cfg(tmp_path)
    dep = Deployer(cfg, [_policy("a", 0.0), _policy("b", 0.2)], "eb-ucb", 5, events=events)
    summary = dep.run()

    names = _names(events)
    head = ["start", "scheduler", "first_state", "motion_switcher", "velocity_source_check"]
    assert names[:7] == head + ["waiting_for_go", "go"]
    assert names[7:11] == ["ramp_start", "ramp_done", "waiting_for_go", "go"]
    assert [e["by"] for e in events.named("go")] == ["--yes", "--yes"]
    i = names.index("policy_start")
    assert names[i - 1] == "velocity_source" and names[i + 1] == "block_start"
    assert events.named("velocity_source")[0]["source"] == "estimator"
    assert names[-2:] == ["damping_held", "stop"] and robot.closed
    assert summary["outcome"] == "end_of_run" == dep.outcome
    assert summary["velocity_source"] == "estimator" and summary["estimator_updates"] > 20
    assert summary["motion_switcher"] == {
        "checked": True, "form": "", "name": "", "released_by_deploy": False,
    }  # fmt: skip

    rec = np.load(tmp_path / "rec.npz")
    n = summary["ticks"]
    assert n == len(rec["t"]) == len(dep.recorder.latencies) and summary["latency_ms"]["max"] > 0
    assert rec["obs"].shape == (n, 48) and rec["action"].shape == (n, 12)
    walking = rec["source"] == "estimator"
    assert set(rec["state"][~walking]) <= {"ramp", "running"} and "ramp" in rec["state"]
    assert np.isnan(rec["obs"][~walking]).all() and not np.isnan(rec["obs"][walking]).any()
    blocks = summary["blocks"]
    assert [b["block"] for b in blocks] == list(range(len(blocks))) and len(blocks) >= 2
    assert all(b["steps"] == 5 for b in blocks)
    # a block's arm acts on 5 ticks; its rewards arrive on the ticks after each (the action's
    # reward is scored on the next state), the 5th as the next block's arm takes over
    arms = rec["arm"][walking]
    want = [b["arm"] for b in blocks for _ in range(5)]
    np.testing.assert_array_equal(arms[: len(want)], want)
    starts = events.named("block_start")
    assert [e["arm"] for e in starts[: len(blocks)]] == [b["arm"] for b in blocks]
    assert len(starts) == len(blocks) + 1 and (arms[len(want) :] == starts[-1]["arm"]).all()
    assert sum(blocks[-1]["counts"]) == len(blocks)
    aborted = events.named("block_aborted")
    assert len(aborted) == (1 if len(arms) > len(want) + 1 else 0)
    # the last commands are the damping hold's: zero stiffness
    hold = events.named("damping_held")[0]
    assert hold["commands"] >= 2 and summary["damping_held_s"] >= 0.1
    assert all(np.all(c["kp"] == 0) for c in robot.writer.cmds[-hold["commands"] :])
    assert len(robot.writer.cmds) == n + hold["commands"]  # the ticks, then the hold


def test_a_built_in_controller_is_refused_or_released(tmp_path, monkeypatch):
    """The motion switcher names a mode: refused (nothing sent) without
    ``release_sport_mode``; released by StandDown + ReleaseMode with it."""
    robot = _Robot(mode="normal")
    robot.patch(monkeypatch)
    events = EventLog(echo=False)
    dep = Deployer(_cfg(tmp_path, record=None), [_policy("a", 0.0)], events=events)
    with pytest.raises(DeployRefused, match="'normal' owns the motors"):
        dep.run()
    assert dep.outcome == "refused" and robot.writer.cmds == [] and robot.closed
    assert _names(events)[-2:] == ["refused", "stop"]

    robot = _Robot(mode="normal", releases_after=2)
    robot.patch(monkeypatch)
    cfg = _cfg(tmp_path, record=None, release_sport_mode=True, duration_s=0.1)
    dep = Deployer(cfg, [_policy("a", 0.0)], events=EventLog(echo=False))
    summary = dep.run()
    assert robot.releases == 2 and summary["outcome"] == "end_of_run"
    assert summary["motion_switcher"]["released_by_deploy"] is True
    assert summary["motion_switcher"]["was"] == "normal"
    assert [e["attempt"] for e in dep.events.named("sport_mode_release")[1:]] == [1, 2]


def test_a_dry_run_sends_nothing_and_a_lost_state_refuses(tmp_path, monkeypatch):
    """A dry run: the checks, state lines, nothing sent, no damping hold. No rt/lowstate:
    refused after ``connect_timeout_s`` with the hint."""
    robot = _Robot()
    robot.patch(monkeypatch)
    cfg = _cfg(tmp_path, record=None, dry_run=True, duration_s=0.2, status_every_s=0.05)
    dep = Deployer(cfg, [_policy("a", 0.0)], events=EventLog(echo=False))
    summary = dep.run()
    assert summary["outcome"] == "dry_run" and robot.writer.cmds == []
    names = _names(dep.events)
    assert names[5] == "dry_run" and names[-1] == "stop" and "damping_held" not in names
    assert names.count("state") >= 2 and summary["ticks"] == 0

    robot = _Robot()
    robot.patch(monkeypatch)
    monkeypatch.setattr(_Reader, "_run", lambda self, rate_hz: None)  # the robot is silent
    cfg = _cfg(tmp_path, record=None, connect_timeout_s=0.1)
    dep = Deployer(cfg, [_policy("a", 0.0)], events=EventLog(echo=False))
    with pytest.raises(DeployRefused, match="no rt/lowstate on interface 'lo'.*nothing was"):
        dep.run()
    assert robot.writer.cmds == [] and dep.outcome == "refused"


def test_an_exception_or_a_signal_ends_in_damping_held(tmp_path, monkeypatch):
    """A policy that raises on its 6th call: damping (``exception``), held, the error
    re-raised. SIGTERM during the run: damping (``interrupt``), held, then KeyboardInterrupt
    with the signal's number; a second signal during the hold is only logged."""
    import os
    import signal

    calls = {"n": 0}

    def broken(obs):
        calls["n"] += 1
        if calls["n"] > 5:
            raise FloatingPointError("policy blew up")
        return np.zeros((1, 12), np.float32)

    robot = _Robot()
    robot.patch(monkeypatch)
    pol = LoadedPolicy(broken, "broken", 25.0, 0.5, 0.25, 100.0)
    dep = Deployer(_cfg(tmp_path, record=None, duration_s=None), [pol], events=EventLog(echo=False))
    with pytest.raises(FloatingPointError, match="blew up"):
        dep.run()
    assert dep.outcome == "exception" and dep.safety.damping_reason == "exception"
    assert dep.hold_s >= 0.1 and np.all(robot.writer.cmds[-1]["kp"] == 0)
    assert "FloatingPointError" in dep.events.named("damping")[0]["error"]

    robot = _Robot()
    robot.patch(monkeypatch)
    cfg = _cfg(tmp_path, record=None, duration_s=None, damping_hold_s=0.3)
    dep = Deployer(cfg, [_policy("a", 0.0)], events=EventLog(echo=False))
    pid = os.getpid()

    def signal_twice():
        while dep.control.policy_started_at is None:
            time.sleep(0.01)
        os.kill(pid, signal.SIGTERM)
        while not dep.events.named("damping"):
            time.sleep(0.01)
        os.kill(pid, signal.SIGINT)

    threading.Thread(target=signal_twice, daemon=True).start()
    with pytest.raises(KeyboardInterrupt, match="SIGTERM: damping sent and held") as e:
        dep.run()
    assert e.value.signum == signal.SIGTERM
    assert dep.outcome == "interrupt" and dep.hold_s >= 0.3
    assert [x["signal"] for x in dep.events.named("signal_ignored")] == ["SIGINT"]
    assert dep.summary()["signal"] == "SIGTERM"
    assert signal.getsignal(signal.SIGTERM) is not dep._on_signal  # handlers restored
