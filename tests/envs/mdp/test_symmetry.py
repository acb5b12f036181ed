"""The left-right mirror of the Go2 task, checked where it matters: in MuJoCo, a world set to
the mirror image of another and driven by the mirrored actions under the mirrored command
must observe the mirror of what the first observes, and earn the same rewards."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch

from riskloco.envs.config import ObservationNoiseConfig, VelocityEnvConfig
from riskloco.envs.mdp import observations as O
from riskloco.envs.mdp.symmetry import (
    TERM_MIRRORS,
    Mirror,
    action_mirror,
    joint_mirror,
    observation_mirror,
)
from riskloco.envs.velocity import VelocityEnv
from riskloco.robots.go2 import JOINT_NAMES


def test_mirrors_are_involutions_and_every_term_has_a_kind():
    mo, ma = observation_mirror(), action_mirror()
    x = torch.randn(5, O.OBS_DIM)
    a = torch.randn(5, 12)
    assert torch.equal(mo(mo(x)), x) and torch.equal(ma(ma(a)), a)
    assert not torch.equal(mo(x), x)
    assert set(TERM_MIRRORS) == {name for name, *_ in O.OBSERVATION_TERMS}


def test_joint_mirror_swaps_the_legs_and_flips_the_hips():
    perm, sign = joint_mirror(JOINT_NAMES)
    for i, name in enumerate(JOINT_NAMES):
        twin = JOINT_NAMES[perm[i]]
        assert twin[0] == name[0] and {twin[1], name[1]} == {"L", "R"}
        assert twin[2:] == name[2:]
        assert sign[i] == (-1.0 if name.endswith("_hip") else 1.0)
    with pytest.raises(ValueError, match="no mirror twin"):
        joint_mirror(["FL_hip", "FR_hip", "RL_hip"])
    with pytest.raises(ValueError, match="<leg>_<part>"):
        joint_mirror(["hip"])


def test_a_term_without_a_mirror_kind_is_an_error(monkeypatch):
    monkeypatch.setattr(O, "OBSERVATION_TERMS", (*O.OBSERVATION_TERMS, ("new", None, 3, None)))
    with pytest.raises(KeyError, match="'new' has no mirror kind"):
        observation_mirror()


def test_mirror_checks_its_input():
    with pytest.raises(ValueError, match="permutation"):
        Mirror(torch.tensor([0, 0]), torch.ones(2))
    with pytest.raises(ValueError, match="involution"):
        Mirror(torch.tensor([1, 2, 0]), torch.ones(3))
    with pytest.raises(ValueError, match="involution"):
        Mirror(torch.tensor([1, 0]), torch.tensor([1.0, -1.0]))
    with pytest.raises(ValueError, match="last axis of 3"):
        action_mirror()(torch.zeros(2, 3))
    ext = action_mirror().extended(2)
    a = torch.randn(3, 14)
    assert torch.equal(ext(a)[:, 12:], a[:, 12:])


def _mirror_state(qpos: np.ndarray, qvel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The MuJoCo state reflected in the world's xz-plane (y -> -y)."""
    perm, sign = joint_mirror(JOINT_NAMES)
    p, v = np.asarray(perm), np.asarray(sign)
    q = qpos.copy()
    q[1] = -qpos[1]
    q[3:7] = qpos[3:7] * np.array([1.0, -1.0, 1.0, -1.0])  # quaternion (w, x, y, z)
    q[7:19] = qpos[7:19][p] * v
    w = qvel.copy()
    w[0:3] = qvel[0:3] * np.array([1.0, -1.0, 1.0])  # linear velocity: a vector
    w[3:6] = qvel[3:6] * np.array([-1.0, 1.0, -1.0])  # angular velocity: axial
    w[6:18] = qvel[6:18][p] * v
    return q, w


def test_mirrored_world_observes_the_mirror_and_earns_the_same_rewards_in_mujoco():
    cfg = VelocityEnvConfig(num_envs=2, seed=3, noise=ObservationNoiseConfig(enabled=False))
    cfg = replace(cfg, randomization=replace(cfg.randomization, kp_range=(25.0, 25.0),
                                             kd_range=(0.5, 0.5)))  # fmt: skip
    env = VelocityEnv(cfg)
    env.reset()
    q, w = _mirror_state(env.sim.qpos[0], env.sim.qvel[0])
    env.sim.reset_worlds([1], q[None], w[None])
    env.prev_joint_vel[1] = torch.as_tensor(w[6:], dtype=torch.float32)
    env.frame = env.sim.frame()
    mo, ma = observation_mirror(), action_mirror()
    c = torch.tensor([0.6, 0.3, -0.5])
    env.set_commands(torch.stack([c, c * torch.tensor([1.0, -1.0, -1.0])]))
    obs, _ = env._observations()
    assert torch.allclose(obs[1], mo(obs[0]), atol=1e-5)
    gen = torch.Generator().manual_seed(0)
    actions = [0.5 * torch.randn(12, generator=gen) for _ in range(10)]
    worst_obs = worst_rew = 0.0
    for a in actions:  # 0.2 s, contacts included (later, chaos amplifies solver round-off)
        obs, _c, rew, term, trunc, _info = env.step(torch.stack([a, ma(a)]))
        assert not bool((term | trunc).any())
        worst_obs = max(worst_obs, float((obs[1] - mo(obs[0])).abs().max()))
        worst_rew = max(worst_rew, float((rew[1] - rew[0]).abs()))
    assert worst_obs < 1e-2 and worst_rew < 1e-4
    # the check can fail: the same actions unmirrored give another trajectory
    for a in actions[:3]:
        obs, *_ = env.step(torch.stack([a, a]))
    assert float((obs[1] - mo(obs[0])).abs().max()) > 0.1
