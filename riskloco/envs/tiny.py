"""Tiny synthetic batched envs with the riskloco env API (docs/CONTRACTS.md), for tests and
smoke runs (registered in :mod:`riskloco.envs`; this module does not import it).

* ``riskloco/Tiny-v0`` (:class:`TinyReachEnv`): a 2-D point mass steered to a random goal;
  learnable in seconds. Time-outs at ``max_steps``, terminations when it leaves the arena.
  The critic sees the time fraction too (asymmetric obs), so time-out values are learnable.
* ``riskloco/RiskChoice-v0`` (:class:`RiskChoiceEnv`): a few-step risk MDP. Step 0: the sign of
  the action picks the safe (a <= 0) or the risky (a > 0) branch, reward 0; ``wait_steps``
  (6) steps of reward 0 follow; then the safe branch pays ``safe`` (1), the risky one ``win``
  (8) w.p. 1 - p_loss, else a loss ~ Uniform(loss_low, loss_high) = U(-40, 0), p_loss = 0.2,
  and the episode terminates (length wait_steps + 2 = 8). Risky: mean 2.4 > 1, but
  CVaR_0.1 = -30, CVaR_0.25 = -14.4, CVaR_0.5 = -3.2, CVaR_0.75 = 0.53 (all < 1): only a
  risk-neutral learner should pick it. The loss is spread (not an atom) on purpose: with beta
  tracking VaR_alpha (Eq. beta) the CVaR-PPO Lagrangian at lambda = lambda_max weighs
  E[D] + lambda (CVaR - VaR), the spread of the tail; with an atom at the bottom the risky
  policy would be a fixed point. The wait lets risk reach the choice through bootstrapped
  values (DPPO's mechanism), not only through the realised outcome.

Both keep their full state in ``state_dict()`` (``supports_exact_resume = True``).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, replace
from typing import Annotated, Any, ClassVar

import torch

from riskloco.domains import Checked, Int, Real, check_tree

__all__ = [
    "EpisodeTracker",
    "TinyReachEnv",
    "RiskChoiceEnv",
    "TinyEnvConfig",
    "RiskChoiceEnvConfig",
    "TINY_WORLDS",
    "TINY_WORLD_NAMES",
    "TINY_TRAINING_STEP",
    "tiny_world",
    "tiny_train_dist",
]


class EpisodeTracker:
    """Running undiscounted return and length per world; puts the ended episodes in
    ``info["episode"]`` (the batched-env contract) and restarts their counters."""

    def __init__(self, n: int):
        self.ret = torch.zeros(n)
        self.len = torch.zeros(n, dtype=torch.long)

    def step(self, reward: torch.Tensor, done: torch.Tensor, info: dict) -> None:
        self.ret += reward
        self.len += 1
        if bool(done.any()):
            info["episode"] = {"return": self.ret[done].clone(), "length": self.len[done].clone()}
            self.ret[done] = 0.0
            self.len[done] = 0

    def reset(self) -> None:
        self.ret.zero_()
        self.len.zero_()


class _TinyBase:
    device = torch.device("cpu")
    supports_exact_resume = True
    env_id = ""

    def __init__(self, num_envs: int, seed: int = 0):
        self.num_envs = int(num_envs)
        self.seed = int(seed)
        self.gen = torch.Generator().manual_seed(self.seed)
        self.tracker = EpisodeTracker(self.num_envs)

    def _rand(self, *shape: int) -> torch.Tensor:
        return torch.rand(*shape, generator=self.gen)

    def close(self) -> None:
        pass

    def spec(self) -> dict:
        return {
            "env_id": self.env_id,
            "num_obs": self.num_obs,
            "num_critic_obs": self.num_critic_obs,
            "num_actions": self.num_actions,
            "env_config": self.config(),
        }


class TinyReachEnv(_TinyBase):
    """Point mass: pos += step_size * clip(a, -1, 1); reward = -|goal - pos|."""

    env_id = "riskloco/Tiny-v0"
    num_obs = 4
    num_critic_obs = 5
    num_actions = 2

    def __init__(
        self,
        num_envs: int = 64,
        seed: int = 0,
        max_steps: int = 40,
        step_size: float = 0.1,
        arena: float = 2.0,
    ):
        super().__init__(num_envs, seed)
        self.max_steps, self.step_size, self.arena = int(max_steps), float(step_size), float(arena)
        self.pos = torch.zeros(self.num_envs, 2)
        self.goal = torch.zeros(self.num_envs, 2)
        self.t = torch.zeros(self.num_envs, dtype=torch.long)

    def config(self) -> dict:
        return {"max_steps": self.max_steps, "step_size": self.step_size, "arena": self.arena}

    def _reset_ids(self, mask: torch.Tensor) -> None:
        n = int(mask.sum())
        if n == 0:
            return
        self.pos[mask] = self._rand(n, 2) * 2 - 1
        self.goal[mask] = self._rand(n, 2) * 2 - 1
        self.t[mask] = 0

    def _obs(self):
        obs = torch.cat([self.pos, self.goal - self.pos], -1)
        frac = (self.t.float() / self.max_steps).unsqueeze(-1)
        return obs, torch.cat([obs, frac], -1)

    def reset(self, seed: int | None = None):
        if seed is not None:
            self.gen.manual_seed(int(seed))
        self._reset_ids(torch.ones(self.num_envs, dtype=torch.bool))
        self.tracker = EpisodeTracker(self.num_envs)
        obs, cobs = self._obs()
        return obs, cobs, {}

    def step(self, actions: torch.Tensor):
        a = torch.clamp(actions.reshape(self.num_envs, 2), -1.0, 1.0)
        self.pos = self.pos + self.step_size * a
        self.t += 1
        dist = torch.linalg.norm(self.goal - self.pos, dim=-1)
        reward = -dist
        terminated = (self.pos.abs() > self.arena).any(-1)
        truncated = (self.t >= self.max_steps) & ~terminated
        reward = torch.where(terminated, reward - 10.0, reward)
        _, final_cobs = self._obs()
        info: dict = {"final_critic_obs": final_cobs, "log": {"mean_dist": dist.mean().item()}}
        done = terminated | truncated
        self.tracker.step(reward, done, info)
        self._reset_ids(done)
        obs, cobs = self._obs()
        return obs, cobs, reward, terminated, truncated, info

    def state_dict(self) -> dict:
        return {
            "pos": self.pos.clone(),
            "goal": self.goal.clone(),
            "t": self.t.clone(),
            "gen": self.gen.get_state(),
            "ep_ret": self.tracker.ret.clone(),
            "ep_len": self.tracker.len.clone(),
        }

    def load_state_dict(self, s: dict) -> None:
        self.pos, self.goal, self.t = s["pos"].clone(), s["goal"].clone(), s["t"].clone()
        self.gen.set_state(s["gen"])
        self.tracker.ret, self.tracker.len = s["ep_ret"].clone(), s["ep_len"].clone()

    def current_obs(self):
        return self._obs()


class RiskChoiceEnv(_TinyBase):
    """Safe-versus-risky choice (see the module docstring).

    Step 0 chooses the branch (action[0] > 0: risky); ``wait_steps`` steps of reward 0 follow;
    the next step pays the branch's outcome and terminates (episode length wait_steps + 2).
    obs = critic_obs = [choosing, safe branch, risky branch, steps waited / wait_steps].
    """

    env_id = "riskloco/RiskChoice-v0"
    num_obs = 4
    num_critic_obs = 4
    num_actions = 1

    def __init__(
        self,
        num_envs: int = 64,
        seed: int = 0,
        safe: float = 1.0,
        win: float = 8.0,
        p_loss: float = 0.2,
        loss_low: float = -40.0,
        loss_high: float = 0.0,
        wait_steps: int = 6,
    ):
        super().__init__(num_envs, seed)
        self.safe, self.win, self.p_loss = float(safe), float(win), float(p_loss)
        self.loss_low, self.loss_high = float(loss_low), float(loss_high)
        self.wait_steps = int(wait_steps)
        # phase 0: choose; 1: safe branch; 2: risky branch. c: steps spent in the branch
        self.phase = torch.zeros(self.num_envs, dtype=torch.long)
        self.c = torch.zeros(self.num_envs, dtype=torch.long)

    def config(self) -> dict:
        return {
            "safe": self.safe,
            "win": self.win,
            "p_loss": self.p_loss,
            "loss_low": self.loss_low,
            "loss_high": self.loss_high,
            "wait_steps": self.wait_steps,
        }

    def _obs(self):
        oh = torch.nn.functional.one_hot(self.phase, 3).float()
        frac = (self.c.float() / max(self.wait_steps, 1)).unsqueeze(-1)
        obs = torch.cat([oh, frac], -1)
        return obs, obs.clone()

    def reset(self, seed: int | None = None):
        if seed is not None:
            self.gen.manual_seed(int(seed))
        self.phase.zero_()
        self.c.zero_()
        self.tracker = EpisodeTracker(self.num_envs)
        obs, cobs = self._obs()
        return obs, cobs, {}

    def step(self, actions: torch.Tensor):
        a = actions.reshape(self.num_envs, -1)[:, 0]
        choosing = self.phase == 0
        paying = (~choosing) & (self.c >= self.wait_steps)
        lose = self._rand(self.num_envs) < self.p_loss
        loss = self.loss_low + (self.loss_high - self.loss_low) * self._rand(self.num_envs)
        risky_pay = torch.where(lose, loss, torch.tensor(self.win))
        pay = torch.where(self.phase == 1, torch.tensor(self.safe), risky_pay)
        reward = torch.where(paying, pay, torch.zeros(self.num_envs))
        risky_frac = (
            (a[choosing] > 0).float().mean().item() if bool(choosing.any()) else float("nan")
        )
        terminated = paying
        truncated = torch.zeros(self.num_envs, dtype=torch.bool)
        # advance
        self.c = torch.where(choosing, torch.zeros_like(self.c), self.c + 1)
        self.phase = torch.where(choosing, torch.where(a > 0, 2, 1), self.phase)
        _, final_cobs = self._obs()
        self.phase = torch.where(terminated, torch.zeros_like(self.phase), self.phase)
        self.c = torch.where(terminated, torch.zeros_like(self.c), self.c)
        info: dict = {"final_critic_obs": final_cobs, "log": {"risky_fraction": risky_frac}}
        self.tracker.step(reward, terminated, info)
        obs, cobs = self._obs()
        return obs, cobs, reward, terminated, truncated, info

    def state_dict(self) -> dict:
        return {
            "phase": self.phase.clone(),
            "c": self.c.clone(),
            "gen": self.gen.get_state(),
            "ep_ret": self.tracker.ret.clone(),
            "ep_len": self.tracker.len.clone(),
        }

    def load_state_dict(self, s: dict) -> None:
        self.phase, self.c = s["phase"].clone(), s["c"].clone()
        self.gen.set_state(s["gen"])
        self.tracker.ret, self.tracker.len = s["ep_ret"].clone(), s["ep_len"].clone()


# -- the tasks' configs, evaluation worlds and training distributions -------------------------

#: parallel worlds of a synthetic env
_NUM_ENVS = Int(1, 1 << 16)


@dataclass(frozen=True)
class TinyEnvConfig(Checked):
    """riskloco/Tiny-v0: a 2-D point mass steered to a random goal; learns in seconds (tests,
    smoke runs)."""

    id: ClassVar[str] = "riskloco/Tiny-v0"
    num_envs: Annotated[int, _NUM_ENVS] = 64
    """parallel worlds."""
    max_steps: Annotated[int, Int(1, 10**6)] = 40
    """episode time-out in steps (a truncation)."""
    step_size: Annotated[float, Real(0.0, 100.0, lo_open=True)] = 0.1
    """position change per unit of action."""
    arena: Annotated[float, Real(0.0, 1000.0, lo_open=True)] = 2.0
    """half-width of the arena; leaving it terminates the episode."""

    def make(self, seed: int) -> Any:
        """Build the env (seeded with ``seed``)."""
        return TinyReachEnv(seed=int(seed), **dataclasses.asdict(self))

    def validate(self) -> None:
        """Raise ValueError naming the bad value (every field against its domain)."""
        check_tree(self, "--env.")


_PAYOFF = Real(-1e6, 1e6)


@dataclass(frozen=True)
class RiskChoiceEnvConfig(Checked):
    """riskloco/RiskChoice-v0: a few-step safe-versus-risky choice (risky: higher mean, worse
    CVaR); only a risk-neutral learner should pick the risky branch."""

    id: ClassVar[str] = "riskloco/RiskChoice-v0"
    num_envs: Annotated[int, _NUM_ENVS] = 64
    """parallel worlds."""
    safe: Annotated[float, _PAYOFF] = 1.0
    """pay-off of the safe branch."""
    win: Annotated[float, _PAYOFF] = 8.0
    """pay-off of the risky branch when it does not lose."""
    p_loss: Annotated[float, Real(0.0, 1.0)] = 0.2
    """probability that the risky branch loses."""
    loss_low: Annotated[float, _PAYOFF] = -40.0
    """a loss is uniform on [loss_low, loss_high]."""
    loss_high: Annotated[float, _PAYOFF] = 0.0
    """see loss_low."""
    wait_steps: Annotated[int, Int(0, 10**4)] = 6
    """zero-reward steps between the choice and its pay-off."""

    def cross_checks(self, flag: Any) -> None:
        """The rules between fields (``flag(name)`` names a field)."""
        if not self.loss_low <= self.loss_high:
            raise ValueError(
                f"{flag('loss_low')} must be <= {flag('loss_high')}, got "
                f"{self.loss_low} > {self.loss_high}"
            )

    def make(self, seed: int) -> Any:
        """Build the env (seeded with ``seed``)."""
        return RiskChoiceEnv(seed=int(seed), **dataclasses.asdict(self))

    def validate(self) -> None:
        """Raise ValueError naming the bad value (every field against its domain)."""
        check_tree(self, "--env.")


#: the tiny env's stand-ins for the perturbation scenarios: (name, field, factor)
TINY_WORLDS: tuple[tuple[str, str, float], ...] = (
    ("weak actuator", "step_size", 0.5),
    ("strong actuator", "step_size", 1.5),
    ("small arena", "arena", 0.75),
)
TINY_WORLD_NAMES: tuple[str, ...] = tuple(w[0] for w in TINY_WORLDS)
#: the tiny env's stand-in for the training perturbations: a weaker actuator, milder than
#: the 'weak actuator' evaluation world (x 0.5)
TINY_TRAINING_STEP = 0.8


def tiny_world(cfg: TinyEnvConfig, name: str) -> TinyEnvConfig:
    """Evaluation world ``name`` of :data:`TINY_WORLDS`: ``cfg`` with that field scaled."""
    fld, factor = {w[0]: w[1:] for w in TINY_WORLDS}[name]
    return replace(cfg, **{fld: getattr(cfg, fld) * factor})


def tiny_train_dist(cfg: TinyEnvConfig, dist: str) -> TinyEnvConfig:
    """Training distribution ``dist``: 'perturbed' scales the step size by
    :data:`TINY_TRAINING_STEP`; 'nominal' is ``cfg``."""
    if dist == "nominal":
        return cfg
    if dist != "perturbed":
        raise ValueError(f"unknown training distribution {dist!r}; valid: nominal, perturbed")
    return replace(cfg, step_size=cfg.step_size * TINY_TRAINING_STEP)
