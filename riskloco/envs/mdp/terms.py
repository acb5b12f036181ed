"""MDP terms declared once (the mjlab / Isaac Lab manager style), and the small managers that
run them.

A term is a function plus its parameters, declared in one place:

* reward: ``func(env, **params) -> Tensor[N]`` (unweighted, per step), weight and
  parameters declared on :class:`~riskloco.envs.config.RewardsConfig` with :func:`reward`;
  the field's name is the term's name and names its function in
  :mod:`riskloco.envs.mdp.rewards`. Nothing else lists the reward terms.
* termination: ``func(env, **params) -> Tensor[N] (bool)``, with a ``time_out`` flag:
  time-out terms end an episode as a truncation, the others as a termination (the two are
  never merged); declared in :func:`riskloco.envs.mdp.terminations.terms`.
* event: ``func(env, ids, **params) -> None`` with a mode: ``startup`` (once, at
  construction, for all worlds), ``reset`` (for the worlds that start an episode) or
  ``interval`` (when a world's timer runs out: first at ``first_s`` into its episode, then
  every ``interval_s``); declared in :func:`riskloco.envs.mdp.events.terms`.
* curriculum: ``func(env, ended_ids, **params) -> float`` (a value to log), called every
  step; declared in :func:`riskloco.envs.mdp.commands.curriculum_terms`.

A term's name is its function's name.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import Field, dataclass, field, fields
from typing import TYPE_CHECKING, Any, Literal

import torch

if TYPE_CHECKING:
    from riskloco.envs.velocity import VelocityEnv

__all__ = [
    "CurriculumTerm",
    "EventManager",
    "EventTerm",
    "RewardTerm",
    "TerminationManager",
    "TerminationTerm",
    "reward",
    "reward_terms",
]


def reward(weight: float, **params: str) -> Any:
    """Declare a reward term on ``RewardsConfig``: a float field holding its ``weight``;
    ``params`` map the term function's keyword arguments to other ``RewardsConfig`` fields
    (e.g. ``sigma="tracking_sigma"``)."""
    return field(default=float(weight), metadata={"reward": True, "params": dict(params)})


@dataclass(frozen=True)
class RewardTerm:
    """``weight * func(env, **params) * control_dt`` per step."""

    name: str
    func: Callable[..., torch.Tensor]
    weight: float
    params: Mapping[str, Any] = field(default_factory=dict)


def reward_fields(cfg_type: type) -> tuple[Field, ...]:
    """The fields of a rewards config class declared with :func:`reward`, in order."""
    return tuple(f for f in fields(cfg_type) if f.metadata.get("reward"))


def reward_terms(cfg: Any, module: Any = None) -> list[RewardTerm]:
    """Every reward term of ``cfg`` (a ``RewardsConfig``), its function looked up by name in
    ``module`` (default :mod:`riskloco.envs.mdp.rewards`); zero weights included."""
    if module is None:
        from riskloco.envs.mdp import rewards as module
    out = []
    for f in reward_fields(type(cfg)):
        func = getattr(module, f.name, None)
        if not callable(func):
            raise TypeError(
                f"reward term {f.name!r} is declared on {type(cfg).__name__} but "
                f"{module.__name__} has no function {f.name}(env, **params)"
            )
        params = {k: getattr(cfg, v) for k, v in f.metadata["params"].items()}
        out.append(RewardTerm(f.name, func, float(getattr(cfg, f.name)), params))
    return out


@dataclass(frozen=True)
class TerminationTerm:
    """Ends the episodes where ``func(env, **params)`` is True; ``time_out``: as a
    truncation. ``enabled`` False leaves the term declared but off."""

    func: Callable[..., torch.Tensor]
    params: Mapping[str, Any] = field(default_factory=dict)
    time_out: bool = False
    enabled: bool = True

    @property
    def name(self) -> str:
        return self.func.__name__


class TerminationManager:
    """Evaluates the termination terms; ``compute(env)`` returns (terminated[N],
    truncated[N], values) with ``values[name]`` each term's Tensor[N] (bool)."""

    def __init__(self, terms: list[TerminationTerm]):
        self.terms = [t for t in terms if t.enabled]

    def compute(self, env: VelocityEnv):
        n = env.num_envs
        terminated = torch.zeros(n, dtype=torch.bool, device=env.device)
        time_out = torch.zeros(n, dtype=torch.bool, device=env.device)
        values = {}
        for t in self.terms:
            v = t.func(env, **t.params)
            values[t.name] = v
            if t.time_out:
                time_out |= v
            else:
                terminated |= v
        return terminated, time_out & ~terminated, values


