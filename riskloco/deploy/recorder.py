"""The deploy's per-tick record: one row per command the control loop sent (times, the
latency from the state's arrival to the write's return, the command, the policy's
observation and action, the arm, the velocities), the timing figures of the summary, and
the ``.npz`` written at the end (``--record``)."""

from __future__ import annotations

import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from riskloco.deploy.control import Tick

__all__ = ["Recorder"]


class Recorder:
    """Rows of the ticks that sent a command (:meth:`add`), for a policy of ``num_obs``
    inputs and ``num_actions`` outputs at ``period`` seconds per tick."""

    def __init__(self, num_obs: int, num_actions: int, period: float):
        self.num_obs = int(num_obs)
        self.num_actions = int(num_actions)
        self.period = float(period)
        self.rows: list[dict[str, Any]] = []
        self.latencies: list[float] = []  # state in to command out (s), one per row

    def add(self, tick: Tick, cmd: Any, sent: float, arm: int, source: str | None) -> None:
        """The tick whose command ``cmd`` (:class:`riskloco.deploy.safety.MotorCommand`)
        was written at ``sent``, by ``arm``'s policy on the velocity ``source``."""
        self.latencies.append(sent - tick.arrival)
        self.rows.append(
            {
                "t": tick.now,
                "arrival": tick.arrival,
                "sent": sent,
                "state": cmd.state,
                "command": tick.command,
                "obs": tick.obs_row,
                "action": tick.action,
                "target": cmd.q,
                "arm": arm,
                "v_est": tick.v_est,
                "v_sport": tick.v_sport,
                "source": source if tick.obs_row is not None else "",
                "foot_force": tick.state.foot_force,
            }
        )

    @property
    def ticks(self) -> int:
        return len(self.rows)

    def walk_s(self, policy_started_at: float | None) -> float:
        """How long the policy ran: from its first tick to the last row (0: it never ran)."""
        if policy_started_at is None or not self.rows:
            return 0.0
        return self.rows[-1]["t"] - policy_started_at

    def timing(self) -> dict[str, Any]:
        """``latency_ms`` (mean, p50, p99, max) and ``period_ms`` between the writes (mean,
        std, the largest deviation from the period), each only once there are figures."""
        lat = np.asarray(self.latencies) * 1e3
        per = np.diff(np.asarray([r["sent"] for r in self.rows])) * 1e3 if self.rows else []
        per = np.asarray(per)
        out: dict[str, Any] = {}
        if lat.size:
            out["latency_ms"] = {
                "mean": float(lat.mean()),
                "p50": float(np.percentile(lat, 50)),
                "p99": float(np.percentile(lat, 99)),
                "max": float(lat.max()),
            }
        if per.size:
            out["period_ms"] = {
                "mean": float(per.mean()),
                "std": float(per.std()),
                "max_abs_dev": float(np.max(np.abs(per - self.period * 1e3))),
            }
        return out

    def write(self, path: str | Path) -> None:
        """The rows as columns in an ``.npz`` (written atomically); a missing value (no
        policy yet) is NaN, a missing arm -1."""
        from riskloco.io import atomic_path

        rows = self.rows
        nan_act = np.full(self.num_actions, np.nan)

        def col(k: str, fill: Any) -> np.ndarray:
            return np.array([fill if r[k] is None else r[k] for r in rows]) if rows else np.zeros(0)

        with atomic_path(Path(path)) as tmp:
            with open(tmp, "wb") as fh:
                np.savez(
                    fh,
                    t=col("t", np.nan),
                    arrival=col("arrival", np.nan),
                    sent=col("sent", np.nan),
                    state=np.array([r["state"] for r in rows]),
                    command=col("command", np.zeros(3)),
                    obs=col("obs", np.full(self.num_obs, np.nan)),
                    action=col("action", nan_act),
                    target=col("target", np.full(12, np.nan)),  # 12 motors
                    arm=col("arm", -1),
                    v_est=col("v_est", np.full(3, np.nan)),
                    v_sport=col("v_sport", np.full(3, np.nan)),
                    source=np.array([r["source"] for r in rows]),
                    foot_force=col("foot_force", np.full(4, np.nan)),
                    wall_minus_mono=time.time() - time.perf_counter(),
                )
