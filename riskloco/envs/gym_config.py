"""The config of ``riskloco train env:gym``: any gymnasium env with Box spaces (not a
registered task; :func:`riskloco.envs.gym_compat.make_gym_batched` wraps it)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated, Any

from riskloco.domains import Checked, Int, Text, check_tree
from riskloco.envs.gym_compat import make_gym_batched
from riskloco.envs.tasks import tasks

__all__ = ["GymEnvConfig"]


@dataclass(frozen=True)
class GymEnvConfig(Checked):
    """Any gymnasium env with Box observation and action spaces (gymnasium.make_vec, sync,
    wrapped by riskloco.envs.gym_compat), e.g. Pendulum-v1."""

    id: Annotated[str, Text()] = "Pendulum-v1"
    """a gymnasium id with Box spaces."""
    num_envs: Annotated[int, Int(1, 4096)] = 16
    """parallel copies (synchronous vector env)."""

    def make(self, seed: int) -> Any:
        """Build the env (seeded with ``seed``)."""
        return make_gym_batched(self.id, num_envs=self.num_envs, seed=int(seed))

    def validate(self) -> None:
        """Raise ValueError naming the bad value (the id must be registered in gymnasium)."""
        import difflib

        import gymnasium

        check_tree(self, "--env.")
        if self.id.startswith("riskloco/"):
            names = [f"env:{t.name}" for t in tasks() if t.config_class is not None]
            raise ValueError(
                f"--env.id {self.id!r} is a riskloco env: choose it with its subcommand "
                f"({', '.join([*names, 'env:gym'])})"
            )
        if self.id not in gymnasium.registry:
            close = difflib.get_close_matches(self.id, list(gymnasium.registry), n=3)
            hint = f"; did you mean {', '.join(close)}?" if close else ""
            raise ValueError(
                f"--env.id {self.id!r} is not a registered gymnasium env{hint} "
                "(any gymnasium id with Box observation and action spaces works, e.g. Pendulum-v1)"
            )

    def check_spaces(self) -> None:
        """Build one copy of the env and raise ValueError unless its observation and action
        spaces are Box (what riskloco's policies drive); call before training."""
        import gymnasium

        self.validate()
        try:
            env = gymnasium.make(self.id)
        except Exception as e:  # noqa: BLE001 - any failure to build is the id's problem here
            raise ValueError(f"--env.id {self.id!r}: gymnasium cannot build it ({e})") from None
        try:
            obs, act = env.observation_space, env.action_space
        finally:
            env.close()
        if not isinstance(obs, gymnasium.spaces.Box) or not isinstance(act, gymnasium.spaces.Box):
            raise ValueError(
                f"--env.id {self.id!r} has {type(obs).__name__} observations and "
                f"{type(act).__name__} actions; riskloco trains on Box observation and action "
                "spaces only (e.g. Pendulum-v1, MountainCarContinuous-v0)"
            )