EventMode = Literal["startup", "reset", "interval"]


@dataclass(frozen=True)
class EventTerm:
    """``func(env, ids, **params)`` at ``mode`` time (see the module docstring)."""

    func: Callable[..., None]
    mode: EventMode
    params: Mapping[str, Any] = field(default_factory=dict)
    interval_s: float = 0.0
    first_s: tuple[float, float] | None = None
    interval_max_s: float | None = None
    """intervals drawn in [interval_s, interval_max_s] after each event (None: fixed)."""

    def __post_init__(self) -> None:
        if self.mode not in ("startup", "reset", "interval"):
            raise ValueError(f"event mode must be startup, reset or interval, got {self.mode!r}")
        if self.mode == "interval" and not self.interval_s > 0:
            raise ValueError(f"interval event {self.name} needs interval_s > 0")

    @property
    def name(self) -> str:
        return self.func.__name__


class EventManager:
    """Runs the event terms. Interval events keep one timer per world in control steps:
    drawn from U(first_s) at each episode reset (``reset_timers``), then every
    ``interval_s`` (``interval``)."""

    def __init__(
        self,
        terms: list[EventTerm],
        num_envs: int,
        control_dt: float,
        device: torch.device | str = "cpu",
    ):
        self.terms = list(terms)
        self.device = torch.device(device)
        self.num_envs = num_envs
        self.by_mode = {m: [t for t in terms if t.mode == m] for m in ("startup", "reset")}
        self.intervals = [t for t in terms if t.mode == "interval"]
        self.period = {
            t.name: max(1, int(round(t.interval_s / control_dt))) for t in self.intervals
        }
        self.period_max = {
            t.name: max(self.period[t.name], int(round(t.interval_max_s / control_dt)))
            for t in self.intervals
            if t.interval_max_s is not None
        }
        self.first = {
            t.name: tuple(max(1, int(round(s / control_dt))) for s in (t.first_s or (0.0, 0.0)))
            for t in self.intervals
        }
        self.timers = {
            t.name: torch.zeros(num_envs, dtype=torch.long, device=self.device)
            for t in self.intervals
        }

    def startup(self, env: VelocityEnv) -> None:
        ids = torch.arange(self.num_envs, device=self.device)
        for t in self.by_mode["startup"]:
            t.func(env, ids, **t.params)

    def reset(self, env: VelocityEnv, ids: torch.Tensor) -> None:
        for t in self.by_mode["reset"]:
            t.func(env, ids, **t.params)

    def reset_timers(self, ids: torch.Tensor, gen: torch.Generator) -> None:
        for t in self.intervals:
            lo, hi = self.first[t.name]
            if t.first_s is None:
                lo = hi = self.period[t.name]
            self.timers[t.name][ids] = torch.randint(
                lo, hi + 1, (ids.numel(),), generator=gen, device=gen.device
            )

    def interval(self, env: VelocityEnv) -> None:
        for t in self.intervals:
            timer = self.timers[t.name]
            timer -= 1
            ids = torch.nonzero(timer <= 0).squeeze(1)
            if ids.numel() == 0:
                continue
            top = self.period_max.get(t.name)
            if top is None:
                timer[ids] = self.period[t.name]
            else:
                lo = self.period[t.name]
                timer[ids] = torch.randint(
                    lo, top + 1, (ids.numel(),), generator=env.gen, device=timer.device
                )
            t.func(env, ids, **t.params)


@dataclass(frozen=True)
class CurriculumTerm:
    """``func(env, ended_ids, **params) -> float`` every step, logged as
    ``curriculum/<log_key>`` (default: the term's name)."""

    func: Callable[..., float]
    params: Mapping[str, Any] = field(default_factory=dict)
    log_key: str | None = None

    @property
    def name(self) -> str:
        return self.func.__name__
