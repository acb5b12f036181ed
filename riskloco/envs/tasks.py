"""The task registry: the unit a user names (``riskloco train TASK``, ``riskloco tasks``).

A task is registered once, with :func:`register_task`: its id, its env config (a typed
dataclass; its defaults are the task's), how the env is built, its robot, its evaluation
worlds and its training distributions (the shape of mjlab's ``register_mjlab_task``).
Commands and studies look tasks up here and hold no task facts of their own: the tyro union
of ``riskloco train``'s env subcommands, the config a checkpoint's ``env.id`` is read back
into, the gymnasium registration, the worlds a policy is evaluated in and the training
distributions of the risk study all come from this table.

Adding a task is one :func:`register_task` call below (a robot also needs its folder in
:mod:`riskloco.robots`). Classes and functions are named as ``"module:attribute"`` and
imported when first used, so importing this module (which ``import riskloco`` does, to
register the gymnasium ids) imports neither MuJoCo nor torch.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from functools import cache
from typing import Any

from riskloco.domains import check_count

__all__ = [
    "GO2_ENV_ID",
    "GO1_ENV_ID",
    "TINY_ENV_ID",
    "RISK_CHOICE_ENV_ID",
    "Task",
    "register_task",
    "get_task",
    "task_ids",
    "tasks",
    "task_of",
    "policy_task",
    "policy_env_id",
    "policy_env_config",
    "make_env",
    "train_dist_names",
]

GO2_ENV_ID = "riskloco/Go2Velocity-v0"
GO1_ENV_ID = "riskloco/Go1Velocity-v0"
TINY_ENV_ID = "riskloco/Tiny-v0"
RISK_CHOICE_ENV_ID = "riskloco/RiskChoice-v0"


@cache
def _resolve(ref: str) -> Any:
    """``"package.module:attribute"`` -> the attribute (imported on first use)."""
    mod, _, attr = ref.partition(":")
    return getattr(importlib.import_module(mod), attr)


@dataclass(frozen=True)
class Task:
    """One registered task (see the module docstring). References are ``"module:attr"``.

    id: the task id (``riskloco/Go2Velocity-v0``).
    name: its ``riskloco train`` subcommand (``env:go2``).
    env_cfg: its env config class; ``env_cfg()`` is the task's default env. None for a
      robot's velocity task: :func:`riskloco.envs.config.robot_env_config` derives the class
      from the robot's spec (its motor model and contact figures as the defaults).
    build: ``build(num_envs=, seed=, **kwargs) -> batched env`` (:func:`make_env`); None
      for a robot's velocity task: :func:`riskloco.envs.velocity.make_robot_env`.
    robot: the robot's name in :mod:`riskloco.robots` (None: no robot, a synthetic env).
    eval_worlds: the perturbed evaluation worlds: a tuple of world names.
    world: ``world(env_cfg, name) -> env_cfg`` of that evaluation world.
    train_dists: the training distributions' names (the first is the nominal one).
    train_dist: ``train_dist(env_cfg, name) -> env_cfg`` of that distribution.
    gym_entry: gymnasium's ``vector_entry_point`` (None: not registered in gymnasium).
    doc: one line for ``riskloco tasks``.
    """

    id: str
    name: str
    env_cfg: str | None
    build: str | Callable[..., Any] | None
    robot: str | None = None
    eval_worlds: str | tuple[str, ...] = ()
    world: str | None = None
    train_dists: tuple[str, ...] = ("nominal",)
    train_dist: str | None = None
    gym_entry: str | None = None
    doc: str = ""

    @property
    def config_class(self) -> type | None:
        """The env config class (imported on first use); None for a constructor-only env
        (:func:`riskloco.envs.register_batched`), which ``riskloco train`` cannot name."""
        if self.env_cfg is None and self.robot is None:
            return None
        if self.env_cfg is None:
            return _resolve("riskloco.envs.config:robot_env_config")(self.id, self.robot)
        return _resolve(self.env_cfg)

    def config(self, **fields: Any) -> Any:
        """The task's env config with ``fields`` set (unknown names are a ValueError naming
        the allowed ones; ``seed`` is the run's, set by TrainConfig)."""
        import dataclasses

        cls = self.config_class
        if cls is None:
            raise ValueError(f"{self.id} has no env config (a constructor-only env)")
        names = {f.name for f in dataclasses.fields(cls)} - {"seed"}
        bad = sorted(set(fields) - names)
        if bad:
            raise ValueError(
                f"{self.id}: unknown env setting(s) {', '.join(bad)}; allowed: "
                f"{', '.join(sorted(names))}"
            )
        return cls(**fields)

    def make(self, num_envs: int, seed: int = 0, **kwargs: Any) -> Any:
        """Build the env: ``num_envs`` worlds seeded with ``seed``."""
        if self.build is None:
            build = _resolve("riskloco.envs.velocity:make_robot_env")
            return build(num_envs, seed, cls=self.config_class, **kwargs)
        build = _resolve(self.build) if isinstance(self.build, str) else self.build
        return build(num_envs=num_envs, seed=seed, **kwargs)

    def world_names(self) -> tuple[str, ...]:
        """The names of the perturbed evaluation worlds, in order."""
        worlds = self.eval_worlds
        return tuple(_resolve(worlds) if isinstance(worlds, str) else worlds)

    def world_config(self, env_cfg: Any, name: str) -> Any:
        """``env_cfg`` turned into evaluation world ``name`` (ValueError for another name)."""
        if name not in self.world_names():
            raise ValueError(
                f"{self.id} has no evaluation world {name!r}; its worlds: "
                f"{', '.join(self.world_names()) or 'none'}"
            )
        return _resolve(self.world)(env_cfg, name)

    def train_config(self, env_cfg: Any, dist: str) -> Any:
        """``env_cfg`` under training distribution ``dist``: the first (nominal) is
        ``env_cfg`` itself. ValueError for a distribution the task does not have."""
        if dist not in self.train_dists:
            raise ValueError(
                f"no training distribution {dist!r} for {self.id}; its distributions: "
                f"{', '.join(self.train_dists)}"
            )
        if dist == self.train_dists[0]:
            return env_cfg
        return _resolve(self.train_dist)(env_cfg, dist)


