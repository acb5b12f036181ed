"""The first run on a Go2, rehearsed over DDS on `lo` against `riskloco sim-bridge` (a domain of
its own, a third participant on the wire checking every LowCmd_):

* a built-in controller that owns the motors (sim-bridge --sport-mode normal): deploy refuses
  and sends nothing; --release-sport-mode releases it (StandDown, ReleaseMode, CheckMode) and
  then runs; the bridge answers Unitree's own MotionSwitcherClient (the SDK's client, in a
  process of its own) as a robot does;
* --velocity-source sport on a released robot (no rt/sportmodestate) is refused before
  anything moves;
* the operator's goes: nothing moves before the first; a key held from before does not count;
  a go during the ramp does not start the policy; the keyboard (Enter; any other key:
  damping) and the remote (START, A, the sticks from LowState_.wireless_remote,
  rt/wirelesscontroller as the fallback, B: damping);
* every stop signal (SIGHUP, SIGINT, SIGTERM, SIGQUIT) sent to the deploy process: damping on
  the wire within 100 ms, held in full although the same signal comes again, exit 128 + the
  signal; Ctrl-Z
  (SIGTSTP) ends the run too instead of freezing it.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from riskloco.deploy import sdk

OK, WHY = sdk.available()
pytestmark = pytest.mark.skipif(not OK, reason=f"robot extra missing: {WHY}")

RT = 20  # SCHED_RR priority for the bridge and deploy (refused quietly when not root)
HOLD_S = 1.0  # the default damping hold
# These tests are about the goes, the stops and the signals, not the watchdog (which
# test_loopback.py checks at 50 ms, as the README walk runs): on this shared 2-core machine a
# single scheduling stall of 50-70 ms comes now and then (seen once in about 20 runs at a load
# average of 5-7), so they run with a 150 ms watchdog.
WATCHDOG = ("--watchdog-ms", "150")


def _events(path: Path) -> list[dict]:
    from riskloco.deploy.loopback import read_events

    return read_events(path)


def _wait_event(path: Path, name: str, timeout: float = 60.0, **match) -> dict:
    end = time.time() + timeout
    while time.time() < end:
        for e in _events(path):
            if e["event"] == name and all(e.get(k) == v for k, v in match.items()):
                return e
        time.sleep(0.02)
    raise AssertionError(f"no {name!r} {match} event in {path} within {timeout} s")


def _names(path: Path) -> list[str]:
    return [e["event"] for e in _events(path)]


def _deploy(
    policy: Path, workdir: Path, d: int, *args: str, yes: bool = True, stdin=subprocess.DEVNULL
):
    """``riskloco deploy`` of ``policy`` (the shipped PPO as ONNX: no torch to import)."""
    from riskloco.deploy.loopback import deploy_command

    workdir.mkdir(parents=True, exist_ok=True)
    cmd = deploy_command(policy, d, workdir, *args, rt_priority=RT, yes=yes)
    err = open(workdir / "deploy.err", "w")  # noqa: SIM115
    p = subprocess.Popen(cmd, stdin=stdin, stdout=subprocess.DEVNULL, stderr=err, cwd=workdir)
    p._err_file = err  # closed by _finish
    return p


def _finish(p: subprocess.Popen, workdir: Path, timeout: float = 60.0) -> tuple[int, str]:
    try:
        rc = p.wait(timeout)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait(5)
        p._err_file.close()
    return rc, (workdir / "deploy.err").read_text()


def _held_damping(w, t_from: float) -> list[float]:
    """The damping commands on the wire after ``t_from``; nothing else may follow the first."""
    damp = [t for t in w.damping_times() if t > t_from]
    assert damp, "no damping command on the wire"
    others = [t for t, kp, kd in w.cmds if t > damp[0] and not (np.all(kp == 0) and np.all(kd > 0))]
    assert not others, f"{len(others)} commands other than damping after damping started"
    return damp


# ------------------------------------------------------------------ the motion switcher

_SDK_CLIENT = r"""
import json, sys, time
from unitree_sdk2py.core.channel import ChannelFactoryInitialize
from unitree_sdk2py.comm.motion_switcher.motion_switcher_client import MotionSwitcherClient

