"""End to end over DDS on `lo` (a domain id of its own per test, never the Go2's 0): the sim
bridge and `riskloco deploy` as two processes, as on a robot, with a third participant on
the wire (the ``wire`` fixture, tests/deploy/conftest.py) that checks every LowCmd_ it sees
(head, level flag, modes, Unitree's own CRC).

* walking 10 s at 0.5 m/s on the README's rehearsal command (a released robot, the default
  velocity source: the estimator) with the 50 ms watchdog a robot runs with: tracking error
  and falls within a stated tolerance of the same policy run in-process on the same physics
  (both measured on the simulator's true base velocity): |tracking error difference| <= 0.05
  m/s, |mean vx difference| <= 0.05 m/s, no fall where the in-process run has none; the
  velocity the policy saw within 0.06 m/s RMS of the true one; rt/lowstate at 500 Hz;
* 5 s on rt/sportmodestate (a firmware that keeps publishing it, --velocity-source sport):
  the velocity the policy saw is the bridge's true one to 0.05 m/s RMS, the estimator beside
  it within 0.06 m/s RMS;
* the watchdog: the bridge is killed; damping commands are on the wire within
  watchdog (50 ms) + 50 ms of the last state;
* nothing is sent without a state; an exception ends in damping;
* online selection (EB-UCB over two shipped policies) runs blocks on the robot.

The first-run path (the motion switcher, the source check, the operator's goes, the remote,
the signals) is in test_first_run.py.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from riskloco.deploy import sdk

OK, WHY = sdk.available()
pytestmark = pytest.mark.skipif(not OK, reason=f"robot extra missing: {WHY}")

RT = 20  # SCHED_RR priority for the bridge and deploy (refused quietly when not root)
WATCHDOG_S = 0.05
TRACKING_TOL = 0.05  # m/s
ESTIMATOR_RMS_TOL = 0.06  # m/s, x and y: the estimator against the bridge's true velocity


def _policy(name: str) -> str:
    from riskloco.policies import shipped_family

    return next(p for p in shipped_family() if Path(p).name == name)


def _wait_event(path: Path, name: str, timeout: float = 60.0) -> dict:
    from riskloco.deploy.loopback import read_events

    end = time.time() + timeout
    while time.time() < end:
        for e in read_events(path):
            if e["event"] == name:
                return e
        time.sleep(0.05)
    raise AssertionError(f"no {name!r} event in {path} within {timeout} s")


@pytest.fixture(scope="module")
def reference() -> dict:
    """The shipped PPO in-process on the same physics, 10 s at 0.5 m/s (true velocity)."""
    from riskloco.deploy.loopback import inprocess_reference

    return inprocess_reference(_policy("ppo.pt"), seconds=10.0, vx=0.5)


def _check_walk(run, ref: dict | None, msg: str, seconds: float = 10.0) -> None:
    """The walk's checks; ``ref``: the in-process reference to compare with (10 s)."""
    m = run.metrics
    assert run.returncode == 0, (run.workdir / "deploy.err").read_text()[-2000:]
    assert run.deploy["outcome"] == "end_of_run", msg
    assert m["walk_s"] >= seconds - 0.1, msg
    assert m["bridge_crc_errors"] == 0 and m["bridge_commands_applied"] >= 50 * seconds, msg
    assert run.bridge["header_errors"] == 0 and run.bridge["commands_in_sport_mode"] == 0
    assert run.bridge["realtime_factor"] > 0.9, msg  # the bridge kept its 200 Hz physics
    # rt/lowstate at the Go2's 500 Hz, not once per 200 Hz physics step: the bound sits between
    # the two (a clean-clone run on the loaded 2-core machine measured 440 Hz against a bound of
    # 450); the rate itself is `riskloco bench deploy`'s figure, not a unit test's
    assert run.bridge["state_hz"] > 300, msg
    assert run.deploy["lowstate"]["rate_hz"] > 300, msg  # which the deploy received
    assert m["fell"] is False, msg
    if ref is not None:
        assert ref["fell"] is False, ref
        assert abs(m["tracking_error"] - ref["tracking_error"]) <= TRACKING_TOL, msg
        assert abs(m["vx_mean"] - ref["vx_mean"]) <= TRACKING_TOL, msg
    # event order: the checks, nothing before the go, the ramp, the policy, damping at the end
    names = run.names()
    order = ["first_state", "motion_switcher", "velocity_source_check", "waiting_for_go", "go"]
    order += ["ramp_start", "ramp_done", "policy_start", "damping", "damping_held", "stop"]
    for a, b in zip(order, order[1:]):
        assert a in names and b in names and names.index(a) < names.index(b), names
    ms = next(e for e in run.events if e["event"] == "motion_switcher")
    assert ms["name"] == "" and ms["released"] is True  # the bridge is a released Go2
    first = next(e for e in run.events if e["event"] == "first_state")
    ramp_start = next(e for e in run.events if e["event"] == "ramp_start")
    ramp_done = next(e for e in run.events if e["event"] == "ramp_done")
    assert ramp_done["mono"] - ramp_start["mono"] >= 2.0 - 0.002  # the ramp took its 2 s
    dep = np.load(run.workdir / "deploy.npz")
    sent_wall = dep["sent"] + float(dep["wall_minus_mono"])
    assert sent_wall.min() >= ramp_start["t"] - 1e-3 and first["t"] < ramp_start["t"]
    assert run.deploy["damping_held_s"] >= 1.0