_TASKS: dict[str, Task] = {}


def register_task(
    id: str,  # noqa: A002 - mjlab's name for it
    env_cfg: str | None,
    build: str | Callable[..., Any] | None,
    robot: str | None = None,
    eval_worlds: str | tuple[str, ...] = (),
    train_dists: tuple[str, ...] = ("nominal",),
    *,
    name: str,
    world: str | None = None,
    train_dist: str | None = None,
    gym_entry: str | None = None,
    doc: str = "",
) -> Task:
    """Register a task (see :class:`Task` for the fields); an id or subcommand name taken
    by another task is a ValueError. Returns the task."""
    if build is None and robot is None:
        raise ValueError(f"task {id!r}: a builder, or a robot to derive it from")
    if len(eval_worlds) and world is None:
        raise ValueError(f"task {id!r}: eval_worlds need a world function")
    if len(train_dists) > 1 and train_dist is None:
        raise ValueError(f"task {id!r}: training distributions need a train_dist function")
    task = Task(
        id=id,
        name=name,
        env_cfg=env_cfg,
        build=build,
        robot=robot,
        eval_worlds=eval_worlds,
        world=world,
        train_dists=tuple(train_dists),
        train_dist=train_dist,
        gym_entry=gym_entry,
        doc=doc,
    )
    if _TASKS.get(id) == task:
        return _TASKS[id]  # the same registration again (a module imported twice)
    for t in _TASKS.values():
        if t.id == id or t.name == name:
            raise ValueError(f"task {id!r} (env:{name}) clashes with {t.id!r} (env:{t.name})")
    _TASKS[id] = task
    return task


def tasks() -> tuple[Task, ...]:
    """Every registered task, in registration order."""
    return tuple(_TASKS.values())


def task_ids() -> tuple[str, ...]:
    return tuple(_TASKS)


def get_task(task_id: str) -> Task:
    """The task registered as ``task_id``; a KeyError naming the registered ones otherwise."""
    if task_id not in _TASKS:
        raise KeyError(f"no task {task_id!r}; registered: {', '.join(_TASKS)}")
    return _TASKS[task_id]


