"""The torch thread counts of training: the rollout's (``runner.num_threads``) and the
update's (``runner.update_threads``), each fixed or measured (:class:`ThreadChoice`), and the
labels benchmarks print for them. Moved out of :mod:`riskloco.rl.runner`, which only asks
:class:`ThreadChoice` for a count before each rollout and update and reports the time."""

from __future__ import annotations

import collections
import contextlib
import os
from collections.abc import Iterator
from typing import Any

import torch

__all__ = [
    "ThreadChoice",
    "cores",
    "mark_forked",
    "rollout_threads",
    "rollout_threads_label",
    "threads_label",
    "torch_threads",
    "update_threads",
]


def cores() -> int:
    """Every core: the most threads a measured choice tries."""
    return max(1, os.cpu_count() or 1)


def update_threads(rc: Any) -> int:
    """torch threads of the PPO update when fixed (``rc.update_threads`` > 0), or the most the
    automatic choice tries (every core) when it is 0."""
    n = int(getattr(rc, "update_threads", 0) or 0)
    return n if n > 0 else cores()


def rollout_threads(rc: Any, overlap: bool = False) -> int:
    """The rollout's torch threads when fixed (``rc.num_threads`` > 0), 0 when measured; with
    ppo.overlap the rollout shares the cores with the update and is never measured (0 means
    1)."""
    n = int(getattr(rc, "num_threads", 1) or 0)
    return max(n, 1) if overlap else n


def threads_label(rc: Any) -> str:
    """How the update's threads are chosen, for a benchmark's header."""
    n = int(getattr(rc, "update_threads", 0) or 0)
    return str(n) if n > 0 else f"1 or {update_threads(rc)} (measured)"


def rollout_threads_label(rc: Any, overlap: bool = False) -> str:
    """How the rollout's torch threads are chosen (``rc.num_threads``; with ppo.overlap a
    measured choice is 1 thread), for a benchmark's header."""
    n = rollout_threads(rc, overlap)
    return str(n) if n > 0 else f"1 or {cores()} (measured)"


#: set in a process forked after this module was imported: GNU OpenMP's thread pool does not
#: survive a fork, and a multi-threaded torch op in the child can hang for good (seen: the
#: SIGKILL test's forked trainer stopped in its first 2-thread update), so a forked child
#: keeps the update on one thread
_FORKED = False


def mark_forked() -> None:
    global _FORKED
    _FORKED = True


os.register_at_fork(after_in_child=mark_forked)


class ThreadChoice:
    """The torch thread count of the update (``runner.update_threads``) or of the rollout
    (``runner.num_threads``), fixed or measured.

    A count > 0 fixes it. ``0`` measures: after ``skip`` unmeasured calls (warm-up), the next
    ``2 probes`` calls (updates, or rollouts) alternate 1 thread and every core, the count
    with the lower mean time is kept, and every ``reprobe`` calls one runs on the other count,
    whose mean over its last ``probes`` calls takes over when it is lower. On an idle machine
    every core wins for the update (the cores are free while it runs, about 2x) and, with
    OpenMP's idle spin capped (``GOMP_SPINCOUNT``, set by ``import riskloco``), for the
    rollout by a few percent, which one noisy rollout each cannot tell (hence its probes > 1);
    on a machine busy with other processes, OpenMP threads wait on each other and one thread
    can be several times faster, which this catches instead of leaving a fixed guess in place.
    A rollout's time counts MuJoCo's steps too, so a thread that spins on a core the physics
    needs shows up in it.
    """

    def __init__(self, fixed: int, cores: int, reprobe: int = 100, probes: int = 1, skip: int = 0):
        self.fixed = int(fixed)
        self.options = (1, max(1, int(cores)))
        self.reprobe = int(reprobe)
        self.probes, self.skip = max(1, int(probes)), max(0, int(skip))
        self.best = self.options[-1] if self.fixed <= 0 else self.fixed
        self.seconds: dict[int, collections.deque[float]] = {}
        self._n = 0

    def next(self) -> int:
        """The thread count for the coming call (1 in a forked child: see ``_FORKED``)."""
        if _FORKED and (self.fixed <= 0 or self.fixed > 1):
            return 1
        if self.fixed > 0 or self.options[0] == self.options[1]:
            return self.best
        k = self._n - self.skip
        if k < 0:
            return self.options[0]
        if k < 2 * self.probes:
            return self.options[k % 2]
        if self._n % self.reprobe == 0:
            return self.options[0] if self.best == self.options[1] else self.options[1]
        return self.best

    def record(self, threads: int, seconds: float) -> None:
        """The call just run on ``threads`` took ``seconds``."""
        n, self._n = self._n, self._n + 1
        if self.fixed > 0 or n < self.skip:
            return
        self.seconds.setdefault(threads, collections.deque(maxlen=self.probes)).append(seconds)
        if len(self.seconds) == 2:
            self.best = min(self.seconds, key=lambda t: sum(self.seconds[t]) / len(self.seconds[t]))


@contextlib.contextmanager
def torch_threads(n: int) -> Iterator[None]:
    """torch's intra-op threads set to ``n`` inside the block, restored after."""
    before = torch.get_num_threads()
    if n != before:
        torch.set_num_threads(n)
    try:
        yield
    finally:
        if n != before:
            torch.set_num_threads(before)
