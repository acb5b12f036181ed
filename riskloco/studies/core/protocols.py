"""Evaluation protocols (``--protocol``) and the evaluation env of a scenario.

Protocols (``--protocol``):

``paper``  the paper's: 1000 parallel worlds, 6000 control steps, state reset and
           re-randomised every 100 steps (episodes of 100 steps, about 60,000 per run)
``local``  128 worlds, 1000 steps, 100-step episodes (about 1,280 episodes): fits 2 cores
``smoke``  32 worlds, 200 steps, 100-step episodes: seconds, for tests and CI
``demo``   64 worlds, 300 steps, 100-step episodes: what ``make demo`` runs
``long``   256 worlds, one episode each of up to 1000 steps (20 s): the robot spawns once
           and walks, as on a robot; the episode ends at a fall or at 20 s

Actions are deterministic (the policy mean). Commands span the full training range (no
curriculum), resampled every 10 s. In the 100-step protocols a world that falls is reset at
once and starts a new episode, so a fall costs the rest of that episode's return, and half
of what they measure is the first second after a spawn; ``long`` keeps only each world's
first episode, so a fall costs the rest of the 20 s and the spawn is 5% of it. Every policy meets the same worlds: the eval env is
rebuilt from the same seed for each (common random numbers).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Annotated, Any

from riskloco.domains import Checked, Int, Text
from riskloco.envs.config import VelocityEnvConfig, evaluation_config

__all__ = ["EPISODE_COLUMNS", "EvalProtocol", "PROTOCOLS", "get_protocol", "eval_env_config"]


#: columns of the episode table returned by :func:`riskloco.studies.core.evaluate.evaluate`
EPISODE_COLUMNS = (
    "policy",
    "algo",
    "alpha",
    "seed",
    "scenario",
    "world",
    "return",
    "length",
    "terminated",
    "checkpoint",
)


_STEPS = Int(1, 10**9)


@dataclass(frozen=True)
class EvalProtocol(Checked):
    """``num_envs`` worlds run ``num_steps`` control steps; episodes time out after
    ``episode_steps`` steps. ``first_only``: only each world's first episode counts (one
    spawn per world; the episodes begun after a fall are dropped). A checked config: every
    field declares its domain, the rule between two of them is :meth:`cross_checks`."""

    name: Annotated[str, Text()]
    num_envs: Annotated[int, Int(1, 1 << 16)]
    num_steps: Annotated[int, _STEPS]
    episode_steps: Annotated[int, _STEPS]
    first_only: bool = False

    def cross_checks(self, flag: Any) -> None:
        """No protocol whose episodes never end (``flag(name)`` names a field)."""
        if self.episode_steps > self.num_steps:
            raise ValueError(
                f"{flag('episode_steps')} ({self.episode_steps}) must be <= "
                f"{flag('num_steps')} ({self.num_steps}), or no episode would end"
            )

    def describe(self) -> str:
        if self.first_only:
            return (
                f"protocol '{self.name}': {self.num_envs} worlds, one episode each of up to "
                f"{self.episode_steps} control steps (ends at a fall), deterministic actions"
            )
        return (
            f"protocol '{self.name}': {self.num_envs} worlds x {self.num_steps} control steps, "
            f"reset every {self.episode_steps} steps, deterministic actions"
        )

    def per_part(self, num_envs: int) -> EvalProtocol:
        """The same protocol on ``num_envs`` worlds (a part of a study's conditions)."""
        return replace(self, num_envs=int(num_envs))


PROTOCOLS: dict[str, EvalProtocol] = {
    "paper": EvalProtocol("paper", 1000, 6000, 100),
    "local": EvalProtocol("local", 128, 1000, 100),
    "smoke": EvalProtocol("smoke", 32, 200, 100),
    "demo": EvalProtocol("demo", 64, 300, 100),
    "long": EvalProtocol("long", 256, 1000, 1000, first_only=True),
}


def get_protocol(name: str | EvalProtocol) -> EvalProtocol:
    if isinstance(name, EvalProtocol):
        return name
    if name not in PROTOCOLS:
        raise ValueError(f"unknown protocol {name!r}; valid: {', '.join(PROTOCOLS)}")
    return PROTOCOLS[name]


def eval_env_config(
    scenario: str,
    protocol: str | EvalProtocol,
    variant: str = "fast",
    seed: int = 0,
    base: VelocityEnvConfig | None = None,
) -> VelocityEnvConfig:
    """The evaluation env: the training MDP at full command range, episodes of
    ``protocol.episode_steps`` steps, in ``scenario`` (checked by the config's domain)."""
    protocol = get_protocol(protocol)
    cfg = base or VelocityEnvConfig()
    return evaluation_config(
        protocol.num_envs,
        seed=seed,
        variant=variant,
        scenario=scenario,
        episode_length_s=protocol.episode_steps * cfg.control_dt,
        base=cfg,
    )
