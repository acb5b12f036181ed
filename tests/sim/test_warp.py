"""The MuJoCo Warp engine (riskloco.sim.warp) against mujoco.batch, on Warp's CPU device.

Marked ``warp`` (deselected by default; ``make test-warp`` runs them with
``CUDA_VISIBLE_DEVICES=""``; RISKLOCO_WARP_DEVICE=cuda runs them on a GPU). The first run
compiles MuJoCo Warp's kernels (about 40 s per contact variant on 2 cores, cached under
~/.cache/warp).
"""

from __future__ import annotations

import os

import numpy as np
import pytest
import torch

pytest.importorskip("mujoco_warp", reason="needs the warp extra: pip install riskloco[warp]")

from riskloco.robots.go2 import DEFAULT_JOINT_POS  # noqa: E402
from riskloco.sim import BatchSim, SimConfig  # noqa: E402
from riskloco.sim.warp import WarpSim  # noqa: E402

pytestmark = pytest.mark.warp

DEVICE = os.environ.get("RISKLOCO_WARP_DEVICE", "cpu")
N = 4


def _warp(variant: str = "fast", **kw) -> WarpSim:
    return WarpSim(SimConfig(variant=variant, backend="warp", device=DEVICE, **kw), N)


def _home(n: int = N) -> torch.Tensor:
    return torch.as_tensor(np.broadcast_to(DEFAULT_JOINT_POS, (n, 12)).copy(), dtype=torch.float32)


def _np(x: torch.Tensor) -> np.ndarray:
    return x.detach().cpu().numpy()


@pytest.mark.parametrize("variant", ["fast", "accurate"])
def test_standing_one_second_matches_mujoco_batch(variant):
    """Go2 dropped from the spawn height holding the home pose for 1 s (50 control steps):
    base height within 1 mm of the C engine at every step, the same foot contacts."""
    w, c = _warp(variant), BatchSim(SimConfig(variant=variant), N)
    tgt = _home()
    dz, same, total = 0.0, 0, 0
    for _ in range(50):
        fw, fc = w.step(tgt), c.step(tgt)
        dz = max(dz, float(np.abs(_np(fw.base_pos_w[:, 2]) - _np(fc.base_pos_w[:, 2])).max()))
        same += int((_np(fw.foot_contact) == _np(fc.foot_contact)).sum())
        total += fw.foot_contact.numel()
    assert dz < 1e-3, f"base height differs by {dz:.2e} m"
    assert same / total >= 0.98
    assert _np(fw.foot_contact).all() and _np(fc.foot_contact).all()  # standing on 4 feet
    assert 0.2 < float(fw.base_pos_w[0, 2]) < 0.35
    assert not bool(fw.diverged.any())
    np.testing.assert_allclose(_np(fw.joint_torque), _np(fc.joint_torque), atol=0.05)
    np.testing.assert_allclose(_np(fw.foot_pos_w), _np(fc.foot_pos_w), atol=1e-3)
    np.testing.assert_allclose(_np(fw.projected_gravity_b), _np(fc.projected_gravity_b), atol=1e-3)
    assert fw.base_pos_w.device.type == torch.device(DEVICE).type


def test_one_worlds_gain_and_friction_move_only_that_world():
    """World 2 gets stiffer gains, world 1 a slippery ground; all are pushed sideways. The
    untouched worlds stay bit-identical to each other; the changed ones differ and follow
    the C engine given the same change (world 1 on near-ice, where a push makes float32 and
    float64 trajectories part, only in the direction it moves)."""
    w, c = _warp(), BatchSim(SimConfig(), N)
    kp = torch.full((N, 12), 25.0)
    kp[2] = 60.0
    mu = torch.tensor([1.0, 0.05, 1.0, 1.0])
    for sim in (w, c):
        sim.set_pd_gains(kp, torch.full((N, 12), 0.5))
        sim.set_friction(mu)
    tgt = _home()
    for k in range(40):
        if k == 20:
            for sim in (w, c):
                sim.add_base_velocity(torch.arange(N), torch.tensor([[0.0, 1.5, 0.0]] * N))
        fw, fc = w.step(tgt), c.step(tgt)
    q = _np(w.qpos)
    assert np.array_equal(q[0], q[3])  # untouched worlds: identical
    assert np.abs(q[2] - q[0]).max() > 1e-3  # stiffer gains: another pose
    assert q[1, 1] - q[0, 1] > 1e-2  # slippery: slides further sideways
    assert c.qpos[1, 1] - c.qpos[0, 1] > 1e-2  # as in the C engine
    rest = [0, 2, 3]
    np.testing.assert_allclose(_np(fw.base_pos_w)[rest], _np(fc.base_pos_w)[rest], atol=5e-3)
    assert np.allclose(_np(w.kp)[2], 60.0) and np.allclose(_np(w.friction)[1, :, 0], 0.05)