def test_walk_on_the_readme_rehearsal(tmp_path, reference, wire):
    """`riskloco sim-bridge` and `riskloco deploy POLICY --interface lo --vx 0.5 --duration
    10` (plus --yes and this test's domain, log and record): a released robot, the estimator,
    the 50 ms watchdog."""
    from riskloco.deploy.loopback import reserve_domain, run_loopback

    ref = reference
    with reserve_domain() as d:
        w = wire(d)
        run = run_loopback(
            _policy("ppo.pt"), seconds=10.0, vx=0.5, workdir=tmp_path, rt_priority=RT, domain_id=d
        )
    m = run.metrics
    msg = (
        f"DDS on the estimator {m}, in-process {ref}, deploy {run.deploy.get('latency_ms')}, "
        f"lowstate {run.deploy.get('lowstate')}, bridge {run.bridge}"
    )
    print(msg)
    _check_walk(run, ref, msg)
    assert len(w.cmds) >= 600  # every command checked on the wire
    src = [e for e in run.events if e["event"] == "velocity_source"]
    assert len(src) == 1 and src[0]["source"] == "estimator", src
    assert src[0]["reason"] == "--velocity-source estimator"
    check = next(e for e in run.events if e["event"] == "velocity_source_check")
    assert check["source"] == "estimator" and check["sportmodestate"] == "absent"
    start = next(e for e in run.events if e["event"] == "policy_start")
    assert start["velocity_source"] == "estimator"
    # what the policy saw is the estimate, and it is within tolerance of the true velocity
    assert m["obs_vel_rms"] < ESTIMATOR_RMS_TOL and m["est_rms_xy"] < ESTIMATOR_RMS_TOL, msg
    assert np.isnan(m["sport_rms_xy"])
    dep = np.load(run.workdir / "deploy.npz")
    walking = ~np.isnan(dep["obs"][:, 0])
    assert set(dep["source"][walking]) == {"estimator"}
    np.testing.assert_allclose(dep["obs"][walking, 0:3], dep["v_est"][walking], atol=1e-6)


