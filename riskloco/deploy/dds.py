"""The DDS side of the Go2 boundary (:mod:`riskloco.deploy.sdk`): the topic names, the
import of Cyclone DDS and Unitree's SDK (:func:`require`), a domain participant on an
interface (:class:`Participant`), the reader threads (:class:`LatestReader`) and the
real-time scheduler.

The participant is made with Cyclone's own API (as the SDK's ``ChannelFactory`` does, with the
same interface configuration but without its trace file and one-per-process singleton), so a
process can join any domain on any interface, and tests can give each run its own domain.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np

__all__ = [
    "MAX_DOMAIN_ID",
    "TOPIC_JOYSTICK",
    "TOPIC_LOWCMD",
    "TOPIC_LOWSTATE",
    "TOPIC_SIM_REMOTE",
    "TOPIC_SPORTSTATE",
    "LatestReader",
    "LatestSample",
    "Participant",
    "available",
    "require",
    "set_realtime_priority",
]

TOPIC_LOWSTATE = "rt/lowstate"
TOPIC_LOWCMD = "rt/lowcmd"
TOPIC_SPORTSTATE = "rt/sportmodestate"
TOPIC_JOYSTICK = "rt/wirelesscontroller"
TOPIC_SIM_REMOTE = "rt/sim/remote"
"""The bridge's simulated remote (tests and rehearsals publish it; never on a robot)."""


MAX_DOMAIN_ID = 232
"""DDS domain ids run 0..232 (the Go2 uses 0)."""

_INSTALL_HINT = (
    "riskloco deploy / sim-bridge need the robot extra: run `make robot-deps` (Debian: installs "
    "cyclonedds-dev, builds the cyclonedds==0.10.2 binding against it, then "
    "pip install -e '.[robot]'); see docs/deploy.md"
)

_CONFIG = """<?xml version="1.0" encoding="UTF-8" ?>
<CycloneDDS>
  <Domain Id="any">
    <General>
      <Interfaces>
        <NetworkInterface name="{iface}" priority="default" multicast="default"/>
      </Interfaces>
    </General>
  </Domain>
</CycloneDDS>"""


def available() -> tuple[bool, str]:
    """``(True, "")`` when Cyclone DDS and Unitree's SDK import, else ``(False, why)``."""
    try:
        require()
    except ImportError as e:
        return False, str(e)
    return True, ""


def require() -> Any:
    """Import and return the SDK's ``unitree_go`` message module (raises ImportError with the
    install instructions when the robot extra is missing)."""
    try:
        import cyclonedds.domain  # noqa: F401
        from unitree_sdk2py.idl.unitree_go.msg import dds_
    except Exception as e:  # noqa: BLE001  (a missing package or a broken native library)
        raise ImportError(f"{_INSTALL_HINT} ({type(e).__name__}: {e})") from e
    return dds_


def _check_domain(domain_id: int) -> int:
    if isinstance(domain_id, bool) or not isinstance(domain_id, int | np.integer):
        raise ValueError(f"domain id must be an integer in [0, {MAX_DOMAIN_ID}], got {domain_id!r}")
    if not 0 <= int(domain_id) <= MAX_DOMAIN_ID:
        raise ValueError(f"domain id must lie in [0, {MAX_DOMAIN_ID}], got {domain_id}")
    return int(domain_id)


def _check_interface(interface: str) -> str:
    import socket

    names = [n for _, n in socket.if_nameindex()]
    if interface not in names:
        raise ValueError(
            f"network interface {interface!r} not found; this machine has: {', '.join(names)} "
            "(the Go2's Ethernet is usually the interface on 192.168.123.x; `lo` for the sim bridge)"
        )
    return interface


_DOMAINS: dict[int, tuple[Any, str]] = {}
_DOMAINS_LOCK = threading.Lock()


