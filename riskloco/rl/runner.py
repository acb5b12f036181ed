"""The training loop (rsl_rl's shape): the algorithm acts, stores and updates; the runner steps
the env, logs (:mod:`riskloco.rl.logger`), checkpoints (:mod:`riskloco.rl.checkpoint`) and
handles signals and the run folder's lock.

``train(cfg, env_factory=None) -> run_dir`` is what the CLI calls. ``Runner(env, cfg, log_dir)``
drives any env that follows the batched API of docs/CONTRACTS.md.

Resume: a checkpoint holds the model, optimiser, learning rate, normalisers, risk state,
iteration, RNG (torch/numpy/python), the env's ``state_dict()`` (its RNG streams and
curriculum) and the runner's last observations and per-env running statistics. When the env
declares ``supports_exact_resume = True`` (the tiny envs) a run split by a resume gives the same
parameters as an uninterrupted run. Other envs (Go2) get their ``state_dict`` back *before*
fresh episodes are started (reset without reseeding), so their random streams and curriculum
continue; the algorithm's per-env running statistics restart with the episodes.

Overlap (``--ppo.overlap``): the update of rollout k runs in a worker thread while rollout k+1
is collected by the algorithm's snapshot of the policy from before that update
(:meth:`riskloco.rl.algorithms.PPO.enable_overlap`); the runner waits for the update at the
end of rollout k+1, refreshes the snapshot and hands rollout k+1 over. metrics.csv's row k is
written once update k is done, so every row still holds its own rollout and its own update.
The pipeline drains (the update runs in line) before each checkpoint and at the end of every
``learn()`` call, so a checkpoint never misses an update and a resume is exact.

Signals: the first Ctrl-C (SIGINT) or SIGTERM finishes the current iteration, saves a
checkpoint and raises :class:`TrainingInterrupted` (a KeyboardInterrupt) whose message names
the checkpoint; a second one aborts at once. The run folder is locked (``.lock``, an advisory
``flock``: :func:`riskloco.io.output_lock`) while a run writes it: a second writer gets
:class:`RunFolderLocked` (a ValueError) before it writes anything. With the lock held the run
claims the folder (:func:`riskloco.rl.runs.claim`): a new run never takes a folder holding a
run's records, a resume continues only from its run's newest checkpoint, and a resume into
another folder is a branch that records its parent.
"""

from __future__ import annotations

import collections
import contextlib
import os
import random
import signal
import threading
import time
from collections.abc import Callable, Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, replace
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np
import torch

from riskloco.doctor import versions
from riskloco.io import OutputLocked, atomic_write_json, output_lock
from riskloco.rl.algorithms import PPO, make_algorithm
from riskloco.rl.checkpoint import (
    build_checkpoint,
    load_checkpoint,
    restore_algorithm,
    save_checkpoint,
    set_rng_state,
)
from riskloco.rl.config import TrainConfig, config_to_dict
from riskloco.rl.logger import METRICS_COLUMNS, METRICS_CVAR_ALPHA, TrainLogger
from riskloco.rl.runs import claim, write_branch
from riskloco.rl.storage import NonFiniteError

__all__ = [
    "Runner",
    "train",
    "make_train_env",
    "default_run_name",
    "seed_everything",
    "NonFiniteError",
    "TrainingInterrupted",
    "RunFolderLocked",
    "METRICS_COLUMNS",
    "METRICS_CVAR_ALPHA",
]


class TrainingInterrupted(KeyboardInterrupt):
    """Training stopped by SIGINT or SIGTERM after saving; ``checkpoint`` is the saved file
    (None without a run folder) and ``signum`` the signal."""

    def __init__(self, message: str, checkpoint: Path | None, signum: int):
        super().__init__(message)
        self.checkpoint, self.signum = checkpoint, signum


class RunFolderLocked(OutputLocked):
    """Another process is writing the run folder."""


@dataclass(frozen=True)
class _Row:
    """A metrics row: the iteration it ends (1-based), env steps, logs and the episode
    statistics taken when its rollout ended (None: the logger's collector, taken now)."""

    iteration: int
    env_steps: int
    logs: dict[str, float]
    episodes: dict[str, float] | None


def seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed % (2**32))
    torch.manual_seed(seed)


