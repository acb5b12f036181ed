"""The Go2 task's left-right mirror: what the observation and the action become when the
world and the robot are reflected in the robot's sagittal plane (body y -> -y).

The Go2 and the velocity task are symmetric under that reflection: the mirrored state of a
trajectory is itself a trajectory of the task, under the mirrored commands and actions, with
the same rewards. PPO can then learn from every sample twice (``ppo.symmetry = "augment"``,
:meth:`riskloco.rl.algorithms.base.PPO.mirrored_samples`), which rsl_rl and mjlab also offer.

A mirror is a signed permutation ``x -> x[..., perm] * sign`` of the last axis, an
involution (mirroring twice is the identity), built from the declared observation terms:
every term of :data:`~riskloco.envs.mdp.observations.OBSERVATION_TERMS` has a kind in
:data:`TERM_MIRRORS`:

* ``vector`` (linear velocity, projected gravity): ``(x, y, z) -> (x, -y, z)``;
* ``axial`` (angular velocity, a pseudovector): ``(x, y, z) -> (-x, y, -z)``;
* ``command`` ``(vx, vy, yaw rate) -> (vx, -vy, -yaw rate)``;
* ``joints`` (joint positions relative to the home pose, velocities, actions): each left
  leg trades places with its right twin (FL <-> FR, RL <-> RR) and the hip (ab/adduction,
  about the body x axis) changes sign, thigh and calf (about y) keep theirs. The home pose
  is symmetric (hip +0.1 left, -0.1 right), so relative positions mirror like absolute ones.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import torch
from torch import Tensor

__all__ = [
    "TERM_MIRRORS",
    "Mirror",
    "joint_mirror",
    "observation_mirror",
    "action_mirror",
    "task_mirrors",
]

#: the mirror kind of every observation term (a term without one is an error)
TERM_MIRRORS: dict[str, str] = {
    "base_lin_vel": "vector",
    "base_ang_vel": "axial",
    "projected_gravity": "vector",
    "velocity_command": "command",
    "joint_pos": "joints",
    "joint_vel": "joints",
    "last_action": "joints",
}

_SIGNS = {
    "vector": (1.0, -1.0, 1.0),
    "axial": (-1.0, 1.0, -1.0),
    "command": (1.0, -1.0, -1.0),
}


@dataclass(frozen=True)
class Mirror:
    """A signed permutation of the last axis: ``mirror(x)[..., i] = x[..., perm[i]] *
    sign[i]``. perm[D] (long), sign[D] (float, +-1)."""

    perm: Tensor
    sign: Tensor

    def __post_init__(self) -> None:
        d = self.perm.numel()
        if self.sign.shape != (d,) or sorted(self.perm.tolist()) != list(range(d)):
            raise ValueError(f"a mirror needs a permutation of 0..{d - 1} and {d} signs")
        twice_perm = self.perm[self.perm]
        twice_sign = self.sign * self.sign[self.perm]
        if not (torch.equal(twice_perm, torch.arange(d)) and bool((twice_sign == 1).all())):
            raise ValueError("a mirror must be an involution: mirroring twice is the identity")

    @property
    def dim(self) -> int:
        return int(self.perm.numel())

    def __call__(self, x: Tensor) -> Tensor:
        """x[..., D] -> its mirror [..., D]."""
        if x.shape[-1] != self.dim:
            raise ValueError(f"mirror of {self.dim} dims applied to a last axis of {x.shape[-1]}")
        return x[..., self.perm] * self.sign.to(x.dtype)

    def extended(self, extra: int) -> Mirror:
        """This mirror followed by ``extra`` dims that keep their place and sign (an
        algorithm's own observation dims, e.g. capped PPO's remaining budget)."""
        if extra == 0:
            return self
        d = self.dim
        return Mirror(
            torch.cat([self.perm, torch.arange(d, d + extra)]),
            torch.cat([self.sign, torch.ones(extra)]),
        )


def joint_mirror(joint_names: Sequence[str]) -> tuple[list[int], list[float]]:
    """(perm, sign) over joints named ``<leg>_<part>`` with legs like ``FL``/``FR``: each
    joint takes its twin's value (L <-> R in the leg name), hips change sign.

    Raises:
        ValueError: a joint without a twin, or a name not of that form."""
    index = {n: i for i, n in enumerate(joint_names)}
    perm, sign = [], []
    for name in joint_names:
        leg, _, part = name.partition("_")
        if len(leg) != 2 or leg[1] not in "LR" or not part:
            raise ValueError(f"joint {name!r}: expected <leg>_<part> with a leg like FL or RR")
        twin = f"{leg[0]}{'R' if leg[1] == 'L' else 'L'}_{part}"
        if twin not in index:
            raise ValueError(f"joint {name!r} has no mirror twin {twin!r}")
        perm.append(index[twin])
        sign.append(-1.0 if part == "hip" else 1.0)
    return perm, sign


def observation_mirror(joint_names: Sequence[str] | None = None) -> Mirror:
    """The mirror of the 48-dim actor (and critic) observation, term by term (``joint_names``:
    the robot's joint order, default the Go2's)."""
    from riskloco.envs.mdp.observations import OBSERVATION_TERMS
    from riskloco.robots.go2 import JOINT_NAMES

    jperm, jsign = joint_mirror(JOINT_NAMES if joint_names is None else joint_names)
    perm: list[int] = []
    sign: list[float] = []
    start = 0
    for name, _func, size, _noise in OBSERVATION_TERMS:
        kind = TERM_MIRRORS.get(name)
        if kind is None:
            raise KeyError(f"observation term {name!r} has no mirror kind in TERM_MIRRORS")
        if kind == "joints":
            if size != len(jperm):
                raise ValueError(f"term {name!r}: {size} dims, {len(jperm)} joints")
            perm += [start + p for p in jperm]
            sign += jsign
        else:
            if size != 3:
                raise ValueError(f"term {name!r} of kind {kind!r} needs 3 dims, has {size}")
            perm += [start, start + 1, start + 2]
            sign += list(_SIGNS[kind])
        start += size
    return Mirror(torch.tensor(perm), torch.tensor(sign))


def action_mirror(joint_names: Sequence[str] | None = None) -> Mirror:
    """The mirror of the 12 joint-position actions (the joints' order; default the Go2's)."""
    from riskloco.robots.go2 import JOINT_NAMES

    perm, sign = joint_mirror(JOINT_NAMES if joint_names is None else joint_names)
    return Mirror(torch.tensor(perm), torch.tensor(sign))


def task_mirrors(joint_names: Sequence[str] | None = None) -> tuple[Mirror, Mirror, Mirror]:
    """(observation, critic observation, action) mirrors of the velocity task of the robot
    with ``joint_names`` (default the Go2)."""
    obs = observation_mirror(joint_names)
    return obs, obs, action_mirror(joint_names)
