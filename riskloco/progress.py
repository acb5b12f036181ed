"""Progress lines with an ETA: the one progress reporter of training, sweeps and studies
(evaluate, study robustness/hardware/bandit/risk, reproduce).

The work is known up front in some unit (iterations, world-steps simulated, runs trained),
so the ETA is the remaining work at the rate measured so far. Lines go to stdout, flushed,
at most every ``min_interval_s`` seconds (plus one line whenever a task finishes), so a log
file or a terminal shows where a five-minute evaluation is without a progress-bar library.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from typing import TextIO

__all__ = ["Progress", "format_duration"]


def format_duration(seconds: float) -> str:
    """``'42s'``, ``'3m05s'``, ``'1h02m'`` (``'?'`` when unknown)."""
    if seconds != seconds or seconds < 0 or seconds == float("inf"):
        return "?"
    s = int(round(seconds))
    if s < 60:
        return f"{s}s"
    if s < 3600:
        return f"{s // 60}m{s % 60:02d}s"
    return f"{s // 3600}h{(s % 3600) // 60:02d}m"


class Progress:
    """Work-based progress with an ETA.

    Args:
        total: total work (any unit, e.g. world-steps), > 0.
        label: prefix of every line (e.g. ``"evaluate"``).
        enabled: False makes every call a no-op.
        min_interval_s: smallest time between two intermediate lines.
        stream: where lines go (default ``sys.stdout``).
        clock: time source (tests pass a fake one).
    """

    def __init__(
        self,
        total: float,
        label: str,
        *,
        enabled: bool = True,
        min_interval_s: float = 10.0,
        stream: TextIO | None = None,
        clock: Callable[[], float] = time.perf_counter,
    ) -> None:
        self.total = float(max(total, 1e-12))
        self.label = label
        self.enabled = enabled
        self.min_interval_s = float(min_interval_s)
        self.stream = stream
        self.clock = clock
        self.done = 0.0
        self.t0 = clock()
        self._last = -float("inf")
        self._skipped = 0.0  # work reused from earlier runs: not part of the measured rate

    @property
    def elapsed(self) -> float:
        return self.clock() - self.t0

    def eta(self) -> float:
        """Seconds left at the rate measured so far (NaN before any work was timed)."""
        worked = self.done - self._skipped
        if worked <= 0:
            return float("nan")
        rate = worked / max(self.elapsed, 1e-9)
        return max(self.total - self.done, 0.0) / rate

    def line(self, what: str = "") -> str:
        pct = 100.0 * min(self.done / self.total, 1.0)
        eta = self.eta()
        tail = f", ETA {format_duration(eta)}" if self.done < self.total else ""
        msg = f"[{self.label}] {pct:5.1f}% ({format_duration(self.elapsed)} elapsed{tail})"
        return f"{msg} {what}".rstrip()

    def _emit(self, what: str) -> None:
        print(self.line(what), file=self.stream or sys.stdout, flush=True)
        self._last = self.clock()

    def advance(self, work: float, what: str = "") -> None:
        """Add ``work`` done; print a line if ``min_interval_s`` has passed."""
        self.done += work
        if self.enabled and self.clock() - self._last >= self.min_interval_s:
            self._emit(what)

    def skip(self, work: float, what: str = "") -> None:
        """Count ``work`` as done without timing it (results reused from an earlier run)."""
        self.done += work
        self._skipped += work
        if self.enabled:
            self._emit(what)

    def finished(self, what: str) -> None:
        """Print a line now (a task finished)."""
        if self.enabled:
            self._emit(what)