def test_reset_mask_resets_only_those_worlds_and_clears_them():
    """reset_worlds touches only its worlds; a reset world then steps exactly like a fresh
    world from the same state (warm start and contacts cleared)."""
    w = _warp()
    tgt = _home()
    for _ in range(15):
        w.step(tgt)
    before = _np(w.qpos).copy()
    q0 = w.default_qpos[None]
    w.reset_worlds(torch.tensor([1]), q0, torch.zeros(1, 18))
    f = w.frame()
    after = _np(w.qpos)
    assert np.array_equal(after[[0, 2, 3]], before[[0, 2, 3]])
    np.testing.assert_allclose(after[1], _np(q0[0]), atol=1e-6)
    assert not bool(f.foot_contact[1].any()) and bool(f.foot_contact[0].all())
    fresh = _warp()
    for _ in range(10):
        a, b = w.step(tgt), fresh.step(tgt)
    assert torch.equal(a.base_pos_w[1], b.base_pos_w[1])
    assert torch.equal(a.joint_vel[1], b.joint_vel[1])


def test_divergence_non_finite_state_and_overflows():
    """A world with a non-finite state is diverged (the others are not); a contact buffer
    too small for the worlds' contacts, or a constraint buffer too small for one world's
    rows, marks worlds diverged instead of dropping contacts silently."""
    w = _warp()
    tgt = _home()
    w.step(tgt)
    qvel = torch.zeros(1, 18)
    qvel[0, 8] = float("nan")
    w.reset_worlds(torch.tensor([3]), w.default_qpos[None], qvel)
    f = w.step(tgt)
    assert f.diverged.tolist() == [False, False, False, True]
    w.reset_worlds(torch.tensor([3]), w.default_qpos[None], torch.zeros(1, 18))
    assert not bool(w.step(tgt).diverged.any())  # a reset clears it

    small = _warp(nconmax=1)  # 4 contacts for all 4 worlds: the standing robots need 16
    flags = [bool(small.step(tgt).diverged.all()) for _ in range(20)]
    assert not flags[0] and flags[-1]  # airborne at first, overflowing once down
    rows = _warp(njmax=8)  # a standing Go2 needs about 30 rows
    assert bool(torch.stack([rows.step(tgt).diverged for _ in range(20)]).any(0).all())


def test_same_inputs_twice_give_identical_outputs():
    """Exact repeatability: two engines fed the same random targets (held and per-substep)
    and parameters give bit-identical frames."""

    def run() -> list[torch.Tensor]:
        w = _warp()
        w.set_trunk_mass(torch.tensor([6.9, 8.0, 6.0, 7.5]))
        w.set_joint_damping(torch.tensor([0.1, 0.5, 0.0, 1.0]))
        g = torch.Generator().manual_seed(3)
        out = []
        for k in range(12):
            noise = 0.3 * (torch.rand(N, 4, 12, generator=g) - 0.5)
            tgt = _home()[:, None] + noise if k % 2 else _home() + noise[:, 0]
            f = w.step(tgt)
            out += [f.base_pos_w, f.joint_vel, f.joint_torque_sq]
        return out

    a, b = run(), run()
    assert all(torch.equal(x, y) for x, y in zip(a, b))


def test_the_captured_loop_steps_exactly_as_the_eager_one():
    """SimConfig.graph: the decimation loop replayed from one capture gives bit-identical
    frames to launching every kernel, for held and per-substep targets and across resets."""
    eager, graph = _warp(graph=False), _warp(graph=True)
    g = torch.Generator().manual_seed(0)
    for k in range(12):
        noise = 0.3 * (torch.rand(N, 4, 12, generator=g) - 0.5)
        tgt = _home()[:, None] + noise if k % 3 == 0 else _home() + noise[:, 0]
        if k == 6:
            for s in (eager, graph):
                s.reset_worlds(torch.tensor([2]), s.default_qpos[None], torch.zeros(1, 18))
        a, b = eager.step(tgt), graph.step(tgt)
        for f in ("base_pos_w", "joint_vel", "joint_torque_sq", "foot_contact", "diverged"):
            assert torch.equal(getattr(a, f), getattr(b, f)), (k, f)
    assert sorted(graph._graphs) == [False, True] and not eager._graphs


