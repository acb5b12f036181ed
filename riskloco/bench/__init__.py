"""Benchmarks that print measured figures (never timed unit tests): ``riskloco bench NAME``.

Each benchmark is a function with a typed signature in its own module; :data:`BENCHMARKS`
maps the command name to ``"module:function"`` so ``riskloco bench`` imports only the one it
runs. The ``benchmarks/`` scripts of a source checkout are one-line calls into these.

* ``env``: the Go2 env's throughput beside the raw physics inside it (:mod:`.env`)
* ``sim``: raw BatchSim physics throughput, warm start on and off (:mod:`.sim`)
* ``update``: seconds per PPO update on synthetic Go2-sized rollouts (:mod:`.update`)
* ``bandit``: regret on synthetic arms and the decision cost per step (:mod:`.bandit`)
* ``walk``: wall time and env steps until a policy trained from scratch walks (:mod:`.walk`)
* ``peer``: riskloco's PPO beside rsl_rl's on the same env, time to walk and throughput
  (:mod:`.peer`; needs the extra ``riskloco[peers]``)
* ``profile``: where a training iteration's time goes, rollout and update (:mod:`.profile`)
* ``floor``: the bound on any trainer's throughput here: the env stepped alone plus the bare
  matrix products of the nets and the update (:mod:`.floor`)
* ``contacts``: fast against accurate contacts under a walking policy (:mod:`.contacts`)
* ``deploy``: the deploy loop's latency and jitter over DDS (:mod:`riskloco.deploy.bench`;
  needs the robot extra)
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Callable, Sequence
from typing import Any

#: command name -> "module:function" (the function's signature is the command's flags)
BENCHMARKS: dict[str, str] = {
    "env": "riskloco.bench.env:bench_env",
    "sim": "riskloco.bench.sim:bench_sim",
    "update": "riskloco.bench.update:bench_update",
    "bandit": "riskloco.bench.bandit:bench_bandit",
    "walk": "riskloco.bench.walk:bench_walk",
    "peer": "riskloco.bench.peer:bench_peer",
    "profile": "riskloco.bench.profile:bench_profile",
    "floor": "riskloco.bench.floor:bench_floor",
    "contacts": "riskloco.bench.contacts:run_contacts",
    "deploy": "riskloco.deploy.bench:bench_deploy",
    "estimator": "riskloco.deploy.estimator_bench:bench_estimator",
}

__all__ = ["BENCHMARKS", "load", "main"]


def load(name: str) -> Callable[..., Any]:
    """The benchmark function registered as ``name``."""
    if name not in BENCHMARKS:
        raise ValueError(f"unknown benchmark {name!r}; valid: {', '.join(BENCHMARKS)}")
    mod, fn = BENCHMARKS[name].split(":")
    return getattr(importlib.import_module(mod), fn)


def main(name: str, argv: Sequence[str] | None = None, prog: str | None = None) -> Any:
    """Parse ``argv`` (default ``sys.argv[1:]``) into the benchmark's flags and run it: what
    ``riskloco bench NAME`` and the ``benchmarks/`` scripts call."""
    import tyro

    args = list(sys.argv[1:] if argv is None else argv)
    return tyro.cli(load(name), args=args, prog=prog or f"riskloco bench {name}")
