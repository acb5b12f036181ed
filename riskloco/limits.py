"""The domains of the benchmarks' flags (``riskloco bench ...``), bounded by what this machine
can hold: thread counts by its cores, world counts by the training's limit and by its memory,
durations > 0. Checked by the command line before the first measurement
(:func:`riskloco.domains.check_params`), each message naming the flag a user types."""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import Annotated

from riskloco.domains import SEED, DomainError, Each, Int, Maybe, Real
from riskloco.paths import Checkpoint, OutputDir

__all__ = [
    "CPUS",
    "MAX_THREADS",
    "MAX_WORLDS",
    "memory_bytes",
    "check_memory",
    "Threads",
    "AutoThreads",
    "Worlds",
    "WorldSizes",
    "Seconds",
    "Minutes",
    "Count",
    "Seed",
    "Seeds",
    "Epochs",
    "Hidden",
    "Policy",
    "PolicyFile",
    "OutFolder",
]

#: this machine's cores (os.cpu_count)
CPUS = max(1, os.cpu_count() or 1)
#: the most threads a benchmark may ask for: 4 per core, never above 1024 (a million threads
#: made torch's thread pool segfault)
MAX_THREADS = max(1, min(1024, 4 * CPUS))
#: parallel worlds of a benchmark: the training's limit (riskloco.rl.config.MAX_NUM_ENVS)
MAX_WORLDS = 1 << 16


def memory_bytes() -> int:
    """This machine's physical memory in bytes (0 when unknown)."""
    try:
        return int(os.sysconf("SC_PHYS_PAGES")) * int(os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):  # pragma: no cover - not POSIX
        return 0


def check_memory(flags: str, need: float, share: float = 0.5) -> None:
    """Refuse a benchmark whose arrays would take more than ``share`` of this machine's
    memory: :class:`riskloco.domains.DomainError` naming ``flags`` (the flags that set the
    size), the bytes needed and the bytes there are."""
    mem = memory_bytes()
    if mem and need > share * mem:
        raise DomainError(
            flags,
            f"{need / 2**30:.1f} GiB of arrays",
            f"sizes whose arrays fit in {share:.0%} of this machine's {mem / 2**30:.1f} GiB "
            "of memory",
        )


Threads = Annotated[int, Int(1, MAX_THREADS)]
#: 0: chosen automatically
AutoThreads = Annotated[int, Int(0, MAX_THREADS)]
Worlds = Annotated[int, Int(1, MAX_WORLDS)]
WorldSizes = Annotated[Sequence[int], Each(Int(1, MAX_WORLDS))]
#: a measured duration: > 0 and at most a day
Seconds = Annotated[float, Real(0.0, 86_400.0, lo_open=True)]
Minutes = Annotated[float, Real(0.0, 10_080.0, lo_open=True)]
#: repeats, iterations, steps of a measurement
Count = Annotated[int, Int(1, 10**7)]
Seed = Annotated[int, SEED]
Seeds = Annotated[Sequence[int], Each(SEED)]
Epochs = Annotated[Sequence[int], Each(Int(1, 1000))]
Hidden = Annotated[Sequence[int], Each(Int(1, 8192))]
#: a checkpoint, or None (the benchmark's own)
Policy = Annotated[str | None, Maybe(Checkpoint())]
#: a checkpoint (.pt) or an ONNX policy; an alpha-conditioned one as FILE@ALPHA
PolicyFile = Annotated[str | None, Maybe(Checkpoint(suffixes=(".pt", ".onnx"), what="policy"))]
OutFolder = Annotated[str, OutputDir()]
