"""Raw physics throughput of BatchSim: ``riskloco bench sim`` (not a test: prints figures).

env steps/s = control steps x worlds per second, decimation 4 (dt 0.005), nthread = cores,
random joint targets around the home pose (std 0.3 rad, a random-action policy), both
contact variants, N = 256, 1024, 4096, with and without the warm start kept between control
steps. Also: the same loop on mujoco.rollout.Rollout (the alternative engine; it returns no
warm start) and the memory of N per-world model copies (what per-world parameters would cost
with rollout's sequence-of-models path).

    riskloco bench sim [--steps 40] [--sizes 256 1024 4096] [--quick]
"""

from __future__ import annotations

import copy
import os
import resource
import time
from typing import Literal

import mujoco
import numpy as np
import torch
from mujoco import rollout

from riskloco.limits import Count, WorldSizes
from riskloco.robots import go2
from riskloco.sim import BatchSim, SimConfig

__all__ = ["bench_sim", "bench_batchsim", "bench_rollout", "model_copy_memory"]


def _targets(n: int, steps: int, seed: int = 0) -> list[torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    base = torch.as_tensor(go2.DEFAULT_JOINT_POS, dtype=torch.float32)
    return [base + 0.3 * torch.randn(n, 12, generator=g) for _ in range(steps)]


def bench_batchsim(variant: str, n: int, steps: int, warmstart: bool, repeat: int = 2) -> float:
    """Best of ``repeat`` timed runs of ``steps`` control steps (after 5 to settle)."""
    sim = BatchSim(SimConfig(variant=variant, warmstart=warmstart), num_worlds=n)
    acts = _targets(n, steps + 5)
    best = 0.0
    for _ in range(repeat):
        sim.reset_worlds(torch.arange(n), sim.default_qpos.repeat(n, 1), torch.zeros(n, 18))
        for a in acts[:5]:  # settle
            sim.step(a)
        t0 = time.perf_counter()
        for a in acts[5:]:
            sim.step(a)
        best = max(best, n * steps / (time.perf_counter() - t0))
    return best


def bench_rollout(variant: str, n: int, steps: int) -> float:
    """The same loop on mujoco.rollout.Rollout, state arrays carried between control steps."""
    sim = BatchSim(SimConfig(variant=variant), num_worlds=1)
    m = sim.model
    nthread = os.cpu_count() or 1
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    d = mujoco.MjData(m)
    d.qpos[:] = sim.default_qpos.numpy()
    st = np.zeros(mujoco.mj_stateSize(m, spec))
    mujoco.mj_getState(m, d, st, spec)
    state = np.tile(st, (n, 1))
    datas = [mujoco.MjData(m) for _ in range(nthread)]
    out_s = np.empty((n, 4, st.size))
    out_sd = np.empty((n, 4, m.nsensordata))
    acts = _targets(n, steps + 5)
    kp, kd = np.full(12, 25.0), np.full(12, 0.5)
    emf = sim.cfg.motor.per_joint()[2]
    go2.write_gains(m.actuator_gainprm, m.actuator_biasprm, kp, kd, emf)
    with rollout.Rollout(nthread=nthread) as r:
        for k, a in enumerate(acts):
            if k == 5:
                t0 = time.perf_counter()
            ctrl = go2.motor_ctrl(a.numpy().astype(np.float64), emf)[:, None, :]
            r.rollout(m, datas, state, ctrl, nstep=4, state=out_s, sensordata=out_sd)
            state[:] = out_s[:, -1]
    return n * steps / (time.perf_counter() - t0)


def _rss_mb() -> float:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def model_copy_memory(variant: str, n: int) -> tuple[float, float, float]:
    """(MB per model (MuJoCo's nbuffer), MB for n copies by RSS growth, seconds)."""
    m = BatchSim(SimConfig(variant=variant), num_worlds=1).model
    before = _rss_mb()
    t0 = time.perf_counter()
    copies = [copy.copy(m) for _ in range(n)]
    dt = time.perf_counter() - t0
    after = _rss_mb()
    del copies
    return m.nbuffer / 2**20, after - before, dt


def bench_sim(
    steps: Count = 40,
    sizes: WorldSizes = (256, 1024, 4096),
    variants: tuple[Literal["fast", "accurate"], ...] = ("fast", "accurate"),
    quick: bool = False,
) -> None:
    """Raw BatchSim physics throughput (env steps/s), warm start kept or not, both contact
    variants; then the mujoco.rollout baseline and the memory of per-world model copies.

    Args:
        steps: timed control steps per point.
        sizes: numbers of worlds N.
        variants: contact models.
        quick: skip the rollout baseline and the memory figures.
    """
    if steps < 1 or not sizes or min(sizes) < 1:
        raise ValueError(f"--steps and --sizes must be integers >= 1, got {steps}, {sizes}")
    cores = os.cpu_count()
    print(f"mujoco {mujoco.__version__}, {cores} cores, nthread={cores}, dt 0.005, decimation 4")
    print(f"{'variant':9s} {'N':>5s} {'warm start':>12s} {'no warm start':>14s}  (env steps/s)")
    for variant in variants:
        for n in sizes:
            ws = bench_batchsim(variant, n, steps, True)
            nows = bench_batchsim(variant, n, steps, False)
            print(f"{variant:9s} {n:5d} {ws:12.0f} {nows:14.0f}", flush=True)
    if quick:
        return
    print("\nmujoco.rollout.Rollout, same loop (no warm start carried), N = 1024:")
    for variant in variants:
        print(
            f"  {variant:9s} {bench_rollout(variant, 1024, steps):8.0f} env steps/s",
            flush=True,
        )
    print("\nper-world model copies (copy.copy(MjModel)), N = 1024:")
    for variant in variants:
        per, total, dt = model_copy_memory(variant, 1024)
        print(
            f"  {variant:9s} {per:.3f} MB each (nbuffer), RSS +{total:.0f} MB for all,"
            f" made in {dt:.2f} s"
        )