def test_mass_damping_and_per_substep_targets_match_mujoco_batch():
    """Per-world trunk mass, damping and motor strength, and one target row per physics step:
    the C engine's trajectories within float32 tolerance (xy, where feet stick and slip,
    within 2 cm); repeated rows step exactly as held targets."""
    w, c = _warp(), BatchSim(SimConfig(), N)
    mass = torch.tensor([6.9, 9.0, 5.0, 7.5])
    damp = torch.tensor([0.1, 0.8, 0.0, 2.0])
    for sim in (w, c):
        sim.set_trunk_mass(mass)
        sim.set_joint_damping(damp)
        sim.set_motor_strength(torch.tensor([1.0, 0.8, 1.2, 1.0]))
    ramp = torch.linspace(0.0, 0.05, 4)[None, :, None]  # a small sawtooth per control step
    for _ in range(30):
        tgt = _home()[:, None] + ramp
        fw, fc = w.step(tgt), c.step(tgt)
    np.testing.assert_allclose(_np(fw.base_pos_w[:, 2]), _np(fc.base_pos_w[:, 2]), atol=3e-3)
    np.testing.assert_allclose(_np(fw.base_pos_w[:, :2]), _np(fc.base_pos_w[:, :2]), atol=2e-2)
    np.testing.assert_allclose(_np(fw.joint_pos), _np(fc.joint_pos), atol=2e-2)
    assert float(fw.base_pos_w[1, 2]) < float(fw.base_pos_w[2, 2])  # heavier trunk sits lower
    held, rows = _warp(), _warp()
    for _ in range(5):
        a, b = held.step(_home()), rows.step(_home()[:, None].expand(N, 4, 12))
    assert torch.equal(a.base_pos_w, b.base_pos_w) and torch.equal(a.joint_vel, b.joint_vel)


def test_velocity_env_on_the_warp_engine():
    """The env runs on the warp engine with its tensors on the engine's device, and a world
    whose physics diverges ends its episode."""
    from riskloco.envs.config import VelocityEnvConfig
    from riskloco.envs.velocity import VelocityEnv
    from riskloco.sim.warp import WarpSim

    cfg = VelocityEnvConfig(num_envs=N, sim=SimConfig(backend="warp", device=DEVICE))
    env = VelocityEnv(cfg)
    assert isinstance(env.sim, WarpSim)
    obs, critic, _ = env.reset(seed=1)
    assert obs.device == env.device == env.sim.device
    for _ in range(3):
        obs, critic, rew, term, trunc, info = env.step(torch.zeros(N, 12))
    assert obs.shape == (N, env.num_obs) and bool(torch.isfinite(obs).all())
    qvel = torch.zeros(1, 18)
    qvel[0, 0] = float("inf")
    env.sim.reset_worlds(torch.tensor([2]), env.sim.default_qpos[None], qvel)
    obs, critic, rew, term, trunc, info = env.step(torch.zeros(N, 12))
    assert term.tolist() == [False, False, True, False]
    assert info["log"]["env/diverged_step"] == 1.0
    assert bool(torch.isfinite(obs).all())  # the diverged world was reset


def test_training_on_the_warp_engine_twice_gives_identical_weights(tmp_path):
    """Exact repeatability end to end: two CVaR-PPO runs on the warp engine with one seed
    give bit-identical weights and metrics; the resumed run's env continues its random
    stream from the checkpoint."""
    from riskloco.rl.checkpoint import load_checkpoint
    from riskloco.rl.config import Go2EnvConfig, PolicyConfig, PPOConfig, RunnerConfig, TrainConfig
    from riskloco.rl.runner import Runner, train

    def cfg(name: str) -> TrainConfig:
        sim = SimConfig(backend="warp", device=DEVICE)
        return TrainConfig(
            algo="cvar-ppo",
            total_steps=2 * 8 * N,
            env=Go2EnvConfig(num_envs=N, sim=sim),
            policy=PolicyConfig(hidden_dims=(16,)),
            ppo=PPOConfig(num_steps=8, num_epochs=1, num_minibatches=2),
            runner=RunnerConfig(
                log_dir=str(tmp_path), run_name=name, tensorboard=False, progress=False
            ),
        )

    a, b = train(cfg("a")), train(cfg("b"))
    ca = load_checkpoint(a / "checkpoints" / "last.pt")
    cb = load_checkpoint(b / "checkpoints" / "last.pt")
    assert ca["model"].keys() == cb["model"].keys()
    assert all(torch.equal(ca["model"][k], cb["model"][k]) for k in ca["model"])
    assert (a / "metrics.csv").read_text().count("\n") == 3
    env = cfg("a").make_env()
    ref = cfg("a").make_env()
    r = Runner(env, cfg("a"), None)
    r.load(ca)
    ref.load_state_dict(ca["env_state"])
    ref.reset(seed=None)
    assert torch.equal(env.gen.get_state(), ref.gen.get_state())
    assert torch.equal(env.frame.base_pos_w, ref.frame.base_pos_w)


def test_gains_outside_their_range_are_refused():
    w = _warp()
    with pytest.raises(ValueError, match=r"kp must lie in \(0, 500\]"):
        w.set_pd_gains(torch.full((N, 12), 600.0), torch.full((N, 12), 0.5))
    with pytest.raises(ValueError, match=r"kd must lie in \[0, 50\]"):
        w.set_pd_gains(torch.full((1, 12), 25.0), torch.full((1, 12), -1.0), ids=torch.tensor([0]))
    assert torch.equal(w.kp, torch.full((N, 12), 25.0))  # nothing written