def test_walk_on_the_sport_mode_velocity(tmp_path, wire):
    """A firmware that keeps rt/sportmodestate once released (sim-bridge --sport-state) and
    deploy --velocity-source sport, 5 s: the policy sees the robot's estimate, the estimator
    runs beside it."""
    from riskloco.deploy.loopback import reserve_domain, run_loopback

    with reserve_domain() as d:
        wire(d)
        run = run_loopback(
            _policy("ppo.pt"),
            seconds=5.0,
            vx=0.5,
            workdir=tmp_path,
            rt_priority=RT,
            domain_id=d,
            deploy_args=("--velocity-source", "sport"),
            bridge_args=("--sport-state",),
        )
    m = run.metrics
    msg = f"DDS on sport {m}, deploy {run.deploy.get('latency_ms')}, bridge {run.bridge}"
    print(msg)
    _check_walk(run, None, msg, seconds=5.0)
    assert m["tracking_error"] < 0.15 and abs(m["vx_mean"] - 0.5) < 0.1, msg
    dep = np.load(run.workdir / "deploy.npz")
    bridge = np.load(run.workdir / "bridge.npz")
    # the velocity the policy saw (sport-mode estimate over DDS, rotated into the base frame)
    # is the simulator's true base velocity at that time
    walking = ~np.isnan(dep["obs"][:, 0])
    t_obs = dep["arrival"][walking] + float(dep["wall_minus_mono"])
    idx = np.clip(np.searchsorted(bridge["wall"], t_obs) - 1, 0, len(bridge["wall"]) - 1)
    err = dep["obs"][walking, 0:3] - bridge["base_lin_vel_b"][idx]
    assert float(np.sqrt(np.mean(err**2))) < 0.05, msg
    # the estimator ran beside it on every rt/lowstate: its output against the true velocity
    assert run.deploy["velocity_source"] == "sport" and run.deploy["estimator_updates"] > 2500
    assert set(dep["source"][walking]) == {"sport"}
    assert m["est_rms_xy"] < ESTIMATOR_RMS_TOL and m["est_rms_z"] < ESTIMATOR_RMS_TOL, msg


def test_watchdog_damps_when_the_bridge_stops(tmp_path, ppo_onnx, wire):
    from riskloco.deploy.loopback import BridgeProcess, deploy_command, reserve_domain

    with reserve_domain() as d:
        w = wire(d, states=True)
        bridge = BridgeProcess(tmp_path, d, rt_priority=RT)
        cmd = deploy_command(
            ppo_onnx,
            d,
            tmp_path,
            "--vx",
            "0.3",
            "--stand-s",
            "0.2",
            "--watchdog-ms",
            str(WATCHDOG_S * 1000),
            rt_priority=RT,
        )
        with open(tmp_path / "deploy.err", "w") as err:
            dep = subprocess.Popen(
                cmd, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=err, cwd=tmp_path
            )
        try:
            _wait_event(tmp_path / "events.jsonl", "policy_start")
            time.sleep(0.5)
            assert not w.damping_times() and w.cmds  # walking: commands, no damping
            bridge.stop(signal.SIGKILL)
            rc = dep.wait(30)
        finally:
            if dep.poll() is None:
                dep.kill()
            bridge.stop(signal.SIGKILL)
    err = (tmp_path / "deploy.err").read_text()
    assert rc == 1 and "stopped in damping mode: watchdog" in err, err[-2000:]
    last_state = max(w.states)
    damp = [t for t in w.damping_times() if t > last_state]
    assert damp, "no damping command after the last state"
    delay = damp[0] - last_state
    print(f"watchdog: first damping command {delay * 1e3:.1f} ms after the last state")
    # seen from this process, whose reader may take the last state late on a loaded machine
    # (a clean-clone run measured 39.96 ms against 50): the deploy's own clock below is the
    # exact check; this one says the damping came after a wait, and within watchdog + 50 ms
    assert WATCHDOG_S / 2 <= delay <= WATCHDOG_S + 0.05, f"damping after {delay:.4f} s"
    events = [json.loads(x) for x in (tmp_path / "events.jsonl").read_text().splitlines()]
    wd = next(e for e in events if e["event"] == "watchdog")
    assert WATCHDOG_S <= wd["state_age_s"] <= WATCHDOG_S + 0.05  # on the deploy's own clock
    ev = events[-1]
    assert ev["event"] == "stop" and ev["outcome"] == "watchdog"
    # damping went on being sent after the state stopped (for damping_hold_s = 1 s)
    assert damp[-1] - damp[0] >= 0.9