def default_run_name(cfg: TrainConfig) -> str:
    # microseconds, the pid and a random token: two runs started together never share a name
    stamp = datetime.now().strftime("%Y%m%d-%H%M%S-%f") + f"-{os.getpid()}-{os.urandom(2).hex()}"
    return f"{cfg.algo}_a{cfg.alpha:g}_s{cfg.seed}_{stamp}"


def learner_device(cfg: TrainConfig) -> torch.device:
    """``--runner.device`` as a torch.device, checked against the machine (a CUDA device
    where none exists is an error naming the flag)."""
    from riskloco.sim.engine import resolve_device

    dev = resolve_device(cfg.runner.device, "--runner.device")
    if dev.type == "cuda" and cfg.ppo.overlap:
        raise ValueError(
            "--ppo.overlap runs the update in a CPU thread beside the rollout; it is not "
            f"supported with --runner.device {cfg.runner.device} (leave --ppo.overlap off)"
        )
    return dev


def _tree_to(x: Any, device: torch.device) -> Any:
    """``x`` (tensors in dicts, lists and tuples) with its floating and integer tensors on
    ``device`` (generator states, uint8 byte tensors, stay on the CPU)."""
    if isinstance(x, torch.Tensor):
        return x if x.dtype == torch.uint8 else x.to(device)
    if isinstance(x, dict):
        return {k: _tree_to(v, device) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return type(x)(_tree_to(v, device) for v in x)
    return x


def _mirror_to(m: Any, device: torch.device) -> Any:
    """A mirror (perm, sign) with its tensors on ``device``."""
    if device.type == "cpu":
        return m
    return replace(m, perm=m.perm.to(device), sign=m.sign.to(device))


def make_train_env(cfg: TrainConfig) -> Any:
    """Build the env cfg.env configures (:meth:`TrainConfig.make_env`): riskloco ids
    from its registry, anything else through gymnasium.make_vec + gym_compat."""
    return cfg.make_env()


def env_spec_of(env: Any, cfg: TrainConfig) -> dict:
    if hasattr(env, "spec") and callable(env.spec):
        try:
            spec = dict(env.spec())
        except TypeError:
            spec = {}
    else:
        spec = {}
    spec.setdefault("env_id", cfg.env.id)
    spec.setdefault("num_obs", int(env.num_obs))
    spec.setdefault("num_critic_obs", int(getattr(env, "num_critic_obs", env.num_obs)))
    spec.setdefault("num_actions", int(env.num_actions))
    spec.setdefault("env_config", config_to_dict(cfg.env))
    return _plain(spec)


def env_mirrors(env: Any, cfg: TrainConfig) -> tuple:
    """The env's (obs, critic obs, action) mirrors for ``--ppo.symmetry augment``.

    Raises:
        ValueError: the env declares none (only the Go2 velocity task does)."""
    fn = getattr(env, "mirrors", None)
    if not callable(fn):
        raise ValueError(
            f"--ppo.symmetry augment: env {cfg.env.id!r} declares no left-right mirror "
            "(riskloco/Go2Velocity-v0 does); use --ppo.symmetry none"
        )
    return tuple(fn())


def _plain(x: Any) -> Any:
    """Make a structure torch.save/json friendly (tuples -> lists, paths -> str)."""
    if isinstance(x, dict):
        return {str(k): _plain(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_plain(v) for v in x]
    if isinstance(x, Path):
        return str(x)
    return x


@contextlib.contextmanager
def run_folder_lock(run_dir: Path) -> Iterator[None]:
    """Hold the run folder's writer lock (:func:`riskloco.io.output_lock` on ``run_dir``;
    released on exit or when the process dies). Raises RunFolderLocked naming the folder and
    the holder's pid."""
    try:
        lock = output_lock(
            run_dir, "run folder", label="training", hint="give another --runner.run-name"
        )
        lock.__enter__()
    except OutputLocked as e:
        raise RunFolderLocked(str(e)) from None
    try:
        yield
    finally:
        lock.__exit__(None, None, None)


def _cores() -> int:
    """Every core: the most threads a measured choice tries."""
    return max(1, os.cpu_count() or 1)


def update_threads(rc: Any) -> int:
    """torch threads of the PPO update when fixed (``rc.update_threads`` > 0), or the most the
    automatic choice tries (every core) when it is 0."""
    n = int(getattr(rc, "update_threads", 0) or 0)
    return n if n > 0 else _cores()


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
    return str(n) if n > 0 else f"1 or {_cores()} (measured)"


#: set in a process forked after this module was imported: GNU OpenMP's thread pool does not
#: survive a fork, and a multi-threaded torch op in the child can hang for good (seen: the
#: SIGKILL test's forked trainer stopped in its first 2-thread update), so a forked child
#: keeps the update on one thread
_FORKED = False


def _mark_forked() -> None:
    global _FORKED
    _FORKED = True


os.register_at_fork(after_in_child=_mark_forked)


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
def _torch_threads(n: int) -> Iterator[None]:
    """torch's intra-op threads set to ``n`` inside the block, restored after."""
    before = torch.get_num_threads()
    if n != before:
        torch.set_num_threads(n)
    try:
        yield
    finally:
        if n != before:
            torch.set_num_threads(before)


class _StopSignals:
    """SIGINT / SIGTERM: the first sets ``signum`` (the loop stops after the iteration), a
    second aborts with KeyboardInterrupt. Restores the handlers in force before on exit."""

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self) -> None:
        self.signum: int | None = None
        self._old: dict[int, Any] = {}

    def _handler(self, signum, frame):
        if self.signum is not None:  # second signal: abort now
            raise KeyboardInterrupt(f"second {signal.Signals(signum).name}: aborted")
        self.signum = signum

    def __enter__(self) -> _StopSignals:
        if threading.current_thread() is threading.main_thread():
            for s in self.SIGNALS:
                try:
                    self._old[s] = signal.signal(s, self._handler)
                except (ValueError, OSError):  # pragma: no cover
                    pass
        return self

    def __exit__(self, *exc) -> None:
        for s, old in self._old.items():
            try:
                signal.signal(s, old)
            except (ValueError, OSError, TypeError):  # pragma: no cover
                pass


class Runner:
    """On-policy training loop.

    Args:
        env: a batched env (docs/CONTRACTS.md).
        cfg: the TrainConfig (never mutated).
        log_dir: the run folder (config.json, TensorBoard events, metrics.csv, checkpoints/);
            None writes nothing.
    """

    def __init__(self, env: Any, cfg: TrainConfig, log_dir: str | Path | None = None):
        self.env, self.cfg = env, cfg
        # between rollouts and updates (checks, logging): 1 thread unless fixed
        torch.set_num_threads(max(cfg.runner.num_threads, 1))
        self._update_threads = ThreadChoice(
            getattr(cfg.runner, "update_threads", 0), update_threads(cfg.runner)
        )
        self._rollout_threads = ThreadChoice(
            rollout_threads(cfg.runner, cfg.ppo.overlap), _cores(), probes=3, skip=1
        )
        seed_everything(cfg.seed)
        #: the learner's device (--runner.device), apart from the env's (env.device)
        self.device = learner_device(cfg)
        self.env_device = torch.device(getattr(env, "device", "cpu"))
        self.env_spec = env_spec_of(env, cfg)
        self.num_envs = int(env.num_envs)
        spec = self.env_spec
        with self._on_learner():
            self.algo: PPO = make_algorithm(
                cfg, spec["num_obs"], spec["num_critic_obs"], spec["num_actions"], self.num_envs
            )
            if cfg.ppo.symmetry == "augment":
                self.algo.set_mirrors(*(_mirror_to(m, self.device) for m in env_mirrors(env, cfg)))
        if cfg.ppo.overlap:
            self.algo.enable_overlap(cfg.seed)
        #: ppo.overlap: the update in flight and the row it completes
        self._inflight: tuple[Future, _Row] | None = None
        self._pool: ThreadPoolExecutor | None = None
        self.iteration = 0
        self.env_steps = 0
        self.run_dir = Path(log_dir) if log_dir is not None else None
        self.name = self.run_dir.name if self.run_dir is not None else default_run_name(cfg)
        self.last_checkpoint: Path | None = None
        self._last_ckpt_iter: int | None = None
        self.history: list[dict[str, float]] = []
        self._obs: torch.Tensor | None = None
        self._cobs: torch.Tensor | None = None
        #: the checkpoint file this runner was restored from (None: a new run, or memory)
        self._resume_source: Path | None = None
        self._claimed = False

    @property
    def model(self) -> torch.nn.Module:
        return self.algo.model

    # ------------------------------------------------------------------ the loop
    def learn(self, num_iterations: int | None = None) -> Path | None:
        """Train until ``cfg.num_iterations`` (or ``num_iterations`` more iterations).

        Saves a checkpoint every ``save_interval`` iterations and at the end; SIGINT/SIGTERM
        finish the current iteration, save and raise TrainingInterrupted; a NaN/inf loss or
        parameter raises NonFiniteError and leaves the last good checkpoint in place. Returns
        the run folder.
        """
        rc = self.cfg.runner
        end = self.cfg.num_iterations if num_iterations is None else self.iteration + num_iterations
        with contextlib.ExitStack() as stack:
            if self.run_dir is not None:
                stack.enter_context(run_folder_lock(self.run_dir))
                remove_stale_temporaries(self.run_dir)
                self._claim_run_folder()
                self._write_config()
            stop = stack.enter_context(_StopSignals())
            log = TrainLogger(self.run_dir, rc.tensorboard, rc.progress, self.iteration, end)
            stack.callback(log.close)
            stack.callback(self._abandon_update)  # an exception: no worker left running
            every = max(rc.save_interval, 1)
            while self.iteration < end:
                after = self.iteration + 1
                self.iterate(log, drain=after >= end or after % every == 0)
                if self.run_dir is not None and (
                    self.iteration % every == 0 or self.iteration >= end
                ):
                    self.save()
                if stop.signum is not None:
                    self.finish_update(log)
                    self._stop(stop.signum)
            self.finish_update(log)
        return self.run_dir

    def iterate(self, log: TrainLogger, drain: bool = True) -> dict[str, float]:
        """One iteration: T env steps through the algorithm, its update, the logs. Returns
        the newest metrics row written ({} when none was: ppo.overlap's first iteration).

        The rollout runs torch on ``runner.num_threads`` threads (MuJoCo's own threads step
        the physics), the update on ``runner.update_threads`` (the cores are free then).
        With ppo.overlap the update is handed to the worker thread and this rollout's row is
        written when it is done, at the end of the next iteration, unless ``drain``: then the
        update runs in line (before a checkpoint, and at the end of ``learn``)."""
        with self._on_learner():
            return self._iterate(log, drain)

    def _iterate(self, log: TrainLogger, drain: bool) -> dict[str, float]:
        algo, env = self.algo, self.env
        if self._obs is None:
            self._reset_env(seed=self.cfg.seed)
        obs, cobs = self._obs, self._cobs
        sim = getattr(env, "sim", None)
        mujoco0 = getattr(sim, "physics_seconds", None)
        clock = time.perf_counter
        t0 = clock()
        t_env = t_act = t_store = 0.0
        n_roll = self._rollout_threads.next()
        try:
            with _torch_threads(n_roll):
                for _ in range(self.cfg.ppo.num_steps):
                    ta = clock()
                    actions = algo.act(obs, cobs)
                    t1 = clock()
                    obs, cobs, rew, term, trunc, info = self._to_learner(
                        env.step(self._to_env(actions))
                    )
                    t2 = clock()
                    self._check_finite(obs, cobs, rew)
                    algo.process_env_step(rew, term, trunc, info)
                    log.process_env_step(info)
                    t_store += clock() - t2
                    t_env += t2 - t1
                    t_act += t1 - ta
                algo.compute_returns(cobs)
            self._obs, self._cobs = obs, cobs
            t2 = clock()
            self._rollout_threads.record(n_roll, t2 - t0)
            row = {
                "perf/rollout_threads": n_roll,
                "train/mean_step_reward": algo.storage.data.raw_rewards.mean().item(),
                "perf/physics_s": t_env,
                "perf/collect_overhead_s": t2 - t0 - t_env,
                "perf/inference_s": t_act,
                "perf/storage_s": t_store,
            }
            if mujoco0 is not None:
                row["perf/mujoco_s"] = sim.physics_seconds - mujoco0
            if algo.overlapped:
                return self._hand_over(log, row, t0, t2, drain)
            n_threads = self._update_threads.next()
            with _torch_threads(n_threads):
                logs = algo.update(self.iteration)
            self._update_threads.record(n_threads, clock() - t2)
        except NonFiniteError as e:
            raise self._non_finite(e) from None
        t3 = clock()
        self.iteration += 1
        self.env_steps += self.cfg.ppo.num_steps * self.num_envs
        logs.update(row)
        logs.update(self._timing(t0, t2, t3, t_env, n_threads))
        return self._emit(log, _Row(self.iteration, self.env_steps, logs, None))

    def _timing(
        self, t0: float, t2: float, t3: float, t_env: float, n_threads: int
    ) -> dict[str, float]:
        steps = self.cfg.ppo.num_steps * self.num_envs
        dt = max(t3 - t0, 1e-9)
        return {
            "perf/learn_s": t3 - t2,
            "perf/update_threads": n_threads,
            "perf/iteration_s": t3 - t0,
            "perf/steps_per_s": steps / dt,
            "perf/physics_fraction": t_env / dt,
            "perf/learn_fraction": (t3 - t2) / dt,
        }

    def _non_finite(self, e: NonFiniteError) -> NonFiniteError:
        msg = f"{e}. Training stopped; last good checkpoint: {self.last_checkpoint}"
        return NonFiniteError(msg)

    def _emit(self, log: TrainLogger, r: _Row) -> dict[str, float]:
        row = log.end_iteration(r.iteration, r.env_steps, r.logs, r.episodes)
        self.history.append(row)
        return row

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
            return self._emit(log, _Row(self.iteration, self.env_steps, {**logs, **row}, episodes))
        row.update(self._timing(t0, t2, time.perf_counter(), row["perf/physics_s"], threads))
        if self._pool is None:
            self._pool = ThreadPoolExecutor(1, thread_name_prefix="riskloco-update")
        pending = _Row(self.iteration, self.env_steps, row, episodes)
        self._inflight = (self._pool.submit(self._timed_update, update_of, job), pending)
        return written

    def _timed_update(self, iteration: int, job: Any) -> dict[str, float]:
        t = time.perf_counter()
        with self._on_learner():  # a device mode is per thread: the worker enters its own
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

    def _abandon_update(self) -> None:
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

    def _check_finite(self, obs: torch.Tensor, cobs: torch.Tensor, rew: torch.Tensor) -> None:
        if not bool(torch.isfinite(rew).all()):
            raise NonFiniteError(f"env returned non-finite rewards at iteration {self.iteration}")
        if not bool(torch.isfinite(obs).all() and torch.isfinite(cobs).all()):
            raise NonFiniteError(
                f"env returned non-finite observations at iteration {self.iteration}"
            )

    def _reset_env(self, seed: int | None) -> None:
        obs, cobs, _ = self.env.reset(seed=seed)
        self._obs, self._cobs = obs.float().to(self.device), cobs.float().to(self.device)

    # ------------------------------------------------------------------ devices
    def _on_learner(self) -> contextlib.AbstractContextManager:
        """Tensors the algorithm creates land on the learner's device: ``torch.device`` as a
        context (a no-op on the CPU, so a CPU learner runs exactly as before)."""
        if self.device.type == "cpu":
            return contextlib.nullcontext()
        return self.device

    def _to_env(self, actions: torch.Tensor) -> torch.Tensor:
        return actions if self.env_device == self.device else actions.to(self.env_device)

    def _to_learner(self, out: tuple) -> tuple:
        """An env step's outputs on the learner's device (the final observations of ``info``
        too; its episode statistics, a few numbers for the logs, on the CPU)."""
        obs, cobs, rew, term, trunc, info = out
        if self.env_device.type != "cpu" and "episode" in info:
            info = {**info, "episode": _tree_to(info["episode"], torch.device("cpu"))}
        if self.env_device == self.device:
            return obs, cobs, rew, term, trunc, info
        dev = self.device
        info = {k: _tree_to(v, dev) if k in ("final_critic_obs", "final_obs") else v
                for k, v in info.items()}  # fmt: skip
        return obs.to(dev), cobs.to(dev), rew.to(dev), term.to(dev), trunc.to(dev), info

    def _stop(self, signum: int) -> None:
        if self.run_dir is not None and self.last_checkpoint_iteration() != self.iteration:
            self.save()
        name = signal.Signals(signum).name
        where = (
            f"checkpoint: {self.last_checkpoint}"
            if self.run_dir is not None
            else "no run folder, nothing saved"
        )
        raise TrainingInterrupted(
            f"{name} at iteration {self.iteration}; {where}", self.last_checkpoint, signum
        )

    def last_checkpoint_iteration(self) -> int | None:
        return self._last_ckpt_iter if self.last_checkpoint is not None else None

    def _claim_run_folder(self) -> None:
        """With the folder's lock held: may this run write here (:func:`riskloco.rl.runs.claim`:
        raises HistoryError when it would rewrite history)? A branch records its parent."""
        assert self.run_dir is not None
        if self._claimed:
            return
        parent = claim(self.run_dir, self.iteration, self._resume_source)
        if parent is not None:
            write_branch(self.run_dir, parent, self.env_steps)
        self._claimed = True

    def _write_config(self) -> None:
        assert self.run_dir is not None
        payload = {
            "config": config_to_dict(self.cfg),
            "env_spec": self.env_spec,
            "name": self.name,
            "versions": versions(),
        }
        atomic_write_json(self.run_dir / "config.json", payload)

    # ------------------------------------------------------------------ checkpoints
    def checkpoint_dict(self) -> dict[str, Any]:
        if self._inflight is not None:
            raise RuntimeError("a checkpoint while an update is in flight (ppo.overlap)")
        exact = bool(getattr(self.env, "supports_exact_resume", False))
        runner_state = {
            "exact": exact,
            "obs": None if self._obs is None else self._obs.clone(),
            "critic_obs": None if self._cobs is None else self._cobs.clone(),
            "algo_runtime": self.algo.runtime_state(),
        }
        if self.algo.update_rng is not None:
            runner_state["update_rng"] = self.algo.update_rng.get_state()
        if self.device.type == "cuda":  # action sampling and minibatch order draw there
            runner_state["cuda_rng"] = torch.cuda.get_rng_state(self.device)
        env_state = self.env.state_dict() if hasattr(self.env, "state_dict") else None
        payload = build_checkpoint(
            self.algo,
            self.cfg,
            name=self.name,
            iteration=self.iteration,
            env_steps=self.env_steps,
            env_spec=self.env_spec,
            env_state=env_state,
            runner_state=runner_state,
        )
        # device-free: a policy trained on a GPU evaluates and deploys on a CPU
        return payload if self.device.type == "cpu" else _tree_to(payload, torch.device("cpu"))

    def save(self, path: str | Path | None = None) -> Path:
        """Write a checkpoint (default: run_dir/checkpoints/ckpt_{iter:06d}.pt and last.pt)."""
        payload = self.checkpoint_dict()
        if path is None:
            if self.run_dir is None:
                raise ValueError("no run folder: pass a path")
            ck_dir = self.run_dir / "checkpoints"
            # last.pt first: a kill between the two writes then leaves last.pt at least as
            # new as every ckpt_*.pt, so `--resume .../last.pt` is always the way on
            save_checkpoint(ck_dir / "last.pt", payload)
            path = save_checkpoint(ck_dir / f"ckpt_{self.iteration:06d}.pt", payload)
            self._prune(ck_dir)
        else:
            path = save_checkpoint(path, payload)
        self.last_checkpoint = Path(path)
        self._last_ckpt_iter = self.iteration
        return self.last_checkpoint

    def _prune(self, ck_dir: Path) -> None:
        k = self.cfg.runner.keep_checkpoints
        if k <= 0:
            return
        files = sorted(ck_dir.glob("ckpt_*.pt"))
        for f in files[:-k]:
            f.unlink(missing_ok=True)

    def load(self, path_or_ckpt: str | Path | dict[str, Any], restore_rng: bool = True) -> None:
        """Restore a checkpoint for resuming (weights, optimiser, lr, normalisers, risk state,
        counters, RNG, env and runner state)."""
        ckpt = path_or_ckpt if isinstance(path_or_ckpt, dict) else load_checkpoint(path_or_ckpt)
        if ckpt["algo"] != self.cfg.algo:
            raise ValueError(f"checkpoint algo {ckpt['algo']!r} != config algo {self.cfg.algo!r}")
        with self._on_learner():  # load_state_dict copies the CPU tensors onto the device
            restore_algorithm(self.algo, ckpt)
        self.algo.sync_behaviour()
        self.iteration = int(ckpt["iteration"])
        self.env_steps = int(ckpt["env_steps"])
        if not isinstance(path_or_ckpt, dict):
            self.last_checkpoint = Path(path_or_ckpt)
            self._last_ckpt_iter = self.iteration
        self._resume_source = None if isinstance(path_or_ckpt, dict) else Path(path_or_ckpt)
        self._claimed = False
        rs = ckpt.get("runner_state") or {}
        env_state = ckpt.get("env_state")
        exact = bool(rs.get("exact")) and bool(getattr(self.env, "supports_exact_resume", False))
        if exact and rs.get("obs") is not None:
            if env_state is not None:
                self.env.load_state_dict(env_state)
            self._obs = rs["obs"].clone().to(self.device)
            self._cobs = rs["critic_obs"].clone().to(self.device)
            self.algo.load_runtime_state(_tree_to(rs.get("algo_runtime") or {}, self.device))
        else:
            if env_state is not None and hasattr(self.env, "load_state_dict"):
                # the env's RNG streams and curriculum first, then fresh episodes drawn from
                # them (no reseed), so the resumed run continues the streams
                self.env.load_state_dict(env_state)
                self._reset_env(seed=None)
            else:
                self._reset_env(seed=self.cfg.seed)
            self.algo.reset_runtime()
        if restore_rng and ckpt.get("rng") is not None:
            set_rng_state(ckpt["rng"])
            if self.algo.update_rng is not None and rs.get("update_rng") is not None:
                self.algo.update_rng.set_state(rs["update_rng"])
            if self.device.type == "cuda" and rs.get("cuda_rng") is not None:
                torch.cuda.set_rng_state(rs["cuda_rng"].cpu(), self.device)


#: the hidden temporary files :func:`riskloco.io.atomic_path` writes in a run folder
STALE_TEMPORARIES = ("checkpoints/.*.pt", ".metrics.*.csv", ".config.*.json")


def remove_stale_temporaries(run_dir: Path) -> list[Path]:
    """Delete the writers' temporary files a killed run left in ``run_dir`` (a SIGKILL between
    a temporary file's creation and its rename); called with the folder's lock held, so no
    other writer owns them. Returns the files removed. No loader reads such a file."""
    gone = []
    for pattern in STALE_TEMPORARIES:
        for f in run_dir.glob(pattern):
            if f.is_file():
                f.unlink(missing_ok=True)
                gone.append(f)
    return gone


def _resolve_run_dir(cfg: TrainConfig) -> Path:
    rc = cfg.runner
    if rc.resume and rc.run_name is None:
        p = Path(rc.resume).resolve()
        if p.parent.name == "checkpoints":
            return p.parent.parent
    return Path(rc.log_dir) / (rc.run_name or default_run_name(cfg))


def train(cfg: TrainConfig, env_factory: Callable[[TrainConfig], Any] | None = None) -> Path:
    """Train with cfg; returns the run folder (config.json, TensorBoard events, checkpoints/).

    Args:
        cfg: the TrainConfig (``cfg.runner.resume`` continues a checkpoint).
        env_factory: ``env_factory(cfg) -> env``; default :func:`make_train_env`.

    Raises ValueError (every field against its domain, the run folder's history: rl.runs)
    before the env is built or anything is written.
    """
    cfg.validate()
    torch.set_num_threads(max(cfg.runner.num_threads, 1))
    run_dir = _resolve_run_dir(cfg)
    if cfg.runner.run_name is None and not cfg.runner.resume:
        cfg = replace(cfg, runner=replace(cfg.runner, run_name=run_dir.name))
    env = (env_factory or make_train_env)(cfg)
    try:
        runner = Runner(env, cfg, run_dir)
        if cfg.runner.resume:
            runner.load(cfg.runner.resume)
        runner.learn()
    finally:
        if hasattr(env, "close"):
            env.close()
    return run_dir
