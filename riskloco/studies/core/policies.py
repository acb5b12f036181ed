"""Policies of an evaluation: checkpoints loaded and checked before any simulation, the
robot task each is evaluated on, and who each is (:class:`PolicyId`: its algorithm, alpha,
seed, file and the label tables show)."""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from typing import Any

from riskloco.envs.config import VelocityEnvConfig, evaluation_config
from riskloco.envs.tasks import policy_env_config, policy_env_id
from riskloco.rl.checkpoint import check_policy_fits

__all__ = [
    "load_policy_item",
    "load_policies",
    "policy_env_id",
    "policy_env_config",
    "checked_family",
    "go2_sizes",
    "PolicyId",
    "file_digest",
    "policy_id",
    "policy_alpha",
    "policy_seed",
    "policy_label",
]


def load_policy_item(item) -> tuple[Any, str]:
    """A checkpoint path -> ``(policy, path)``; an already-built policy passes through (its
    ``name`` stands in for the path).

    Raises:
        ValueError: the file is missing, a folder, or not a loadable riskloco checkpoint
            (the message names the file).
        TypeError: ``item`` is neither a path nor a callable.
    """
    if isinstance(item, str | os.PathLike):
        from pathlib import Path

        from riskloco.rl.checkpoint import load_policy, split_alpha_spec

        text, alpha = split_alpha_spec(item)
        path = Path(text)
        if path.is_dir():
            raise ValueError(
                f"checkpoint {item} is a folder; give a .pt file (e.g. {path}/checkpoints/last.pt)"
            )
        if not path.is_file():
            raise ValueError(f"checkpoint not found: {item}")
        try:
            return load_policy(path, alpha), str(item)
        except ValueError:  # CheckpointError: names the file and the reason already
            raise
        except Exception as e:  # noqa: BLE001  (torch/pickle raise many kinds)
            raise ValueError(f"cannot load checkpoint {item}: {type(e).__name__}: {e}") from e
    if not callable(item):
        raise TypeError(
            f"expected a checkpoint path or a policy callable, got {type(item).__name__}"
        )
    return item, str(getattr(item, "name", "") or type(item).__name__)


def load_policies(items: Sequence[Any], *, check_go2: bool = True) -> list[tuple[Any, str]]:
    """Load every checkpoint (and check it fits its robot's velocity task: the Go2's unless
    it was trained on another robot's, riskloco.envs.tasks) before any simulation, so a bad
    file later in the list fails before minutes of work on the earlier ones.

    Returns ``[(policy, source)]`` in order. Raises ``ValueError`` naming the first bad one.
    """
    if not items:
        raise ValueError(
            "no checkpoint given; pass one or more .pt files written by `riskloco train`"
        )
    from riskloco.rl.checkpoint import expand_alpha_specs

    items = expand_alpha_specs(list(items))
    _refuse_same_files(items)
    loaded = [load_policy_item(it) for it in items]
    if check_go2 and any(isinstance(getattr(p, "env_spec", None), dict) for p, _ in loaded):
        for pol, src in loaded:
            env_id = policy_env_id(pol)
            check_policy_fits(pol, src, env_id, *task_sizes(env_id))
    return loaded


def shared_env_config(policies: Sequence[Any]) -> VelocityEnvConfig:
    """The robot task every one of ``policies`` runs on (:func:`policy_env_config`), for the
    commands that put several policies in one env (the bandit's arms); policies of different
    robots there are refused, naming them."""
    ids = [policy_env_id(p) for p in policies]
    if len(set(ids)) > 1:
        mixed = ", ".join(
            f"{policy_label(p)} seed {policy_seed(p)}: {i}" for p, i in zip(policies, ids)
        )
        raise ValueError(
            f"these policies run on different robot tasks ({mixed}); give policies of one task"
        )
    return policy_env_config(policies[0] if policies else None)  # None: the Go2's


def _refuse_same_files(items: Sequence[Any]) -> None:
    """The same checkpoint given twice (the same path, a link to it or a byte-identical copy:
    compared by content; an alpha-conditioned one at the same alpha) would count its
    episodes twice: refused, naming both. One conditioned checkpoint at several alphas is
    several policies."""
    import hashlib

    from riskloco.rl.checkpoint import split_alpha_spec

    seen: dict[tuple[str, float | None], str] = {}
    for it in items:
        if not isinstance(it, str | os.PathLike):
            continue
        try:
            path, alpha = split_alpha_spec(it)
            digest = (hashlib.sha256(Path(path).read_bytes()).hexdigest(), alpha)
        except (OSError, ValueError):
            continue  # named by the loader, with the reason
        if digest in seen:
            raise ValueError(
                f"checkpoint {it} is the same checkpoint as {seen[digest]} (the same content, "
                f"sha256 {digest[0][:12]}): its episodes would be counted twice; give each "
                "checkpoint once"
            )
        seen[digest] = str(it)


