"""Perturbations of the paper's environment table, as observation and action transforms.

Each transform keeps per-world state in tensors, is reset for the worlds that start a new
episode, and is applied to the whole batch without a Python loop over worlds. The env builds
the list of transforms from :class:`~riskloco.envs.config.PerturbationConfig`; nothing in the
step function tests which scenario is running.
"""

from __future__ import annotations

import torch

from riskloco.envs.config import PerturbationConfig
from riskloco.envs.mdp.observations import obs_slices


class ObsTransform:
    """Per-world stateful transform of the actor's observation.

    Each control step the env calls it exactly once per world: ``__call__(obs[N, D])`` for
    every world, and, for the worlds that start a new episode in that step, ``reset(ids)``
    then ``first(ids, rows[n, D])`` on the new episode's first observation.
    """

    def restart(self) -> None:
        """A new run (``env.reset()``): forget all state."""

    def reset(self, ids: torch.Tensor) -> None:  # pragma: no cover - interface
        pass

    def first(self, ids: torch.Tensor, rows: torch.Tensor) -> torch.Tensor:
        """The first observation rows[n, D] of worlds ``ids`` after their reset."""
        raise NotImplementedError  # pragma: no cover - interface

    def __call__(self, obs: torch.Tensor) -> torch.Tensor:  # pragma: no cover - interface
        raise NotImplementedError


class BrownianLinVelBias(ObsTransform):
    """Adds a random-walk bias to the base linear-velocity observation.

    Per control step, bias <- bias + drift + sigma * N(0, 1) on each axis. The bias is the
    robot's, not the episode's: it persists across episode resets and restarts from 0 every
    ``period_steps`` control steps of each world's own clock, at a random phase per world
    (``period_steps=None``: it never restarts and every world starts at 0). With a phase,
    a world's bias starts as the walk would be after that many steps, so the batch is in
    its stationary distribution from the first step.
    """

    def __init__(
        self,
        num_envs: int,
        drift: float,
        sigma: float,
        gen: torch.Generator,
        period_steps: int | None = None,
    ):
        self.drift, self.sigma, self.gen = drift, sigma, gen
        self.period = None if period_steps is None else max(1, int(period_steps))
        dev = gen.device  # the env's device: its generator draws there
        self.bias = torch.zeros(num_envs, 3, device=dev)
        self.age = torch.zeros(num_envs, dtype=torch.long, device=dev)
        self.sl = obs_slices()["base_lin_vel"]
        self.restart()

    def restart(self) -> None:
        """Start every world's walk afresh (a new run): new phases, biases to match."""
        n = self.bias.shape[0]
        if self.period is None:
            self.bias.zero_()
            self.age.zero_()
            return
        dev = self.gen.device
        self.age = torch.randint(0, self.period, (n,), generator=self.gen, device=dev)
        a = self.age.float()[:, None]
        noise = torch.randn(n, 3, generator=self.gen, device=dev)
        self.bias = self.drift * a + self.sigma * a.sqrt() * noise

    def reset(self, ids: torch.Tensor) -> None:
        """Episode resets leave the bias alone (see the class doc)."""

    def first(self, ids: torch.Tensor, rows: torch.Tensor) -> torch.Tensor:
        rows = rows.clone()
        rows[:, self.sl] += self.bias[ids]
        return rows

    def __call__(self, obs: torch.Tensor) -> torch.Tensor:
        noise = torch.randn(self.bias.shape, generator=self.gen, device=self.gen.device)
        self.bias += self.drift + self.sigma * noise
        if self.period is not None:
            self.age += 1
            due = self.age >= self.period
            self.bias[due] = 0.0
            self.age[due] = 0
        obs = obs.clone()
        obs[:, self.sl] += self.bias
        return obs


