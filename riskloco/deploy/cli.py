"""Command functions of ``riskloco deploy`` and ``riskloco sim-bridge`` (registered in
:mod:`riskloco.cli` through :data:`COMMANDS`). See docs/deploy.md."""

from __future__ import annotations

import json
import logging
import sys
from typing import TYPE_CHECKING, Annotated, Literal

import tyro

from riskloco.domains import Each, Maybe, Real
from riskloco.paths import Checkpoint, OutputFile

#: the path flags of deploy and sim-bridge (riskloco.paths): checked before anything starts
#: a .pt or .onnx policy file; an alpha-conditioned one as FILE@ALPHA (the level checked by the
#: loader)
_POLICY = Checkpoint(suffixes=(".pt", ".onnx"), what="policy")

if TYPE_CHECKING:
    from riskloco.deploy.runner import DeployConfig
    from riskloco.deploy.safety import SafetyConfig

__all__ = ["deploy", "sim_bridge", "COMMANDS"]


def _logging() -> None:
    logging.basicConfig(
        level=logging.INFO,
        format="%(asctime)s %(name)s %(levelname)s %(message)s",
        stream=sys.stderr,
    )


def deploy(
    policy: Annotated[tyro.conf.Positional[str | None], Maybe(_POLICY)] = None,
    interface: str | None = None,
    family: Annotated[tuple[str, ...], Each(_POLICY, min_len=0)] = (),
    select: Literal["eb-ucb", "ucb1", "thompson", "sw-eb-ucb", "cvar-ucb"] | None = None,
    block_steps: int = 250,
    domain_id: int = 0,
    vx: float = 0.0,
    vy: float = 0.0,
    yaw_rate: float = 0.0,
    joystick: bool = False,
    duration: float | None = None,
    ramp_s: float = 2.0,
    stand_s: float = 1.0,
    watchdog_ms: Annotated[float, Real(0.0, 500.0, lo_open=True)] = 50.0,
    max_tilt_deg: float = 45.0,
    damping_kd: float = 5.0,
    kp: float | None = None,
    kd: float | None = None,
    sport_velocity_frame: Literal["world", "body"] = "world",
    velocity_source: Literal["estimator", "sport", "auto"] = "estimator",
    contact_force: float = 20.0,
    log: Annotated[str | None, Maybe(OutputFile())] = None,
    record: Annotated[str | None, Maybe(OutputFile(suffixes=(".npz",)))] = None,
    connect_timeout: float = 10.0,
    rt_priority: int = 0,
    release_sport_mode: bool = False,
    skip_mode_check: bool = False,
    yes: bool = False,
    dry_run: bool = False,
    keyboard: bool = True,
) -> None:
    # Over 80 lines only for its signature and docstring: they are the command's flags and
    # its --help text (tyro reads both); the body maps the flags to a DeployConfig.
    """Run a policy on a Unitree Go2 over DDS (or on `riskloco sim-bridge`), behind the
    safety layer. Before anything moves: the first valid rt/lowstate, the motion switcher
    (no built-in controller may own the motors), the velocity source; then the operator's go
    (the remote's START or Enter) starts the ramp to the home pose, a second go (A or Enter)
    the policy. The remote's B, any other key, Ctrl-C, SIGTERM, SIGHUP, SIGQUIT, Ctrl-Z, the
    watchdog, a tilt or an error put the motors in damping, held 1 s.

    Exit status: 0 after --duration, the remote's B, a stop key, an abort before the ramp or
    a dry run; 1 after a refused check (nothing sent), a watchdog, a tilt or an error (in
    damping); 128 + the signal's number after a signal (in damping: 130 SIGINT, 143 SIGTERM); 2
    for bad input.

    Args:
        policy: a checkpoint (.pt) or an exported policy (.onnx).
        interface: network interface wired to the robot (e.g. eth0), or lo for the sim bridge.
        family: policies to select among online (instead of POLICY); needs --select.
        select: bandit for online selection (Algorithm 2: eb-ucb).
        block_steps: control steps per bandit block (T; 250 = 5 s).
        domain_id: DDS domain (the Go2 uses 0).
        vx: forward velocity command (m/s) when --joystick is off.
        vy: sideways velocity command (m/s, left positive).
        yaw_rate: yaw-rate command (rad/s, counter-clockwise positive).
        joystick: command from the robot's remote sticks (left: vx, vy; right: yaw), read
            from rt/lowstate's wireless_remote (rt/wirelesscontroller as a fallback). The
            remote's keys work without it: START and A are the goes, B is damping.
        duration: seconds of policy after the ramp and stand, then damping (default: until
            Ctrl-C).
        ramp_s: start-up ramp to the home pose (s, >= 2).
        stand_s: hold the home pose this long before the policy starts (s).
        watchdog_ms: damping when no state arrived for this long (ms).
        max_tilt_deg: damping when the base tilts more than this (degrees).
        damping_kd: kd of damping mode (kp = 0).
        kp: override the policy's PD stiffness (N m/rad).
        kd: override the policy's PD damping (N m s/rad).
        sport_velocity_frame: frame of rt/sportmodestate's velocity (world or body).
        velocity_source: base linear velocity from estimator (this project's, from the IMU
            and leg kinematics in rt/lowstate: what a released Go2 has), sport
            (rt/sportmodestate, which a released Go2 does not publish; refused before the
            ramp without it, damping if it stops) or auto (sport while it arrives, else the
            estimator; logged).
        contact_force: the estimator's stance threshold on rt/lowstate foot_force.
        log: event log (JSON lines; default results/deploy/events.jsonl).
        record: per-tick record (.npz) to write at exit.
        connect_timeout: give up after this long without rt/lowstate (s).
        rt_priority: run under SCHED_RR at this priority (1..99; needs root; 0: off).
        release_sport_mode: when the motion switcher names a built-in controller, release
            it (the sport service's StandDown, then ReleaseMode, until CheckMode names no
            mode, as Unitree's examples do) instead of refusing.
        skip_mode_check: do not ask the motion switcher (only for firmware without it: you
            vouch that the sport mode is off).
        yes: skip the operator's goes (tests and scripted rehearsals); the stops stay.
        dry_run: every check, then the state every 2 s until --duration or a stop; nothing
            is sent.
        keyboard: read the operator's keys from this terminal (Enter: go; any other key:
            stop); --no-keyboard: the remote only.
    """
    from riskloco.deploy.estimator import EstimatorConfig
    from riskloco.deploy.runner import DeployConfig

    paths = _policy_paths(policy, interface, family, select)
    if log is None:  # the default event log, checked like a given one
        OutputFile().check_path("--log", "results/deploy/events.jsonl")
    safety = _safety_config(ramp_s, watchdog_ms, max_tilt_deg, damping_kd)
    cfg = DeployConfig(
        interface=interface,
        domain_id=domain_id,
        duration_s=duration,
        command=(vx, vy, yaw_rate),
        joystick=joystick,
        sport_velocity_frame=sport_velocity_frame,
        velocity_source=velocity_source,
        estimator=EstimatorConfig(contact_force=contact_force),
        stand_s=stand_s,
        connect_timeout_s=connect_timeout,
        safety=safety,
        log=log or "results/deploy/events.jsonl",
        record=record,
        rt_priority=rt_priority,
        yes=yes,
        keyboard=keyboard,
        mode_check=not skip_mode_check,
        release_sport_mode=release_sport_mode,
        dry_run=dry_run,
    )
    _run_deploy(cfg, paths, kp, kd, select, block_steps)