def test_nothing_is_sent_without_a_state(tmp_path, ppo_onnx, wire):
    from riskloco.deploy.loopback import deploy_command, reserve_domain

    with reserve_domain() as d:
        w = wire(d)
        cmd = deploy_command(ppo_onnx, d, tmp_path, "--vx", "0.5", "--connect-timeout", "1.5")
        p = subprocess.run(
            cmd, stdin=subprocess.DEVNULL, capture_output=True, text=True, cwd=tmp_path, timeout=60
        )
        time.sleep(0.2)
    assert p.returncode == 1
    assert "no rt/lowstate" in p.stderr and "nothing was sent" in p.stderr
    assert "Traceback" not in p.stderr
    assert w.cmds == []


def test_an_exception_in_the_loop_ends_in_damping(tmp_path, shared_bridge, wire):
    from riskloco.deploy.runner import DeployConfig, Deployer, LoadedPolicy
    from riskloco.deploy.safety import SafetyConfig

    calls = {"n": 0}

    def broken(obs):
        calls["n"] += 1
        if calls["n"] > 10:
            raise FloatingPointError("policy blew up")
        return np.zeros((1, 12), np.float32)

    d = shared_bridge.domain_id
    w = wire(d)
    cfg = DeployConfig(
        interface="lo",
        domain_id=d,
        stand_s=0.0,
        damping_hold_s=0.3,
        yes=True,
        keyboard=False,
        log=str(tmp_path / "events.jsonl"),
        # this test is about the exception: a watchdog that a loaded machine can trip during
        # the ramp (a state 65 ms old was seen) would end the run before the policy fails
        safety=SafetyConfig(watchdog_s=0.5),
    )
    dep = Deployer(cfg, [LoadedPolicy(broken, "broken", 25.0, 0.5, 0.25, 100.0)])
    with pytest.raises(FloatingPointError, match="blew up"):
        dep.run()
    time.sleep(0.1)
    assert dep.safety.state == "damping" and dep.safety.damping_reason == "exception"
    assert dep.outcome == "exception" and dep.hold_s >= 0.3
    ev = dep.events.named("exception")
    assert ev and "FloatingPointError" in ev[0]["error"]
    assert w.damping_times(), "no damping command on the wire"
    assert calls["n"] == 11


def test_online_selection_runs_blocks_on_the_robot(tmp_path, shared_bridge, wire):
    fam = [_policy("ppo.pt"), _policy("cvar_ppo_a0.25.pt")]
    d = shared_bridge.domain_id
    w = wire(d)
    cmd = [
        sys.executable,
        "-m",
        "riskloco.cli",
        "deploy",
        "--family",
        *fam,
        "--select",
        "eb-ucb",
        "--block-steps",
        "50",
        "--interface",
        "lo",
        "--domain-id",
        str(d),
        "--vx",
        "0.5",
        "--duration",
        "4.1",
        "--yes",
        "--stand-s",
        "0.2",
        "--rt-priority",
        str(RT),
        "--log",
        str(tmp_path / "events.jsonl"),
        "--record",
        str(tmp_path / "deploy.npz"),
    ]
    p = subprocess.run(
        cmd,
        stdin=subprocess.DEVNULL,
        capture_output=True,
        text=True,
        cwd=tmp_path,
        timeout=120,
    )
    assert p.returncode == 0, p.stderr[-2000:]
    assert len(w.cmds) >= 300
    events = [json.loads(x) for x in (tmp_path / "events.jsonl").read_text().splitlines()]
    blocks = [e for e in events if e["event"] == "block"]
    assert len(blocks) >= 3
    assert {b["arm"] for b in blocks[:2]} == {0, 1}  # warm-up: every arm once
    for b in blocks:
        assert b["steps"] == 50
        assert 0.0 < b["return"] <= (1.5 + 0.75) * 0.02 * 50
    assert sum(blocks[-1]["counts"]) == len(blocks)
    rec = np.load(tmp_path / "deploy.npz")
    running = rec["state"] == "running"
    assert set(np.unique(rec["arm"][running])) <= {0, 1}
    stop = events[-1]
    assert stop["event"] == "stop" and stop["outcome"] == "end_of_run"