class ObservationJitter(ObsTransform):
    """With probability p, replace a world's observation by one 1..max_lag steps old.

    History is per world; right after a reset only the new episode's observations are used.
    """

    def __init__(
        self, num_envs: int, obs_dim: int, prob: float, max_lag: int, gen: torch.Generator
    ):
        self.prob, self.max_lag, self.gen = prob, max_lag, gen
        dev = gen.device
        self.history = torch.zeros(max_lag + 1, num_envs, obs_dim, device=dev)  # [0] = newest
        self.filled = torch.zeros(num_envs, dtype=torch.long, device=dev)  # valid past entries
        self.replaced = torch.zeros(num_envs, dtype=torch.bool, device=dev)  # last choice (tests)
        self.arange = torch.arange(num_envs, device=dev)

    def restart(self) -> None:
        self.filled.zero_()

    def reset(self, ids: torch.Tensor) -> None:
        self.filled[ids] = 0

    def first(self, ids: torch.Tensor, rows: torch.Tensor) -> torch.Tensor:
        self.history[0, ids] = rows
        self.filled[ids] = 1
        self.replaced[ids] = False
        return rows

    def __call__(self, obs: torch.Tensor) -> torch.Tensor:
        self.history = torch.roll(self.history, 1, dims=0)
        self.history[0] = obs
        avail = torch.clamp(self.filled, max=self.max_lag)
        self.filled += 1
        dev = self.gen.device
        lag = torch.randint(1, self.max_lag + 1, (obs.shape[0],), generator=self.gen, device=dev)
        lag = torch.minimum(lag, avail)
        u = torch.rand(obs.shape[0], generator=self.gen, device=dev)
        replace = (u < self.prob) & (avail > 0)
        lag = torch.where(replace, lag, torch.zeros_like(lag))
        self.replaced = replace
        return self.history[lag, self.arange]


class ActionDelay:
    """Delays joint targets by a whole number of physics steps per world (exact, not rounded
    to the control period): returns per-substep targets ``[N, decimation, 12]`` from a queue.

    ``delay_substeps`` fixes every world's delay; with ``max_delay_substeps`` (and ``gen``)
    each world's delay is drawn uniformly in [delay_substeps, max_delay_substeps] at each of
    its resets (``delays[N]``). At reset, the queue of the reset worlds is filled with the new
    episode's first target.
    """

    def __init__(
        self,
        num_envs: int,
        num_joints: int,
        delay_substeps: int,
        decimation: int,
        max_delay_substeps: int | None = None,
        gen: torch.Generator | None = None,
        device: torch.device | str = "cpu",
    ):
        top = delay_substeps if max_delay_substeps is None else max_delay_substeps
        if top < delay_substeps:
            raise ValueError(f"max_delay_substeps {top} is below delay_substeps {delay_substeps}")
        if top > delay_substeps and gen is None:
            raise ValueError("a delay range needs a generator to draw each world's delay")
        self.low, self.delay, self.decimation, self.gen = delay_substeps, top, decimation, gen
        # queue of per-substep targets, oldest first; length max delay + decimation
        self.queue = torch.zeros(num_envs, top + decimation, num_joints, device=device)
        self.needs_fill = torch.ones(num_envs, dtype=torch.bool, device=device)
        self.delays = torch.full((num_envs,), top, dtype=torch.long, device=device)
        """[N] each world's delay in physics steps (its episode's draw)."""
        self._rows = torch.arange(num_envs, device=device)[:, None]
        self._sub = torch.arange(decimation, device=device)[None, :]

    def reset(self, ids: torch.Tensor) -> None:
        self.needs_fill[ids] = True
        if self.delay > self.low:
            n = ids.numel()
            self.delays[ids] = torch.randint(
                self.low, self.delay + 1, (n,), generator=self.gen, device=self.delays.device
            )

    def __call__(self, targets: torch.Tensor) -> torch.Tensor:
        fill = self.needs_fill
        if fill.any():
            self.queue[fill] = targets[fill].unsqueeze(1)
            self.needs_fill[:] = False
        d = self.decimation
        new = targets.unsqueeze(1).expand(-1, d, -1)
        self.queue = torch.cat([self.queue[:, d:], new], dim=1)
        if self.delay == self.low:
            return self.queue[:, :d].clone()
        # world i's substep j applies the target of (j - delays[i]) substeps ago
        return self.queue[self._rows, (self.delay - self.delays)[:, None] + self._sub]


def build_obs_transforms(
    p: PerturbationConfig,
    num_envs: int,
    obs_dim: int,
    gen: torch.Generator,
    control_dt: float = 0.02,
) -> list[ObsTransform]:
    out: list[ObsTransform] = []
    if p.brownian_drift != 0.0 or p.brownian_sigma != 0.0:
        period = int(round(p.brownian_period_s / control_dt))
        out.append(BrownianLinVelBias(num_envs, p.brownian_drift, p.brownian_sigma, gen, period))
    if p.jitter_prob > 0.0:
        out.append(ObservationJitter(num_envs, obs_dim, p.jitter_prob, p.jitter_max_lag, gen))
    return out