ChannelFactoryInitialize(int(sys.argv[1]), "lo")
msc = MotionSwitcherClient()
msc.SetTimeout(3.0)
msc.Init()
out = {"check": msc.CheckMode(), "select": msc.SelectMode("normal"), "check2": msc.CheckMode()}
out["release"] = msc.ReleaseMode()
polls, t0 = [], time.time()
while time.time() - t0 < 5:
    code, r = msc.CheckMode()
    polls.append(r["name"] if code == 0 else code)
    if code == 0 and not r["name"]:
        break
    time.sleep(0.1)
out["polls"] = polls
print("RESULT " + json.dumps(out), flush=True)
"""


def test_a_built_in_controller_is_refused_then_released(tmp_path, ppo_onnx, wire):
    from riskloco.deploy.loopback import BridgeProcess, reserve_domain

    with reserve_domain() as d:
        w = wire(d)
        bridge = BridgeProcess(tmp_path, d, "--sport-mode", "normal", rt_priority=RT)
        try:
            # 1. a Go2 as after boot: the sport mode owns the motors; deploy refuses
            a = tmp_path / "refused"
            rc, err = _finish(_deploy(ppo_onnx, a, d, "--vx", "0.3"), a)
            assert rc == 1, err[-2000:]
            assert "built-in controller 'normal' owns the motors" in err
            assert "--release-sport-mode" in err and "nothing was sent" in err
            assert "Traceback" not in err
            names = _names(a / "events.jsonl")
            assert "refused" in names and "ramp_start" not in names
            assert w.cmds == []
            # 2. --release-sport-mode: StandDown + ReleaseMode until CheckMode names no mode
            # (a dry run: every check, nothing sent; a released robot then runs as in every
            # other test, whose CheckMode names no mode)
            b = tmp_path / "released"
            p = _deploy(ppo_onnx, b, d, "--release-sport-mode", "--dry-run", "--duration", "0.1")
            rc, err = _finish(p, b)
            assert rc == 0, err[-2000:]
            ev = _events(b / "events.jsonl")
            names = [e["event"] for e in ev]
            ms = next(e for e in ev if e["event"] == "motion_switcher")
            assert ms["name"] == "normal" and ms["released"] is False
            rel = [e for e in ev if e["event"] == "sport_mode_release" and "attempt" in e]
            assert rel and rel[0]["stand_down"] == 0 and rel[0]["release_mode"] == 0
            done = next(e for e in ev if e["event"] == "sport_mode_released")
            assert "released the sport mode 'normal'" in done["message"]
            assert names.index("sport_mode_released") < names.index("velocity_source_check")
            assert ev[-1]["outcome"] == "dry_run" and ev[-1]["motion_switcher"]["was"] == "normal"
            assert w.cmds == []
            # 3. Unitree's own MotionSwitcherClient against the bridge
            sdk_run = subprocess.run(
                [sys.executable, "-c", _SDK_CLIENT, str(d)],
                capture_output=True,
                text=True,
                timeout=60,
                cwd=tmp_path,
            )
        finally:
            bridge.stop()
    line = next(x for x in sdk_run.stdout.splitlines() if x.startswith("RESULT "))
    out = json.loads(line[len("RESULT ") :])
    assert out["check"] == [0, {"form": "0", "name": ""}]  # released by deploy
    assert out["select"][0] == 0 and out["check2"] == [0, {"form": "0", "name": "normal"}]
    assert out["release"][0] == 0
    assert out["polls"][-1] == "" and out["polls"][0] == "normal"  # it takes a moment
    s = bridge.summary()
    assert s["commands_in_sport_mode"] == 0 and s["commands_applied"] == 0
    # the refused deploy and the releasing one each asked CheckMode, then ReleaseMode, then
    # CheckMode again; the RPC client resends an unanswered request every 0.25 s (each resend a
    # call of its own, as on the robot), so under load a call can appear more than once
    calls = s["mode_calls"]
    first_release = calls.index("ReleaseMode")
    assert first_release >= 2 and set(calls[:first_release]) == {"CheckMode"}, calls
    after = [c for c in calls[first_release:] if c != "ReleaseMode"]
    assert after and after[0] == "CheckMode", calls


def test_sport_source_is_refused_before_anything_moves(tmp_path, ppo_onnx, shared_bridge, wire):
    """A released Go2 publishes no rt/sportmodestate: --velocity-source sport is refused
    before the ramp, and nothing is sent."""
    w = wire(shared_bridge.domain_id)
    rc, err = _finish(
        _deploy(ppo_onnx, tmp_path, shared_bridge.domain_id, "--velocity-source", "sport"), tmp_path
    )
    assert rc == 1, err[-2000:]
    assert "--velocity-source sport: no rt/sportmodestate within 1 s" in err
    assert "--velocity-source estimator (the default)" in err and "nothing was sent" in err
    assert "Traceback" not in err
    names = _names(tmp_path / "events.jsonl")
    assert "refused" in names and "ramp_start" not in names and "waiting_for_go" not in names
    assert w.cmds == []


# ------------------------------------------------------------------ the operator's goes


def test_the_go_and_a_stop_from_the_keyboard(tmp_path, ppo_onnx, shared_bridge, wire):
    d = shared_bridge.domain_id
    w = wire(d)
    log = tmp_path / "events.jsonl"
    p = _deploy(ppo_onnx, tmp_path, d, *WATCHDOG, yes=False, stdin=subprocess.PIPE)

    def key(b: bytes) -> float:
        t = time.perf_counter()  # before the write: the deploy may read and log it at once
        p.stdin.write(b)
        p.stdin.flush()
        return t

    try:
        wait = _wait_event(log, "waiting_for_go", phase="ramp")
        assert "Enter" in wait["prompt"] and wait["keyboard"] == "stdin (not a terminal)"
        time.sleep(0.5)
        assert "ramp_start" not in _names(log) and w.cmds == []  # nothing before the go
        t_go = key(b"\n")
        go = _wait_event(log, "go", phase="ramp")
        assert go["by"] == "keyboard Enter" and go["mono"] > t_go
        _wait_event(log, "ramp_start")
        time.sleep(0.5)
        t_stop = key(b"x")  # any key but Enter: damping, mid-ramp
        rc, err = _finish(p, tmp_path)
    finally:
        if p.poll() is None:
            p.kill()
    assert rc == 0, err[-2000:]
    assert min(t for t, _, _ in w.cmds) > t_go
    damp = _held_damping(w, t_stop)
    print(f"key: first damping {1e3 * (damp[0] - t_stop):.1f} ms after it")
    assert damp[0] - t_stop < 0.1, f"damping {1e3 * (damp[0] - t_stop):.0f} ms after the key"
    assert damp[-1] - damp[0] >= HOLD_S - 0.05
    ev = _events(log)
    dmp = next(e for e in ev if e["event"] == "damping")
    assert dmp["reason"] == "keyboard_stop" and dmp["by"] == "key 'x'"
    assert dmp["previous"] == "ramp" and "ramp_done" not in [e["event"] for e in ev]
    assert ev[-1]["event"] == "stop" and ev[-1]["outcome"] == "keyboard_stop"


class _Remote:
    """Publishes the simulated remote (rt/sim/remote: the bridge copies it into
    LowState_.wireless_remote) and, when set, rt/wirelesscontroller, every 10 ms."""

    def __init__(self, d: int):
        dds_ = sdk.require()
        self.part = sdk.Participant(d, "lo")
        self.sim = self.part.writer(sdk.TOPIC_SIM_REMOTE, dds_.WirelessController_)
        self.topic = self.part.writer(sdk.TOPIC_JOYSTICK, dds_.WirelessController_)
        self.remote = sdk.new_joystick()
        self.wireless: object | None = None
        self._stop = threading.Event()
        self._th = threading.Thread(target=self._run, daemon=True)
        self._th.start()

    def set(self, **kw) -> float:
        """New key and stick state; returns the time before it can be sent."""
        t = time.perf_counter()
        self.remote = sdk.new_joystick(**kw)
        return t

    def _run(self) -> None:
        while not self._stop.is_set():
            self.sim.write(self.remote)
            if self.wireless is not None:
                self.topic.write(self.wireless)
            time.sleep(0.01)

    def close(self) -> None:
        self._stop.set()
        self._th.join(1.0)
        self.part.close()


def test_the_remote_goes_sticks_fallback_and_b(tmp_path, ppo_onnx, shared_bridge, wire):
    K = sdk.REMOTE_KEYS
    log = tmp_path / "events.jsonl"
    d = shared_bridge.domain_id
    w = wire(d)
    remote = _Remote(d)
    remote.set(keys=1 << K["start"])  # START held before deploy looks: not a go
    p = _deploy(
        ppo_onnx,
        tmp_path,
        d,
        "--joystick",
        "--stand-s",
        "0.2",
        "--no-keyboard",
        *WATCHDOG,
        yes=False,
    )
    try:
        _wait_event(log, "waiting_for_go", phase="ramp")
        time.sleep(0.5)
        assert "ramp_start" not in _names(log) and w.cmds == []
        remote.set()
        time.sleep(0.2)
        remote.set(keys=1 << K["start"])
        assert _wait_event(log, "go", phase="ramp")["by"] == "remote START"
        remote.set()
        _wait_event(log, "ramp_start")
        time.sleep(0.5)
        remote.set(keys=1 << K["A"])  # A during the ramp: not the policy's go
        time.sleep(0.2)
        remote.set()
        _wait_event(log, "waiting_for_go", phase="policy")
        time.sleep(0.5)  # longer than --stand-s
        assert "policy_start" not in _names(log)
        t_a = remote.set(keys=1 << K["A"])
        assert _wait_event(log, "go", phase="policy")["by"] == "remote A"
        assert _wait_event(log, "policy_start")["mono"] > t_a
        # the sticks from LowState_.wireless_remote
        t1 = remote.set(lx=-0.4, ly=0.6, rx=0.2)
        time.sleep(1.0)
        t2 = time.perf_counter()
        # its bytes all zero: rt/wirelesscontroller's sticks are the fallback
        t3 = remote.set()
        remote.wireless = sdk.new_joystick(ly=0.3)
        time.sleep(1.0)
        t4 = time.perf_counter()
        remote.wireless = None
        t_b = remote.set(keys=1 << K["B"])
        rc, err = _finish(p, tmp_path)
    finally:
        if p.poll() is None:
            p.kill()
        remote.set()  # the shared bridge's remote back to nothing pressed
        time.sleep(0.1)
        remote.close()
    assert rc == 0, err[-2000:]
    damp = _held_damping(w, t_b)
    print(f"remote B: first damping {1e3 * (damp[0] - t_b):.1f} ms after it was published")
    assert damp[0] - t_b < 0.1, f"damping {1e3 * (damp[0] - t_b):.0f} ms after B"
    assert damp[-1] - damp[0] >= HOLD_S - 0.05
    rec = np.load(tmp_path / "deploy.npz")
    lowstate = (rec["t"] > t1 + 0.15) & (rec["t"] < t2)
    fallback = (rec["t"] > t3 + 0.15) & (rec["t"] < t4)
    assert lowstate.sum() >= 30 and fallback.sum() >= 30
    # stick forward 0.6 -> vx 0.6; stick left 0.4 -> vy +0.2 (max 0.5); right stick right -> -yaw
    np.testing.assert_allclose(
        rec["command"][lowstate], [[0.6, 0.2, -0.2]] * lowstate.sum(), atol=1e-6
    )
    np.testing.assert_allclose(
        rec["command"][fallback], [[0.3, 0.0, 0.0]] * fallback.sum(), atol=1e-6
    )
    np.testing.assert_allclose(rec["obs"][lowstate, 9:12], rec["command"][lowstate], atol=1e-6)
    ev = _events(log)
    dmp = next(e for e in ev if e["event"] == "damping")
    assert dmp["reason"] == "remote_stop" and dmp["by"] == "rt/lowstate B"
    assert ev[-1]["outcome"] == "remote_stop"


# ------------------------------------------------------------------ signals


@pytest.mark.parametrize(
    "name, during",
    [
        ("SIGHUP", "walking"),  # a dropped ssh session
        ("SIGTERM", "ramp"),
        ("SIGINT", "ramp"),  # Ctrl-C
        ("SIGQUIT", "ramp"),  # Ctrl-\
    ],
)
def test_a_signal_ends_in_damping_held_in_full(
    tmp_path, ppo_onnx, shared_bridge, wire, name, during
):
    import contextlib

    from riskloco.deploy.loopback import BridgeProcess, reserve_domain

    with contextlib.ExitStack() as stack:
        if during == "walking":
            # its own bridge, the Go2 lying as after a fresh start: the shared one keeps the
            # robot where the last test's damping left it, and walking off that pose tipped
            # past the tilt limit 0.1 s into the policy in 2 of 3 full runs, so the safety
            # layer's own damping came before the signal
            d = stack.enter_context(reserve_domain())
            (tmp_path / "bridge").mkdir()
            bridge = BridgeProcess(tmp_path / "bridge", d, rt_priority=RT)
            stack.callback(bridge.stop)
        else:
            d = shared_bridge.domain_id
        w = wire(d)
        log = tmp_path / "events.jsonl"
        sig = getattr(signal, name)
        p = _deploy(ppo_onnx, tmp_path, d, "--vx", "0.3", "--stand-s", "0.2", *WATCHDOG)
        try:
            _wait_event(log, "policy_start" if during == "walking" else "ramp_start")
            time.sleep(0.15)
            assert not w.damping_times()
            t_sig = time.perf_counter()
            p.send_signal(sig)
            time.sleep(0.3)
            t_again = time.perf_counter()
            p.send_signal(sig)  # again, mid-hold: must not cut it short
            rc, err = _finish(p, tmp_path)
        finally:
            if p.poll() is None:
                p.kill()
    assert rc == 128 + int(sig), err[-2000:]  # 130 SIGINT, 143 SIGTERM, 129 SIGHUP, ...
    assert f"interrupted: {name}: damping sent and held 1.0 s" in err
    damp = _held_damping(w, t_sig)
    print(f"{name}: first damping {1e3 * (damp[0] - t_sig):.1f} ms after the signal, held "
          f"{damp[-1] - damp[0]:.3f} s")  # fmt: skip
    assert damp[0] - t_sig < 0.1, f"damping {1e3 * (damp[0] - t_sig):.0f} ms after {name}"
    assert damp[-1] - damp[0] >= HOLD_S - 0.05  # held in full
    assert damp[-1] - t_again >= HOLD_S - 0.3 - 0.05  # went on after the second signal
    ev = _events(log)
    names = [e["event"] for e in ev]
    assert next(e for e in ev if e["event"] == "interrupt")["signal"] == name
    assert next(e for e in ev if e["event"] == "damping")["reason"] == "interrupt"
    assert next(e for e in ev if e["event"] == "signal_ignored")["signal"] == name
    assert next(e for e in ev if e["event"] == "damping_held")["seconds"] >= HOLD_S
    assert ("policy_start" in names) == (during == "walking")
    assert ("ramp_done" in names) == (during == "walking")
    assert ev[-1]["event"] == "stop" and ev[-1]["outcome"] == "interrupt"
    assert ev[-1]["signal"] == name and ev[-1]["signals_ignored"] == [name]


def test_ctrl_z_ends_the_run_instead_of_freezing_it(tmp_path, ppo_onnx, shared_bridge, wire):
    """SIGTSTP (Ctrl-Z) would stop the process with the motors on their last command: it is a
    stop signal like the others (the same handler as above); before the go nothing is sent."""
    d = shared_bridge.domain_id
    w = wire(d)
    log = tmp_path / "events.jsonl"
    p = _deploy(ppo_onnx, tmp_path, d, yes=False)
    try:
        _wait_event(log, "waiting_for_go", phase="ramp")
        p.send_signal(signal.SIGTSTP)
        rc, err = _finish(p, tmp_path, timeout=20)
    finally:
        if p.poll() is None:
            p.kill()
    assert rc == 128 + signal.SIGTSTP and "interrupted: SIGTSTP: nothing was sent" in err, err[
        -2000:
    ]
    ev = _events(log)
    intr = next(e for e in ev if e["event"] == "interrupt")
    assert intr["signal"] == "SIGTSTP" and intr["sent"] == "nothing"
    assert w.cmds == [] and "ramp_start" not in [e["event"] for e in ev]
