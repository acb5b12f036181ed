"""Benchmark of the deploy loop over DDS: latency (state in to command out) and jitter.

Runs ``riskloco sim-bridge`` and ``riskloco deploy`` as two processes on ``lo`` (a domain of
their own) for ``seconds`` of policy, then prints, from the deploy's per-tick record:

* latency: from the arrival of the ``rt/lowstate`` sample the tick used (taken by the
  reader thread, before decoding) to the return of the ``rt/lowcmd`` write;
* period: the time between consecutive commands (target 20 ms) and its jitter (standard
  deviation and the largest deviation from 20 ms);
* the bridge's real-time factor and step rate.

``riskloco bench deploy [--seconds 10] [--policy PATH] [--rt-priority 20]`` (or
``python -m riskloco.deploy.bench`` with the same flags).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path
from typing import Annotated, Literal

import numpy as np

from riskloco.domains import Int
from riskloco.limits import PolicyFile, Seconds

__all__ = ["run", "bench_deploy", "main"]


def run(
    policy: str | None = None,
    seconds: float = 10.0,
    rt_priority: int = 0,
    velocity_source: str = "estimator",
) -> dict:
    """Measure one rehearsal; returns the figures (see the module docstring)."""
    from riskloco.deploy.loopback import run_loopback

    if policy is None:
        from riskloco.policies import shipped_family

        policy = next(p for p in shipped_family() if Path(p).name == "ppo.pt")
    with tempfile.TemporaryDirectory(prefix="riskloco-bench-deploy-") as tmp:
        r = run_loopback(
            policy,
            seconds=seconds,
            vx=0.5,
            workdir=tmp,
            rt_priority=rt_priority,
            deploy_args=("--velocity-source", velocity_source),
            # a Go2 whose sport mode is released publishes no rt/sportmodestate; for sport and
            # auto the bridge keeps it (a firmware that does)
            bridge_args=() if velocity_source == "estimator" else ("--sport-state",),
        )
        if r.returncode != 0:
            raise RuntimeError(f"deploy failed: {(Path(tmp) / 'deploy.err').read_text()[-1500:]}")
        rec = np.load(Path(tmp) / "deploy.npz")
        walking = rec["state"] == "running"
        lat = (rec["sent"] - rec["arrival"])[walking] * 1e3
        per = np.diff(rec["sent"][walking]) * 1e3
    pct = lambda a, q: float(np.percentile(a, q))  # noqa: E731
    return {
        "policy": str(policy),
        "seconds": seconds,
        "rt_priority": rt_priority,
        "ticks": int(walking.sum()),
        "latency_ms": {
            "mean": float(lat.mean()),
            "p50": pct(lat, 50),
            "p99": pct(lat, 99),
            "max": float(lat.max()),
        },
        "period_ms": {
            "mean": float(per.mean()),
            "std": float(per.std()),
            "p1": pct(per, 1),
            "p99": pct(per, 99),
            "max_abs_dev": float(np.abs(per - 20.0).max()),
        },
        "bridge": {
            "realtime_factor": r.bridge.get("realtime_factor"),
            "steps_per_s": r.bridge.get("steps", 0) / max(r.bridge.get("wall_s", 1.0), 1e-9),
            "crc_errors": r.bridge.get("crc_errors"),
        },
        "tracking_error": r.metrics.get("tracking_error"),
        "velocity_source": velocity_source,
        "estimator_us": r.deploy.get("estimator_us"),
        "estimator_rms_xy": r.metrics.get("est_rms_xy"),
    }


def bench_deploy(
    seconds: Seconds = 10.0,
    policy: PolicyFile = None,
    rt_priority: Annotated[int, Int(0, 99)] = 0,
    velocity_source: Literal["estimator", "sport", "auto"] = "estimator",
) -> None:
    """The deploy loop over DDS against the sim bridge on lo: latency (state in to command
    out) and period jitter.

    Args:
        seconds: policy time (s).
        policy: policy file (default: the shipped PPO).
        rt_priority: SCHED_RR priority of both processes (0: the default scheduler).
        velocity_source: the deploy's --velocity-source (sport and auto: the bridge keeps
            publishing rt/sportmodestate, as a firmware that does).
    """
    if not seconds > 0:
        raise ValueError(f"seconds must be > 0, got {seconds}")
    out = run(policy, seconds, rt_priority, velocity_source)
    L, P = out["latency_ms"], out["period_ms"]
    print(
        f"deploy loop over DDS ({out['ticks']} ticks, rt_priority {rt_priority}): latency "
        f"state in -> command out mean {L['mean']:.2f} ms, p50 {L['p50']:.2f}, p99 "
        f"{L['p99']:.2f}, max {L['max']:.2f}; period mean {P['mean']:.2f} ms, jitter std "
        f"{P['std']:.2f} ms, p1..p99 {P['p1']:.2f}..{P['p99']:.2f}, max |dev| "
        f"{P['max_abs_dev']:.2f} ms; bridge {out['bridge']['steps_per_s']:.1f} steps/s "
        f"(real-time factor {out['bridge']['realtime_factor']:.3f}); velocity from "
        f"{velocity_source}, estimator {out['estimator_us']['mean']:.0f} us per state "
        f"(max {out['estimator_us']['max']:.0f}), its RMS error (x, y) "
        f"{out['estimator_rms_xy']:.3f} m/s"
    )
    print(json.dumps(out, indent=1))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=10.0, help="policy time (s)")
    ap.add_argument("--policy", default=None, help="policy file (default: the shipped PPO)")
    ap.add_argument("--rt-priority", type=int, default=0, help="SCHED_RR priority (0: off)")
    ap.add_argument(
        "--velocity-source", default="estimator", choices=("estimator", "sport", "auto"),
        help="the deploy's --velocity-source",
    )  # fmt: skip
    a = ap.parse_args(argv)
    bench_deploy(a.seconds, a.policy, a.rt_priority, a.velocity_source)
    return 0


if __name__ == "__main__":
    sys.exit(main())
