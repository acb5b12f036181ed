"""Rehearsal over DDS on this machine: ``riskloco sim-bridge`` plus ``riskloco deploy`` as two
processes on the loopback interface, and the same policy run in-process for comparison.

Used by the end-to-end tests (tests/deploy/test_loopback.py) and the latency benchmark
(:mod:`riskloco.deploy.bench`). Each run takes a DDS domain id no other run on this machine
holds (:func:`reserve_domain`), so runs may go in parallel and never meet the Go2's domain 0.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import math
import os
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "reserve_domain",
    "LoopbackRun",
    "run_loopback",
    "BridgeProcess",
    "deploy_command",
    "inprocess_reference",
    "tracking_metrics",
    "velocity_errors",
    "read_events",
]

DOMAIN_RANGE = (100, 232)
"""Domain ids handed out to rehearsals (the Go2 uses 0)."""


@contextlib.contextmanager
def reserve_domain(lo: int = DOMAIN_RANGE[0], hi: int = DOMAIN_RANGE[1]) -> Iterator[int]:
    """A DDS domain id in [lo, hi] that no other holder on this machine has, held (by an
    exclusive lock on a file in the temp folder) until the block ends."""
    root = Path(tempfile.gettempdir())
    start = (os.getpid() * 7919 + time.monotonic_ns()) % (hi - lo + 1)
    for k in range(hi - lo + 1):
        d = lo + (start + k) % (hi - lo + 1)
        f = open(root / f"riskloco-dds-domain-{d}.lock", "a+")  # noqa: SIM115
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            f.close()
            continue
        try:
            yield d
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)
            f.close()
        return
    raise RuntimeError(f"every DDS domain id in [{lo}, {hi}] is held by another run")


def _cli() -> list[str]:
    return [sys.executable, "-m", "riskloco.cli"]


class BridgeProcess:
    """``riskloco sim-bridge`` in a subprocess (stdout/stderr to files in ``workdir``)."""

    def __init__(self, workdir: Path, domain_id: int, *args: str, rt_priority: int = 0):
        self.workdir = Path(workdir)
        self.record = self.workdir / "bridge.npz"
        self.out = open(self.workdir / "bridge.out", "w")  # noqa: SIM115
        self.err = open(self.workdir / "bridge.err", "w")  # noqa: SIM115
        cmd = [
            *_cli(),
            "sim-bridge",
            "--domain-id",
            str(domain_id),
            "--interface",
            "lo",
            "--record",
            str(self.record),
            "--rt-priority",
            str(rt_priority),
            *args,
        ]
        self.proc = subprocess.Popen(cmd, stdout=self.out, stderr=self.err, cwd=self.workdir)

    def stop(self, sig: int = signal.SIGTERM, timeout: float = 20.0) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
        self.out.close()
        self.err.close()
        return int(self.proc.returncode)

    def summary(self) -> dict[str, Any]:
        try:
            return json.loads((self.workdir / "bridge.out").read_text())
        except (OSError, ValueError):
            return {}


def deploy_command(
    policy: str | Path,
    domain_id: int,
    workdir: Path,
    *args: str,
    rt_priority: int = 0,
    yes: bool = True,
) -> list[str]:
    """The ``riskloco deploy`` command line of a rehearsal (interface ``lo``; ``yes``: no
    operator's go, as a scripted run)."""
    return [
        *_cli(),
        "deploy",
        str(policy),
        "--interface",
        "lo",
        "--domain-id",
        str(domain_id),
        "--log",
        str(Path(workdir) / "events.jsonl"),
        "--record",
        str(Path(workdir) / "deploy.npz"),
        "--rt-priority",
        str(rt_priority),
        *(("--yes",) if yes else ()),
        *args,
    ]


def read_events(path: str | Path) -> list[dict[str, Any]]:
    """The JSON lines of an event log."""
    p = Path(path)
    if not p.is_file():
        return []
    return [json.loads(line) for line in p.read_text().splitlines() if line.strip()]


def tracking_metrics(
    v_b: np.ndarray, command: np.ndarray, fell: np.ndarray | None = None
) -> dict[str, float]:
    """``tracking_error``: mean ||cmd_xy - v_xy|| (m/s, base frame) over the samples;
    ``vx_mean``; ``fell``: any fall."""
    v_b = np.asarray(v_b, np.float64).reshape(-1, 3)
    command = np.broadcast_to(np.asarray(command, np.float64), v_b.shape)
    err = np.linalg.norm(command[:, :2] - v_b[:, :2], axis=1)
    return {
        "tracking_error": float(err.mean()) if err.size else float("nan"),
        "vx_mean": float(v_b[:, 0].mean()) if err.size else float("nan"),
        "fell": bool(np.any(fell)) if fell is not None else False,
        "samples": int(err.size),
    }


@dataclass
class LoopbackRun:
    """What a bridge + deploy rehearsal measured."""

    domain_id: int
    returncode: int
    metrics: dict[str, float]
    deploy: dict[str, Any]
    bridge: dict[str, Any]
    events: list[dict[str, Any]] = field(repr=False)
    workdir: Path = Path(".")

    def names(self) -> list[str]:
        return [e["event"] for e in self.events]


def run_loopback(
    policy: str | Path,
    seconds: float = 10.0,
    vx: float = 0.5,
    workdir: str | Path | None = None,
    scene: str = "flat",
    variant: str = "fast",
    rt_priority: int = 0,
    domain_id: int | None = None,
    timeout_s: float = 120.0,
    deploy_args: tuple[str, ...] = (),
    bridge_args: tuple[str, ...] = (),
) -> LoopbackRun:
    """Bridge and deploy for ``seconds`` of policy at ``vx`` (``deploy_args`` and
    ``bridge_args``: more flags for each, e.g. ``("--velocity-source", "estimator")`` and
    ``("--no-sport-state",)``); the tracking error and falls are measured on the bridge's true
    base velocity over the policy's time (from the deploy's ``policy_start`` event to its
    damping), and the velocities the deploy saw against the true one
    (:func:`velocity_errors`)."""
    if workdir is None:
        workdir = Path(tempfile.mkdtemp(prefix="riskloco-loopback-"))
    workdir = Path(workdir).resolve()
    workdir.mkdir(parents=True, exist_ok=True)
    policy = Path(policy).resolve()
    with contextlib.ExitStack() as stack:
        if domain_id is None:
            domain_id = stack.enter_context(reserve_domain())
        bridge = BridgeProcess(
            workdir,
            domain_id,
            "--scene",
            scene,
            "--variant",
            variant,
            *bridge_args,
            rt_priority=rt_priority,
        )
        try:
            cmd = deploy_command(
                policy,
                domain_id,
                workdir,
                "--vx",
                str(vx),
                "--duration",
                str(seconds),
                "--stand-s",
                "0.5",
                "--damping-kd",
                "5",
                *deploy_args,
                rt_priority=rt_priority,
            )
            with open(workdir / "deploy.out", "w") as out, open(workdir / "deploy.err", "w") as err:
                proc = subprocess.run(
                    cmd,
                    stdin=subprocess.DEVNULL,
                    stdout=out,
                    stderr=err,
                    cwd=workdir,
                    timeout=timeout_s,
                )
        finally:
            bridge.stop()
    events = read_events(workdir / "events.jsonl")
    try:
        dep = json.loads((workdir / "deploy.out").read_text())
    except (OSError, ValueError):
        dep = {}
    metrics = _loopback_metrics(events, bridge.record, workdir / "deploy.npz", vx)
    return LoopbackRun(domain_id, proc.returncode, metrics, dep, bridge.summary(), events, workdir)


def _loopback_metrics(
    events: list[dict[str, Any]], bridge_record: Path, deploy_record: Path, vx: float
) -> dict[str, float]:
    """The walk's tracking metrics on the bridge's true base velocity from the deploy's
    ``policy_start`` to its damping, the bridge's counters and, with the deploy's record,
    :func:`velocity_errors` (empty before the policy started or without the bridge's
    record)."""
    metrics: dict[str, float] = {}
    starts = [e for e in events if e["event"] == "policy_start"]
    damp = [e for e in events if e["event"] == "damping"]
    if starts and bridge_record.is_file():
        rec = np.load(bridge_record)
        t0 = starts[0]["t"]
        t1 = damp[0]["t"] if damp else float("inf")
        sel = (rec["wall"] >= t0) & (rec["wall"] < t1)
        metrics = tracking_metrics(rec["base_lin_vel_b"][sel], [vx, 0.0, 0.0], rec["fell"][sel])
        metrics["walk_s"] = float(min(t1, rec["wall"][-1]) - t0)
        metrics["bridge_crc_errors"] = int(rec["crc_errors"])
        metrics["bridge_commands_applied"] = int(rec["commands_applied"])
        if deploy_record.is_file():
            metrics.update(velocity_errors(deploy_record, bridge_record))
    return metrics


def velocity_errors(deploy_record: str | Path, bridge_record: str | Path) -> dict[str, float]:
    """RMS errors (m/s) against the bridge's true base velocity at each tick the policy ran
    (the true velocity of the newest bridge step before the state's arrival): ``obs_vel_rms``
    of the velocity in the policy's observation (3 axes), ``est_rms_xy`` / ``est_rms_z`` of
    the estimator's output, ``sport_rms_xy`` of the sport-mode estimate (NaN without one)."""
    dep = np.load(deploy_record)
    br = np.load(bridge_record)
    walking = ~np.isnan(dep["obs"][:, 0])
    if not walking.any() or len(br["wall"]) == 0:
        return {}
    t = dep["arrival"][walking] + float(dep["wall_minus_mono"])
    idx = np.clip(np.searchsorted(br["wall"], t) - 1, 0, len(br["wall"]) - 1)
    true = br["base_lin_vel_b"][idx]
    out = {"obs_vel_rms": float(np.sqrt(np.mean((dep["obs"][walking, 0:3] - true) ** 2)))}
    if "v_est" in dep.files:
        e = dep["v_est"][walking] - true
        out["est_rms_xy"] = float(np.sqrt(np.mean(e[:, :2] ** 2)))
        out["est_rms_z"] = float(np.sqrt(np.mean(e[:, 2] ** 2)))
        s = dep["v_sport"][walking] - true
        ok = ~np.isnan(s[:, 0])
        out["sport_rms_xy"] = float(np.sqrt(np.mean(s[ok, :2] ** 2))) if ok.any() else math.nan
    return out


def inprocess_reference(
    policy: str | Path,
    seconds: float = 10.0,
    vx: float = 0.5,
    variant: str = "fast",
    scene: str = "plane",
) -> dict[str, float]:
    """The same policy in-process on the same physics (:class:`riskloco.deploy.robot.SimRobot`:
    one BatchSim world, the training's 5 ms x 4 step, the policy's gains, no noise), from the
    training's standing start: tracking error and falls as in :func:`tracking_metrics`."""
    import torch

    from riskloco.deploy.robot import PolicyController, SimRobot
    from riskloco.deploy.runner import load_deploy_policy

    torch.set_num_threads(1)
    lp = load_deploy_policy(policy)
    robot = SimRobot(variant=variant, scene=scene)
    ctrl = PolicyController(lp.policy, lp.action_scale, lp.clip_actions)
    cmd = np.array([vx, 0.0, 0.0])
    steps = int(round(seconds / robot.control_dt))
    vs, fell = [], []
    for _ in range(steps):
        s = robot.read_state()
        robot.send_joint_targets(ctrl(s, cmd), lp.kp, lp.kd)
        f = robot.frame
        vs.append(f.base_lin_vel_b[0].numpy().astype(np.float64))
        tilt = math.acos(max(-1.0, min(1.0, -float(f.projected_gravity_b[0, 2]))))
        h = float(f.base_pos_w[0, 2]) - float(robot.sim.ground_height(f.base_pos_w[:, :2])[0])
        fell.append(bool(f.base_contact[0]) or tilt > 1.0 or h < 0.12)
    out = tracking_metrics(np.array(vs), cmd, np.array(fell))
    out["walk_s"] = steps * robot.control_dt
    return out