def task_of(env_cfg: Any) -> Task | None:
    """The task whose env config ``env_cfg`` is (by its ``id``); None for another config
    (a gymnasium env's)."""
    return _TASKS.get(getattr(env_cfg, "id", None) or "")


def policy_task(policy: Any) -> Task | None:
    """The task a loaded policy (or checkpoint env spec) was trained on, from its
    ``env_spec["env_id"]``; None when it names none or an unregistered env."""
    spec = policy if isinstance(policy, Mapping) else getattr(policy, "env_spec", None)
    env_id = spec.get("env_id") if isinstance(spec, Mapping) else None
    return _TASKS.get(env_id) if isinstance(env_id, str) else None


def policy_env_id(policy: Any) -> str:
    """The robot task a policy is evaluated on: the one it was trained on when that is a
    robot's velocity task (``riskloco/Go1Velocity-v0``), else the Go2's (and a policy of
    another env then fails :func:`riskloco.rl.checkpoint.check_policy_fits` naming both)."""
    task = policy_task(policy)
    return task.id if task is not None and task.robot is not None else GO2_ENV_ID


def policy_env_config(policy: Any) -> Any:
    """The default env config of the robot task :func:`policy_env_id` names (the nominal
    world the evaluation worlds, the scenes and a clip derive from)."""
    return get_task(policy_env_id(policy)).config_class()


def train_dist_names() -> tuple[str, ...]:
    """Every training distribution some task has, in first-seen order."""
    return tuple(dict.fromkeys(d for t in _TASKS.values() for d in t.train_dists))


def make_env(env_id: str = GO2_ENV_ID, num_envs: int = 1, seed: int = 0, **kwargs: Any) -> Any:
    """Make a batched env (see docs/CONTRACTS.md) by id: a registered task, or any
    gymnasium id with Box spaces (wrapped as a vector env)."""
    check_count("num_envs", num_envs)
    if env_id in _TASKS:
        return _TASKS[env_id].make(num_envs=num_envs, seed=seed, **kwargs)
    if env_id.startswith("riskloco/"):
        raise ValueError(f"unknown riskloco env {env_id!r}; known: {', '.join(sorted(_TASKS))}")
    from riskloco.envs.gym_compat import make_gym_batched

    return make_gym_batched(env_id, num_envs=num_envs, seed=seed, **kwargs)


# -- the tasks ------------------------------------------------------------------------------
# (the envs' modules do not import this one: no import cycle; each reference is imported
# when first used)

_VELOCITY = {
    "eval_worlds": "riskloco.envs.scenarios:PAPER_SCENARIOS",
    "world": "riskloco.envs.scenarios:world_config",
    "train_dists": ("nominal", "perturbed", "robust"),
    "train_dist": "riskloco.envs.scenarios:train_config",
    "gym_entry": "riskloco.envs.gym_vec:VelocityVectorEnv",
}

register_task(
    GO2_ENV_ID,
    env_cfg="riskloco.envs.config:Go2EnvConfig",
    build=None,
    robot="go2",
    name="go2",
    doc="the Unitree Go2 tracking velocity commands on MuJoCo (the paper's task)",
    **_VELOCITY,
)
register_task(
    GO1_ENV_ID,
    env_cfg=None,
    build=None,
    robot="go1",
    name="go1",
    doc="the Unitree Go1 on the same velocity-tracking MDP (a second robot)",
    **_VELOCITY,
)
register_task(
    TINY_ENV_ID,
    env_cfg="riskloco.envs.tiny:TinyEnvConfig",
    build="riskloco.envs.tiny:TinyReachEnv",
    name="tiny",
    eval_worlds="riskloco.envs.tiny:TINY_WORLD_NAMES",
    world="riskloco.envs.tiny:tiny_world",
    train_dists=("nominal", "perturbed"),
    train_dist="riskloco.envs.tiny:tiny_train_dist",
    doc="a 2-D point mass steered to a goal; learns in seconds (tests, smoke runs)",
)
register_task(
    RISK_CHOICE_ENV_ID,
    env_cfg="riskloco.envs.tiny:RiskChoiceEnvConfig",
    build="riskloco.envs.tiny:RiskChoiceEnv",
    name="risk-choice",
    doc="a few-step safe-versus-risky choice: only a risk-neutral learner takes the risk",
)