class Participant:
    """One DDS domain participant on ``interface`` (e.g. ``eth0`` wired to the Go2, ``lo`` for
    the sim bridge) in domain ``domain_id`` (the Go2 uses 0)."""

    def __init__(self, domain_id: int, interface: str):
        require()
        from cyclonedds.domain import Domain, DomainParticipant

        self.domain_id = _check_domain(domain_id)
        self.interface = _check_interface(interface)
        with _DOMAINS_LOCK:  # Cyclone allows one Domain object per id and process
            known = _DOMAINS.get(self.domain_id)
            if known is None:
                known = (Domain(self.domain_id, _CONFIG.format(iface=self.interface)), interface)
                _DOMAINS[self.domain_id] = known
            elif known[1] != interface:
                raise ValueError(
                    f"DDS domain {self.domain_id} is already configured on interface "
                    f"{known[1]!r} in this process; cannot also use {interface!r}"
                )
        self._domain = known[0]
        self.dp = DomainParticipant(self.domain_id)
        self._topics: dict[str, Any] = {}
        self._readers: list[LatestReader] = []

    def topic(self, name: str, msg_type: type) -> Any:
        from cyclonedds.topic import Topic

        if name not in self._topics:
            self._topics[name] = Topic(self.dp, name, msg_type)
        return self._topics[name]

    def writer(self, name: str, msg_type: type) -> Any:
        """A DataWriter on topic ``name`` (default QoS, as the SDK's)."""
        from cyclonedds.pub import DataWriter

        return DataWriter(self.dp, self.topic(name, msg_type))

    def reader(
        self, name: str, msg_type: type, on_samples: Callable[[list, float], None] | None = None
    ) -> LatestReader:
        """A :class:`LatestReader` on topic ``name`` (``on_samples``: see there)."""
        r = LatestReader(self, name, msg_type, on_samples)
        self._readers.append(r)
        return r

    def close(self) -> None:
        """Stop the reader threads, then drop the participant (its readers and writers go
        with it)."""
        for r in self._readers:
            r.close()
        self._readers.clear()
        self._topics.clear()
        self.dp = None
        self._domain = None


class LatestSample:
    """The newest sample of a topic, handed from a delivering thread to its readers:
    :meth:`deliver` runs the hook on a batch, then publishes the batch's newest under a
    condition; :meth:`latest` and :meth:`wait_newer` read it. :class:`LatestReader` delivers
    what DDS takes; a test's stand-in delivers what it makes."""

    def __init__(self, on_samples: Callable[[list, float], None] | None = None):
        self._cond = threading.Condition()
        self.sample: Any = None
        self.arrival: float = float("-inf")
        self.seq = 0
        self.on_samples = on_samples
        self.hook_error: str | None = None
        self.hook_errors = 0
        self.first_arrival: float | None = None
        self.max_gap = 0.0  # the longest time between two batches of samples (s)

    def deliver(self, samples: list, now: float) -> None:
        """``samples`` (valid, oldest first) arrived at ``now``: the hook first (an exception
        kept in :attr:`hook_error`, counted in :attr:`hook_errors`, never raised), then the
        newest becomes :meth:`latest` and the waiters wake."""
        if self.on_samples is not None:
            try:
                self.on_samples(samples, now)
            except Exception as e:  # noqa: BLE001  (kept for the owner to act on)
                self.hook_errors += 1
                self.hook_error = f"{type(e).__name__}: {e}"
        with self._cond:
            if self.first_arrival is None:
                self.first_arrival = now
            else:
                self.max_gap = max(self.max_gap, now - self.arrival)
            self.sample = samples[-1]
            self.arrival = now
            self.seq += len(samples)
            self._cond.notify_all()

    def rate_stats(self) -> dict[str, float]:
        """``samples``, ``rate_hz`` (over the time samples arrived) and ``max_gap_ms``."""
        with self._cond:
            n, t0, t1, gap = self.seq, self.first_arrival, self.arrival, self.max_gap
        span = (t1 - t0) if t0 is not None else 0.0
        return {
            "samples": n,
            "rate_hz": (n - 1) / span if span > 0 else 0.0,
            "max_gap_ms": 1e3 * gap,
        }

    def latest(self) -> tuple[Any, float, int]:
        """``(sample or None, arrival time, sequence number)``."""
        with self._cond:
            return self.sample, self.arrival, self.seq

    def wait_newer(self, seq: int, deadline: float) -> bool:
        """Wait until a sample newer than ``seq`` arrived or ``time.perf_counter()`` passes
        ``deadline``; True if one did."""
        with self._cond:
            while self.seq <= seq:
                left = deadline - time.perf_counter()
                if left <= 0:
                    return False
                self._cond.wait(left)
            return True