def _policy_paths(
    policy: str | None, interface: str | None, family: tuple[str, ...], select: str | None
) -> list[str]:
    """The policy files to deploy (POLICY, or the family), after the checks of the flags
    that name them and the interface; ValueError naming what is wrong."""
    if interface is None:
        raise ValueError(
            "--interface is required: the network interface wired to the Go2 (e.g. eth0, "
            "see `ip addr`: the one on 192.168.123.x), or lo for `riskloco sim-bridge`"
        )
    from riskloco.rl.checkpoint import expand_alpha_specs, split_alpha_spec

    if policy is not None and family:
        raise ValueError("give either POLICY or --family, not both")
    if policy is not None and "," in str(policy).rpartition("@")[2]:
        for one in expand_alpha_specs([policy]):
            split_alpha_spec(one)  # a malformed level is named as such
        raise ValueError(
            f"POLICY {policy}: one policy runs at one level; give FILE@ALPHA, or the levels "
            "as a family to select among (--family FILE@0.05,0.25,1 --select eb-ucb)"
        )
    paths = expand_alpha_specs(list(family)) if family else ([policy] if policy else [])
    if not paths:
        raise ValueError("no policy given: pass POLICY (.pt or .onnx) or --family P1 P2 ...")
    if len(paths) > 1 and select is None:
        raise ValueError("--family with several policies needs --select (e.g. eb-ucb)")
    return paths


