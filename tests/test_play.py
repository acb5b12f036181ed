"""``riskloco play``: a short offscreen video (skipped where no headless GL backend loads)."""

from __future__ import annotations

import numpy as np
import pytest

from riskloco.play import play, play_trajectory


@pytest.fixture(scope="module")
def gl_backend():
    """Render one tiny frame; skip the module's video tests if no backend works."""
    from riskloco.sim import BatchSim, SimConfig
    from riskloco.sim.render import render_frames

    sim = BatchSim(SimConfig(), num_worlds=1)
    try:
        render_frames(sim.model, sim.qpos[:1], width=16, height=16)
    except Exception as e:  # noqa: BLE001  (no EGL/OSMesa library, no GL driver)
        pytest.skip(f"no offscreen GL backend (EGL or OSMesa, see riskloco/sim/render.py): {e}")


def test_play_trajectory_shape():
    env, qpos = play_trajectory(None, seconds=0.1)
    assert qpos.shape == (5, 19) and np.isfinite(qpos).all()
    np.testing.assert_allclose(np.linalg.norm(qpos[:, 3:7], axis=1), 1.0, atol=1e-5)


def test_play_writes_a_video(gl_backend, tmp_path):
    from riskloco.policies import DIR

    out = play(
        str(DIR / "ppo.pt"), seconds=0.1, out=tmp_path / "clips" / "clip.mp4", width=64, height=48
    )
    assert out == tmp_path / "clips" / "clip.mp4"
    assert out.is_file() and out.stat().st_size > 100
    assert [p.name for p in out.parent.iterdir()] == ["clip.mp4"]  # no temporary left


def test_play_rejects_a_bad_suffix(tmp_path):
    with pytest.raises(ValueError, match=".mp4 or .gif"):
        play(None, seconds=0.1, out=tmp_path / "clip.avi")
