"""Environments: the velocity-tracking MDP of the robots, its scenarios, small synthetic envs,
and the task registry (:mod:`riskloco.envs.tasks`) that names them all.

``make_env(id, num_envs, seed, **kwargs)`` builds any batched env the trainer can drive:
a registered task id (``riskloco tasks`` lists them), or any gymnasium id with Box spaces
(wrapped as a vector env).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from riskloco.envs.tasks import (
    GO1_ENV_ID,
    GO2_ENV_ID,
    get_task,
    make_env,
    register_task,
    task_ids,
    tasks,
)

__all__ = [
    "GO1_ENV_ID",
    "GO2_ENV_ID",
    "get_task",
    "make_env",
    "register_task",
    "task_ids",
    "tasks",
    "register_batched",
    "batched_ids",
    "is_registered",
    "registered_ids",
    "make_batched",
    "register_gymnasium",
]


def register_batched(env_id: str, ctor: Callable[..., Any]) -> None:
    """Register a batched-env constructor ``ctor(num_envs=..., seed=..., **kwargs)`` as a
    task with no env config (``make_env`` builds it; ``riskloco train`` cannot name it)."""
    register_task(env_id, env_cfg=None, build=ctor, name=env_id)


def batched_ids() -> list[str]:
    return sorted(task_ids())


def is_registered(env_id: str) -> bool:
    """Whether ``env_id`` is a registered task."""
    return env_id in task_ids()


def registered_ids() -> list[str]:
    return batched_ids()


def make_batched(env_id: str, num_envs: int, seed: int = 0, **kwargs: Any) -> Any:
    """Build a registered batched env (:func:`make_env` restricted to the registry: an
    unknown id is a KeyError, never a gymnasium lookup)."""
    if not is_registered(env_id):
        raise KeyError(f"no batched env {env_id!r}; registered: {registered_ids()}")
    return make_env(env_id, num_envs=num_envs, seed=seed, **kwargs)


def register_gymnasium() -> None:
    """Register every task that has a gymnasium vector entry point (the robots' velocity
    tasks: ``gymnasium.make_vec("riskloco/Go2Velocity-v0", num_envs=N)``)."""
    import gymnasium

    for t in tasks():
        if t.gym_entry is None or t.id in gymnasium.registry:
            continue
        gymnasium.register(
            id=t.id, vector_entry_point=t.gym_entry, max_episode_steps=None, kwargs={"task": t.id}
        )
