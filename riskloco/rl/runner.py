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

Overlap (``--ppo.overlap``, measured slower and off by default) is a subclass outside this
loop's main path: :class:`riskloco.rl.overlap.OverlapRunner`; :func:`make_runner` picks it.
The loop gives it two hooks: :meth:`Runner.update_step` (the update after a rollout) and
:meth:`Runner.finish_update` (wait for an update in flight; nothing here).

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

import contextlib
import os
import random
import signal
import threading
import time
from collections.abc import Callable, Iterator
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
    CheckpointError,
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
from riskloco.rl.threads import (
    ThreadChoice,
    cores,
    rollout_threads,
    rollout_threads_label,
    threads_label,
    torch_threads,
    update_threads,
)

__all__ = [
    "Runner",
    "make_runner",
    "register_runner",
    "train",
    "make_train_env",
    "default_run_name",
    "seed_everything",
    "NonFiniteError",
    "TrainingInterrupted",
    "RunFolderLocked",
    "METRICS_COLUMNS",
    "METRICS_CVAR_ALPHA",
    "ThreadChoice",
    "rollout_threads_label",
    "threads_label",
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
class Row:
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


class _StopSignals:
    """SIGINT / SIGTERM: the first sets ``signum`` (the loop stops after the iteration), a
    second aborts with KeyboardInterrupt. Restores the handlers in force before on exit."""

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self) -> None:
        self.signum: int | None = None
        self._old: dict[int, Any] = {}

    def _handler(self, signum, frame):
        if self.signum is not None:  # second signal: abort now (exit 128 + signum)
            stop = KeyboardInterrupt(f"second {signal.Signals(signum).name}: aborted")
            stop.signum = signum  # type: ignore[attr-defined]
            raise stop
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

    #: whether this runner runs ``ppo.overlap`` (:class:`riskloco.rl.overlap.OverlapRunner`)
    overlaps: bool = False

    def __init__(self, env: Any, cfg: TrainConfig, log_dir: str | Path | None = None):
        if cfg.ppo.overlap and not self.overlaps:
            raise ValueError(
                "--ppo.overlap runs on riskloco.rl.overlap.OverlapRunner; build the runner "
                "with riskloco.rl.runner.make_runner"
            )
        self.env, self.cfg = env, cfg
        # between rollouts and updates (checks, logging): 1 thread unless fixed
        torch.set_num_threads(max(cfg.runner.num_threads, 1))
        self._update_threads = ThreadChoice(
            getattr(cfg.runner, "update_threads", 0), update_threads(cfg.runner)
        )
        self._rollout_threads = ThreadChoice(
            rollout_threads(cfg.runner, cfg.ppo.overlap), cores(), probes=3, skip=1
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
            stack.callback(self.abandon_update)  # an exception: no update left running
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
        """One iteration: T env steps through the algorithm, its update
        (:meth:`update_step`), the logs. Returns the newest metrics row written ({} when
        none was: an overlapped runner's first iteration).

        The rollout runs torch on ``runner.num_threads`` threads (MuJoCo's own threads step
        the physics), the update on ``runner.update_threads`` (the cores are free then).
        ``drain``: the update must be done when this returns (before a checkpoint, and at the
        end of ``learn``); the in-line update always is."""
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
            with torch_threads(n_roll):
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
            return self.update_step(log, row, t0, t2, drain)
        except NonFiniteError as e:
            raise self._non_finite(e) from None

    def update_step(
        self, log: TrainLogger, row: dict[str, float], t0: float, t2: float, drain: bool
    ) -> dict[str, float]:
        """The update after a rollout that started at ``t0`` and ended at ``t2``
        (``row``: its logs), in line on ``runner.update_threads``; writes the iteration's
        metrics row and returns it. (``drain`` matters only to an overlapped runner.)"""
        clock = time.perf_counter
        n_threads = self._update_threads.next()
        with torch_threads(n_threads):
            logs = self.algo.update(self.iteration)
        self._update_threads.record(n_threads, clock() - t2)
        t3 = clock()
        self.iteration += 1
        self.env_steps += self.cfg.ppo.num_steps * self.num_envs
        logs.update(row)
        logs.update(self._timing(t0, t2, t3, row["perf/physics_s"], n_threads))
        return self._emit(log, Row(self.iteration, self.env_steps, logs, None))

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

    def _emit(self, log: TrainLogger, r: Row) -> dict[str, float]:
        row = log.end_iteration(r.iteration, r.env_steps, r.logs, r.episodes)
        self.history.append(row)
        return row

    def finish_update(self, log: TrainLogger) -> dict[str, float]:
        """Wait for an update in flight and write its row (an overlapped runner's); the
        in-line update leaves none: returns {}."""
        return {}

    def abandon_update(self) -> None:
        """Leaving learn() by an exception: stop any update in flight (none here)."""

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
        source = "<checkpoint>" if isinstance(path_or_ckpt, dict) else path_or_ckpt
        with self._on_learner():  # load_state_dict copies the CPU tensors onto the device
            restore_algorithm(self.algo, ckpt, source)
        try:
            self._restore_state(ckpt, restore_rng)
        except CheckpointError:
            raise
        except (RuntimeError, KeyError, ValueError, TypeError, AttributeError, IndexError) as e:
            first = (str(e).splitlines() or [type(e).__name__])[0][:300]
            raise CheckpointError(
                f"checkpoint {source}: its runner, env or RNG state cannot be restored "
                f"({type(e).__name__}: {first})"
            ) from None
        if not isinstance(path_or_ckpt, dict):
            self.last_checkpoint = Path(path_or_ckpt)
            self._last_ckpt_iter = self.iteration
        self._resume_source = None if isinstance(path_or_ckpt, dict) else Path(path_or_ckpt)
        self._claimed = False

    def _restore_state(self, ckpt: dict[str, Any], restore_rng: bool) -> None:
        """Counters, the env's and the runner's state and the RNG streams of ``ckpt``."""
        self.algo.sync_behaviour()
        self.iteration = int(ckpt["iteration"])
        self.env_steps = int(ckpt["env_steps"])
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


#: runner classes beside :class:`Runner`, by the setting that selects them (``"overlap"``:
#: riskloco.rl.overlap registers its runner when imported, which ``import riskloco.rl`` does)
_VARIANTS: dict[str, type[Runner]] = {}


def register_runner(setting: str, cls: type[Runner]) -> None:
    """Register the runner class a setting selects (``"overlap"``: ``ppo.overlap``)."""
    _VARIANTS[setting] = cls


def make_runner(env: Any, cfg: TrainConfig, log_dir: str | Path | None = None) -> Runner:
    """The runner ``cfg`` needs: :class:`Runner`, or with ``ppo.overlap`` the overlapped one
    (:class:`riskloco.rl.overlap.OverlapRunner`)."""
    if cfg.ppo.overlap:
        return _VARIANTS["overlap"](env, cfg, log_dir)
    return Runner(env, cfg, log_dir)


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
        runner = make_runner(env, cfg, run_dir)
        if cfg.runner.resume:
            runner.load(cfg.runner.resume)
        runner.learn()
    finally:
        if hasattr(env, "close"):
            env.close()
    return run_dir
