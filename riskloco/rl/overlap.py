"""``--ppo.overlap``: the update of rollout k runs in a worker thread while rollout k+1 is
collected (measured slower on this project's machines and off by default, so it lives here,
beside the runner's main path, as a subclass of :class:`~riskloco.rl.runner.Runner`).

Rollout k+1 is collected by the algorithm's snapshot of the policy from before update k
(:meth:`riskloco.rl.algorithms.PPO.enable_overlap`); the runner waits for the update at the
end of rollout k+1, refreshes the snapshot and hands rollout k+1 over. metrics.csv's row k is
written once update k is done, so every row still holds its own rollout and its own update.
The pipeline drains (the update runs in line) before each checkpoint and at the end of every
``learn()`` call, so a checkpoint never misses an update and a resume is exact.
:func:`riskloco.rl.runner.make_runner` builds this runner when ``cfg.ppo.overlap`` is set.
"""

from __future__ import annotations

import contextlib
import time
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import replace
from pathlib import Path
from typing import Any

import torch

from riskloco.rl.config import TrainConfig
from riskloco.rl.logger import TrainLogger
from riskloco.rl.runner import Row, Runner, register_runner
from riskloco.rl.storage import NonFiniteError

__all__ = ["OverlapRunner"]


class OverlapRunner(Runner):
    """:class:`~riskloco.rl.runner.Runner` with the update of each rollout overlapped with
    the next rollout (see the module docstring)."""

    overlaps = True

    def __init__(self, env: Any, cfg: TrainConfig, log_dir: str | Path | None = None):
        super().__init__(env, cfg, log_dir)
        self.algo.enable_overlap(cfg.seed)
        #: the update in flight and the row it completes
        self._inflight: tuple[Future, Row] | None = None
        self._pool: ThreadPoolExecutor | None = None

    def update_step(
        self, log: TrainLogger, row: dict[str, float], t0: float, t2: float, drain: bool
    ) -> dict[str, float]:
        """With ``drain`` the update in line (its row written now); otherwise
        :meth:`_hand_over`: this rollout's row is written at the end of the next iteration."""
        return self._hand_over(log, row, t0, t2, drain)

    def _hand_over(
        self, log: TrainLogger, row: dict[str, float], t0: float, t2: float, drain: bool
    ) -> dict[str, float]:
        """ppo.overlap, after rollout k+1: wait for update k (its row is written), refresh
        the behaviour snapshot, hand rollout k+1 to the worker (or, with ``drain``, update it
        in line and write its row too)."""
        written = self.finish_update(log)
        job = self.algo.take_rollout()
        update_of = self.iteration
        self.iteration += 1
        self.env_steps += self.cfg.ppo.num_steps * self.num_envs
        episodes = log.take_episodes()
        threads = torch.get_num_threads()
        if drain:  # the update in line, and this iteration's row now
            logs = self._timed_update(update_of, job)
            self.algo.sync_behaviour()
            row.update(self._timing(t0, t2, time.perf_counter(), row["perf/physics_s"], threads))
            return self._emit(log, Row(self.iteration, self.env_steps, {**logs, **row}, episodes))
        row.update(self._timing(t0, t2, time.perf_counter(), row["perf/physics_s"], threads))
        if self._pool is None:
            self._pool = ThreadPoolExecutor(1, thread_name_prefix="riskloco-update")
        pending = Row(self.iteration, self.env_steps, row, episodes)
        self._inflight = (self._pool.submit(self._timed_update, update_of, job), pending)
        return written

    def _timed_update(self, iteration: int, job: Any) -> dict[str, float]:
        t = time.perf_counter()
        logs = self.algo.update(iteration, job)
        logs["perf/update_s"] = time.perf_counter() - t
        return logs

    def finish_update(self, log: TrainLogger) -> dict[str, float]:
        """ppo.overlap: wait for the update in flight, write its row and refresh the behaviour
        snapshot. Returns the row ({} when none was in flight)."""
        if self._inflight is None:
            return {}
        future, pending = self._inflight
        self._inflight = None
        try:
            logs = future.result()
        except NonFiniteError as e:
            raise self._non_finite(e) from None
        self.algo.sync_behaviour()
        return self._emit(log, replace(pending, logs={**logs, **pending.logs}))

    def abandon_update(self) -> None:
        """Leaving learn() by an exception: let the update in flight end (its row is not
        written, its error not raised twice) and stop the worker."""
        if self._inflight is not None:
            future, _ = self._inflight
            self._inflight = None
            with contextlib.suppress(BaseException):
                future.result()
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None

    def checkpoint_dict(self) -> dict[str, Any]:
        if self._inflight is not None:
            raise RuntimeError("a checkpoint while an update is in flight (ppo.overlap)")
        return super().checkpoint_dict()


register_runner("overlap", OverlapRunner)
