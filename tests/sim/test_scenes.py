"""Scenes build, the robot spawns on each, and the ground-height helpers match MuJoCo."""

import math

import mujoco
import numpy as np
import pytest
import torch

from riskloco.sim import SCENE_KINDS, BatchSim, SceneConfig, SimConfig
from riskloco.sim.scenes import ground_height, obstacle_positions, rough_heights


def _ray_height(sim, x, y):
    d = mujoco.MjData(sim.model)
    mujoco.mj_forward(sim.model, d)
    gid = np.zeros(1, np.int32)
    base = sim.model.body("base").id
    return np.array(
        [
            10.0
            - mujoco.mj_ray(
                sim.model, d, np.array([xi, yi, 10.0]), np.array([0, 0, -1.0]), None, 1, base, gid
            )
            for xi, yi in zip(x, y)
        ]
    )


@pytest.mark.parametrize("kind", SCENE_KINDS)
def test_scene_builds_spawns_and_lands(kind):
    sim = BatchSim(SimConfig(scene=SceneConfig(kind=kind)), num_worlds=2)
    xy = torch.tensor([[0.0, 0.0], [-1.0, 0.5]])
    qpos = sim.default_qpos.repeat(2, 1)
    qpos[:, :2] = xy
    qpos[:, 2] = sim.spawn_height(xy)
    sim.reset_worlds(torch.arange(2), qpos, torch.zeros(2, 18))
    f0 = sim.frame()
    ground = sim.ground_height(f0.foot_pos_w[..., :2].reshape(-1, 2)).reshape(2, 4)
    assert (f0.foot_pos_w[..., 2] - 0.022 >= ground - 1e-3).all()  # no foot starts inside
    tgt = sim.default_qpos[7:].repeat(2, 1)
    frames = [sim.step(tgt) for _ in range(25)]  # 0.5 s
    assert any(f.foot_contact.any() for f in frames)
    assert not frames[-1].diverged.any()
    # the helper agrees with MuJoCo's geometry (ray casts)
    rng = np.random.default_rng(0)
    x, y = rng.uniform(-2, 0.8, 30), rng.uniform(-1, 1, 30)
    err = np.abs(_ray_height(sim, x, y) - ground_height(sim.cfg.scene, x, y))
    assert err.max() < (0.03 if kind == "rough" else 1e-6)


def test_incline_spawn_follows_slope():
    sim = BatchSim(SimConfig(scene=SceneConfig(kind="incline", incline_deg=20.0)), num_worlds=1)
    xy = torch.tensor([[0.0, 0.0], [1.0, 0.0], [2.0, 0.3], [-1.0, 0.0]])
    g = sim.ground_height(xy)
    np.testing.assert_allclose(g, np.tan(math.radians(20)) * xy[:, 0].numpy(), atol=1e-6)
    h = sim.spawn_height(xy)
    np.testing.assert_allclose(h[1:] - h[0], g[1:] - g[0], atol=1e-5)
    assert (h - g > 0.4).all()


def test_rough_height_range_and_seed():
    cfg = SceneConfig(kind="rough", seed=3)
    h = rough_heights(cfg)
    assert h.max() - h.min() == pytest.approx(0.10, abs=2e-3)
    assert np.array_equal(h, rough_heights(SceneConfig(kind="rough", seed=3)))
    assert not np.array_equal(h, rough_heights(SceneConfig(kind="rough", seed=4)))
    small = SceneConfig(kind="rough", rough_max_height=0.05)
    assert rough_heights(small).max() <= 0.05


def test_ramp_profile():
    cfg = SceneConfig(
        kind="ramp", ramp_deg=15.0, ramp_length=1.5, ramp_start=1.0, plateau_length=1.0
    )
    top = 1.5 * math.sin(math.radians(15))
    x1 = 1.0 + 1.5 * math.cos(math.radians(15))
    z = ground_height(
        cfg,
        np.array([0.5, 1.0, x1, x1 + 0.5, x1 + 1.0 + 1.5 * math.cos(math.radians(15)) + 0.1]),
        np.zeros(5),
    )
    np.testing.assert_allclose(z, [0, 0, top, top, 0], atol=1e-9)


def test_grass_obstacles_and_soft_ground():
    cfg = SceneConfig(kind="grass", obstacle_count=12, seed=5)
    sim = BatchSim(SimConfig(scene=cfg), num_worlds=1)
    obs = [
        sim.model.geom(i)
        for i in range(sim.model.ngeom)
        if sim.model.geom(i).name.startswith("terrain_obstacle")
    ]
    assert len(obs) == 12
    for g in obs:
        assert g.pos[2] + g.size[2] == pytest.approx(0.11)  # 11 cm tall
        x0, x1, y0, y1 = cfg.obstacle_area
        assert x0 <= g.pos[0] <= x1 and y0 <= g.pos[1] <= y1
    assert np.array_equal(
        obstacle_positions(cfg),
        obstacle_positions(SceneConfig(kind="grass", obstacle_count=12, seed=5)),
    )
    ground = sim.model.geom("terrain_ground")
    np.testing.assert_allclose(ground.solref, cfg.grass_solref)
    # softer than the plane: the standing robot sinks further
    plane = BatchSim(SimConfig(), num_worlds=1)
    tgt = plane.default_qpos[7:][None]
    z = [[s.step(tgt) for _ in range(50)][-1].base_pos_w[0, 2] for s in (plane, sim)]
    assert z[1] < z[0] - 0.005