def _safety_config(
    ramp_s: float, watchdog_ms: float, max_tilt_deg: float, damping_kd: float
) -> SafetyConfig:
    """The safety layer's limits from the command line's units (ms, degrees; --watchdog-ms's
    domain, (0, 500], is its flag's, checked before the command runs)."""
    import math

    from riskloco.deploy.safety import SafetyConfig

    return SafetyConfig(
        ramp_s=ramp_s,
        watchdog_s=watchdog_ms / 1000.0,
        max_tilt_rad=math.radians(max_tilt_deg),
        damping_kd=damping_kd,
    )


def _run_deploy(
    cfg: DeployConfig,
    paths: list[str],
    kp: float | None,
    kd: float | None,
    select: str | None,
    block_steps: int,
) -> None:
    """Load the policies, run the deploy, print its summary (JSON); RuntimeError when it
    stopped in damping for another reason than :data:`~riskloco.deploy.runner.OK_OUTCOMES`."""
    from riskloco.deploy.runner import OK_OUTCOMES, Deployer, load_deploy_policy

    policies = [load_deploy_policy(p, kp=kp, kd=kd) for p in paths]
    _logging()
    dep = Deployer(cfg, policies, select=select, block_steps=block_steps)
    summary = dep.run()
    try:  # after a dropped ssh session (SIGHUP) the terminal may be gone
        print(json.dumps(summary, indent=1, default=str), flush=True)
    except OSError:
        pass
    outcome = summary["outcome"]
    if outcome not in OK_OUTCOMES:
        raise RuntimeError(f"stopped in damping mode: {outcome} (see the event log {cfg.log})")


def sim_bridge(
    scene: Literal["flat", "rough", "incline", "ramp", "grass"] = "flat",
    variant: Literal["fast", "accurate"] = "fast",
    interface: str = "lo",
    domain_id: int = 0,
    rate_hz: float = 200.0,
    state_hz: float = 500.0,
    duration: float | None = None,
    record: Annotated[str | None, Maybe(OutputFile(suffixes=(".npz",)))] = None,
    start: Literal["lying", "stand"] = "lying",
    sport_mode: str = "",
    sport_velocity_frame: Literal["world", "body"] = "world",
    sport_state: bool = False,
    seed: int = 0,
    rt_priority: int = 0,
) -> None:
    """The Go2 in MuJoCo behind the robot's DDS topics (rt/lowstate out at 500 Hz; rt/lowcmd
    in, applied as the motors do; the motion switcher's RPC answered): a rehearsal for
    `riskloco deploy`. By default a Go2 whose sport mode is released.

    Args:
        scene: terrain (riskloco.sim scenes; flat = plane).
        variant: contact model (fast = the training's, or accurate).
        interface: DDS network interface (keep lo).
        domain_id: DDS domain id.
        rate_hz: physics steps per second (200 = the training's 5 ms).
        state_hz: rt/lowstate messages per second (500 = the Go2's; the newest physics
            state each time).
        duration: stop after this many seconds (default: until Ctrl-C).
        record: write the true base trajectory (.npz) here at exit.
        start: lying (legs folded on the ground) or stand (the training's spawn pose).
        sport_mode: the built-in controller that owns the motors at start, as the motion
            switcher names it (e.g. normal, as a Go2 after boot; default: none, released).
            While one does, rt/sportmodestate is published and rt/lowcmd is not applied.
        sport_velocity_frame: frame of the published sport-mode velocity.
        sport_state: publish rt/sportmodestate even when released (a firmware that keeps
            it), to rehearse deploy --velocity-source sport.
        seed: scene seed.
        rt_priority: run under SCHED_RR at this priority (1..99; needs root; 0: off).
    """
    from riskloco.deploy.bridge import BridgeConfig, SimBridge

    cfg = BridgeConfig(
        scene=scene,
        variant=variant,
        interface=interface,
        domain_id=domain_id,
        rate_hz=rate_hz,
        state_hz=state_hz,
        duration_s=duration,
        record=record,
        start=start,
        sport_mode=sport_mode,
        sport_velocity_frame=sport_velocity_frame,
        sport_state=sport_state,
        seed=seed,
        rt_priority=rt_priority,
    )
    bridge = SimBridge(cfg)
    mode = f"sport mode {sport_mode!r} owns the motors" if sport_mode else "sport mode released"
    print(
        f"sim-bridge: Go2 on {scene} ({variant}), physics {rate_hz:g} Hz, rt/lowstate "
        f"{state_hz:g} Hz, {mode}, DDS domain {domain_id} on {interface}; Ctrl-C to stop",
        file=sys.stderr,
        flush=True,
    )
    try:
        summary = bridge.run()
    finally:
        bridge.close()
    print(json.dumps(summary, indent=1, default=str))


COMMANDS = {"deploy": deploy, "sim-bridge": sim_bridge}
"""Subcommands for :mod:`riskloco.cli`."""