class LatestReader(LatestSample):
    """Keeps the newest sample of a topic with its arrival time (``time.perf_counter()``),
    a sequence number and a count; :meth:`wait_newer` blocks until a newer one arrives.

    A thread of its own waits on a DDS WaitSet (the wait runs in C without the GIL) and takes
    the samples. Cyclone's Python listeners are not used: a listener is called from a DDS
    thread that needs the GIL, and deleting the reader at exit (which waits for that thread)
    deadlocked the process here.

    ``on_samples(samples, arrival)``, when given, is called in that thread with every batch
    of valid samples (oldest first) before the newest becomes :meth:`latest`, so a waiter
    woken by a sample sees what the hook made of it (the deploy runs the velocity estimator
    there, at the state rate). An exception in the hook is kept (:attr:`hook_error`, and
    :attr:`hook_errors` counts them), never raised in the thread.
    """

    def __init__(
        self,
        participant: Participant,
        name: str,
        msg_type: type,
        on_samples: Callable[[list, float], None] | None = None,
    ):
        from cyclonedds.core import InstanceState, ReadCondition, SampleState, ViewState, WaitSet
        from cyclonedds.sub import DataReader

        super().__init__(on_samples)
        self.name = name
        self._reader = DataReader(participant.dp, participant.topic(name, msg_type))
        self._rc = ReadCondition(self._reader, SampleState.Any | ViewState.Any | InstanceState.Any)
        self._ws = WaitSet(participant.dp)
        self._ws.attach(self._rc)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"dds:{name}", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        from cyclonedds.internal import InvalidSample

        while not self._stop.is_set():
            try:
                if self._ws.wait(20_000_000) <= 0:  # 20 ms, so close() is prompt
                    continue
                now = time.perf_counter()  # arrival: before the sample is taken and decoded
                samples = self._reader.take(8)
            except Exception:  # noqa: BLE001  (a DDS error must not kill the reader thread)
                time.sleep(0.001)
                continue
            valid = [x for x in samples if not isinstance(x, InvalidSample)]
            if valid:
                self.deliver(valid, now)

    def close(self) -> None:
        """Stop the reader thread (the DDS entities go with the participant)."""
        self._stop.set()
        if self._thread.is_alive() and self._thread is not threading.current_thread():
            self._thread.join(1.0)


def set_realtime_priority(priority: int) -> str:
    """Run this process (and the threads it starts afterwards, such as the DDS listeners)
    under SCHED_RR at ``priority`` (1..99; 0 leaves the scheduler alone). Returns what was
    done; a refusal (not root, no CAP_SYS_NICE) is reported, not raised."""
    import os

    if not (isinstance(priority, int) and 0 <= priority <= 99):
        raise ValueError(f"rt_priority must be an integer in [0, 99], got {priority!r}")
    if priority == 0:
        return "default scheduler"
    try:
        os.sched_setscheduler(0, os.SCHED_RR, os.sched_param(priority))
    except (PermissionError, OSError, AttributeError) as e:
        return f"SCHED_RR {priority} refused ({e}); default scheduler"
    return f"SCHED_RR {priority}"