def checked_family(checkpoints: Sequence[str]) -> list[str]:
    """The given checkpoints, each loaded and checked against its robot task's env, or the shipped
    family when none is given."""
    from riskloco.policies import shipped_family

    if checkpoints:
        from riskloco.rl.checkpoint import expand_alpha_specs

        family = expand_alpha_specs(list(checkpoints))
        load_policies(family)
        return family
    return shipped_family()


@cache
def task_sizes(env_id: str) -> tuple[int, int]:
    """``(num_obs, num_actions)`` of a robot task's evaluation env (a one-world env is built
    once per task)."""
    from riskloco.envs.tasks import get_task
    from riskloco.envs.velocity import VelocityEnv

    env = VelocityEnv(evaluation_config(1, seed=0, base=get_task(env_id).config_class()))
    try:
        return int(env.num_obs), int(env.num_actions)
    finally:
        env.close()


def go2_sizes() -> tuple[int, int]:
    """``(num_obs, num_actions)`` of the Go2 evaluation env."""
    from riskloco.envs.tasks import GO2_ENV_ID

    return task_sizes(GO2_ENV_ID)


@dataclass(frozen=True)
class PolicyId:
    """Who a policy is: its algorithm, risk level (1.0 for a risk-neutral one), training seed,
    the checkpoint it was loaded from (the first 16 hex digits of the file's SHA-256; "" for
    a policy built in memory) and, for a policy that is no family member (a scripted one in
    a test, a hand-written controller), its ``name``. Two policies are the same member of a
    family when ``member`` is equal; the same training run when ``run`` is; the same file
    when ``checkpoint`` is. ``label`` is the name tables show."""

    algo: str
    alpha: float
    seed: int
    checkpoint: str = ""
    name: str = ""

    @property
    def member(self) -> tuple[str, float, str]:
        """The family member (seeds pooled): algorithm, alpha, name."""
        return (self.algo, self.alpha, self.name)

    @property
    def run(self) -> tuple[str, float, str, int]:
        """One training run of the member: its identity up to the file."""
        return (*self.member, self.seed)

    @property
    def label(self) -> str:
        """``'PPO'``, ``'alpha=0.25'`` (CVaR-PPO), ``'cppo alpha=0.25'`` (other risk-aware
        algorithms), the algorithm's name at alpha = 1, or the ``name`` of a policy that is
        no family member."""
        if self.name:
            return self.name
        if self.algo == "ppo":
            return "PPO"
        if self.alpha >= 1.0:
            return self.algo
        if self.algo == "cvar-ppo":
            return f"alpha={self.alpha:g}"
        return f"{self.algo} alpha={self.alpha:g}"


def file_digest(path: str | os.PathLike) -> str:
    """The first 16 hex digits of the file's SHA-256."""
    import hashlib

    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()[:16]


def policy_id(pol: Any, source: str | os.PathLike | None = None) -> PolicyId:
    """The policy's :class:`PolicyId`: its own ``policy_id`` attribute when it declares one,
    else read from its ``algo``, ``alpha`` and config seed; with ``source`` a file, its
    digest as ``checkpoint``."""
    own = getattr(pol, "policy_id", None)
    if isinstance(own, PolicyId):
        return own
    ck = file_digest(source) if source is not None and os.path.isfile(source) else ""
    return PolicyId(str(getattr(pol, "algo", "ppo")), policy_alpha(pol), policy_seed(pol), ck)


def policy_alpha(pol) -> float:
    own = getattr(pol, "policy_id", None)
    if isinstance(own, PolicyId):
        return own.alpha
    a = getattr(pol, "alpha", None)
    return float(a) if a is not None else 1.0


def policy_seed(pol) -> int:
    """The policy's training seed (from its config; 0 when unknown)."""
    own = getattr(pol, "policy_id", None)
    if isinstance(own, PolicyId):
        return own.seed
    cfg = getattr(pol, "config", None)
    if isinstance(cfg, dict):
        return int(cfg.get("seed", 0) or 0)
    return int(getattr(cfg, "seed", getattr(pol, "seed", 0)) or 0)


def policy_label(pol) -> str:
    """The name tables show for the policy: :attr:`PolicyId.label`."""
    return policy_id(pol).label
