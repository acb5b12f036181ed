"""Training logs: TensorBoard, ``metrics.csv`` and the progress lines, one object.

:class:`TrainLogger` reads the episode statistics from the env's ``info["episode"]`` (the
returns and lengths of the episodes that ended at a step, docs/CONTRACTS.md) and averages the
env's ``info["log"]`` scalars over an iteration; it never re-accumulates rewards itself.

On resume (``start_iteration > 0``) the TensorBoard writer is opened with
``purge_step = start_iteration + 1``, so points a run logged after its last checkpoint (a run
killed between two checkpoints) are dropped instead of duplicated. ``metrics.csv`` is never
truncated: such rows are moved, not deleted, to ``metrics.superseded.csv`` (appended first,
then ``metrics.csv`` is rewritten atomically without them), so the run's ``metrics.csv`` has
one row per iteration of the history it continues and no row is ever lost.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import torch

from riskloco.io import append_text, atomic_write_text
from riskloco.progress import Progress
from riskloco.rl.risk import cvar

__all__ = [
    "METRICS_CVAR_ALPHA",
    "METRICS_COLUMNS",
    "SUPERSEDED_METRICS",
    "TrainLogger",
    "EpisodeStats",
]

#: where the rows a killed run logged past its last checkpoint go when it is resumed
SUPERSEDED_METRICS = "metrics.superseded.csv"

#: CVaR level of the per-iteration episode-return figure in metrics.csv and TensorBoard
METRICS_CVAR_ALPHA = 0.25

#: metrics.csv columns and the log key each is read from (nan where it does not apply)
METRICS_COLUMNS: tuple[tuple[str, str], ...] = (
    ("iteration", "iteration"),
    ("env_steps", "env_steps"),
    ("mean_return", "train/mean_episode_return"),
    ("cvar_return", "train/cvar_episode_return"),
    ("episodes", "train/episodes"),
    ("mean_length", "train/mean_episode_length"),
    ("steps_per_s", "perf/steps_per_s"),
    ("dtilde_cvar_0.05", "risk/dtilde_cvar_0.05"),
    ("dtilde_cvar_0.25", "risk/dtilde_cvar_0.25"),
    ("lambda", "risk/lambda"),
    ("eta", "risk/eta"),
    ("beta", "risk/beta"),
    ("dtilde_var", "risk/dtilde_var"),
    ("dtilde_cvar", "risk/dtilde_cvar"),
    ("share_below_eta", "risk/share_below_eta"),
    ("grad_norm_ratio", "risk/grad_norm_ratio"),
)


class EpisodeStats:
    """Per-iteration collector of ``info["episode"]`` and ``info["log"]``."""

    def __init__(self) -> None:
        self.returns: list[torch.Tensor] = []
        self.lengths: list[torch.Tensor] = []
        self.log_sums: dict[str, float] = {}
        self.log_counts: dict[str, int] = {}

    def add(self, info: dict[str, Any]) -> None:
        ep = info.get("episode")
        if ep:
            r = ep.get("return")
            if r is not None and torch.as_tensor(r).numel():
                self.returns.append(torch.as_tensor(r).reshape(-1).double())
                self.lengths.append(torch.as_tensor(ep["length"]).reshape(-1).double())
        for k, v in (info.get("log") or {}).items():
            try:
                fv = float(v)
            except (TypeError, ValueError):
                continue
            if math.isfinite(fv):
                self.log_sums[k] = self.log_sums.get(k, 0.0) + fv
                self.log_counts[k] = self.log_counts.get(k, 0) + 1

    def summary(self) -> dict[str, float]:
        """train/mean_episode_return, train/cvar_episode_return (CVaR_0.25),
        train/mean_episode_length, train/episodes (when episodes ended) and the env's log
        keys (``env/`` prefixed unless they carry a group)."""
        out: dict[str, float] = {}
        if self.returns:
            r, L = torch.cat(self.returns), torch.cat(self.lengths)
            out["train/mean_episode_return"] = r.mean().item()
            out["train/mean_episode_length"] = L.mean().item()
            out["train/episodes"] = float(r.numel())
            out["train/cvar_episode_return"] = cvar(r, METRICS_CVAR_ALPHA).item()
        for k, s in self.log_sums.items():
            out[k if "/" in k else f"env/{k}"] = s / self.log_counts[k]
        return out


class TrainLogger:
    """TensorBoard scalars, metrics.csv rows and the progress lines of one training run.

    Args:
        run_dir: the run folder (None: nothing is written).
        tensorboard: write event files; progress: print progress lines.
        start_iteration: the iteration the run (re)starts from (0 for a new run).
        end_iteration: the last iteration (the progress lines' total).
    """

    def __init__(
        self,
        run_dir: str | Path | None,
        tensorboard: bool,
        progress: bool,
        start_iteration: int,
        end_iteration: int,
    ):
        self.run_dir = None if run_dir is None else Path(run_dir)
        self.start = int(start_iteration)
        self.episodes = EpisodeStats()
        self._writer = None
        if self.run_dir is not None:
            self.run_dir.mkdir(parents=True, exist_ok=True)
            if tensorboard:
                from torch.utils.tensorboard import SummaryWriter

                purge = self.start + 1 if self.start > 0 else None
                self._writer = SummaryWriter(log_dir=str(self.run_dir), purge_step=purge)
            self._prepare_metrics()
        self._last_iteration = int(end_iteration)
        self._progress = Progress(max(end_iteration, 1), "train", enabled=progress)
        if self.start > 0:  # iterations of the run resumed: not part of the measured rate
            self._progress.skip(self.start, f"resumed at iteration {self.start}")

    # -- per step / per iteration --------------------------------------------------------
    def process_env_step(self, info: dict[str, Any]) -> None:
        """Collect the step's ended episodes and env log scalars."""
        self.episodes.add(info)

    def take_episodes(self) -> dict[str, float]:
        """The iteration's episode statistics, and a fresh collector for the next (a row
        written later, ``end_iteration(..., episodes=)``: ppo.overlap)."""
        summary = self.episodes.summary()
        self.episodes = EpisodeStats()
        return summary

    def end_iteration(
        self,
        iteration: int,
        env_steps: int,
        logs: dict[str, float],
        episodes: dict[str, float] | None = None,
    ) -> dict:
        """Merge the iteration's episode statistics (``episodes``, else the collector's, which
        is then reset) into logs and write them everywhere. Returns the merged logs."""
        logs = {**logs, **(self.take_episodes() if episodes is None else episodes)}
        if self._writer is not None:
            for k, v in logs.items():
                if isinstance(v, int | float) and math.isfinite(v):
                    self._writer.add_scalar(k, v, iteration)
            self._writer.add_scalar("train/env_steps", env_steps, iteration)
        self._append_metrics(iteration, env_steps, logs)
        info = f"it/s {1.0 / max(logs.get('perf/iteration_s', 1e-9), 1e-9):.2f}"
        info += f"  steps/s {logs.get('perf/steps_per_s', float('nan')):.0f}"
        if "train/mean_episode_return" in logs:
            info += f"  return {logs['train/mean_episode_return']:.3g}"
        done = iteration - self._progress.done
        if iteration >= self._last_iteration:
            self._progress.done = float(iteration)
            self._progress.finished(f"iteration {iteration}  {info}")
        else:
            self._progress.advance(done, f"iteration {iteration}  {info}")
        return logs

    def close(self) -> None:
        if self._writer is not None:
            self._writer.flush()
            self._writer.close()
            self._writer = None

    # -- metrics.csv ---------------------------------------------------------------------
    @property
    def metrics_path(self) -> Path | None:
        return None if self.run_dir is None else self.run_dir / "metrics.csv"

    def _prepare_metrics(self) -> None:
        """Move rows past the start iteration (a run killed after its last checkpoint) to
        :data:`SUPERSEDED_METRICS` and rewrite a file with other columns (an older version)
        under the current header; a file that needs neither is left as it is."""
        path = self.metrics_path
        assert path is not None
        cols = [c for c, _ in METRICS_COLUMNS]
        lines = path.read_text().splitlines() if path.exists() else []
        if not lines:
            atomic_write_text(path, ",".join(cols) + "\n")
            return
        old_cols = lines[0].split(",") if lines else cols
        keep, later = [",".join(cols)], []
        for ln in lines[1:]:
            if not ln:
                continue
            vals = dict(zip(old_cols, ln.split(",")))
            try:
                it = int(vals["iteration"])
            except (KeyError, ValueError):
                later.append(ln)  # not a row of this run's history: kept aside, not lost
                continue
            (keep if it <= self.start else later).append(",".join(vals.get(c, "nan") for c in cols))
        if not later and old_cols == cols:
            return
        if later:
            aside = path.with_name(SUPERSEDED_METRICS)
            head = "" if aside.exists() else ",".join(cols) + "\n"
            append_text(aside, head + "\n".join(later) + "\n")
        atomic_write_text(path, "\n".join(keep) + "\n")

    def _append_metrics(self, iteration: int, env_steps: int, logs: dict[str, float]) -> None:
        path = self.metrics_path
        if path is None:
            return
        row = []
        for _, key in METRICS_COLUMNS:
            if key == "iteration":
                row.append(str(iteration))
            elif key == "env_steps":
                row.append(str(env_steps))
            elif key == "train/episodes":
                row.append(str(int(logs.get(key, 0))))
            else:
                row.append(f"{float(logs.get(key, float('nan'))):.6g}")
        append_text(path, ",".join(row) + "\n")
