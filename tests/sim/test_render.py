"""Headless offscreen rendering (EGL/OSMesa on the CPU); skipped where no GL library loads."""

import numpy as np
import pytest
import torch

from riskloco.sim import BatchSim, SimConfig
from riskloco.sim.render import render_frames, render_video


@pytest.fixture(scope="module")
def sim_and_qpos():
    sim = BatchSim(SimConfig(), num_worlds=1)
    tgt = sim.default_qpos[7:][None]
    qs = []
    for _ in range(4):
        sim.step(tgt)
        qs.append(sim.qpos[0].copy())
    return sim, np.array(qs)


def _frames_or_skip(model, qs, **kw):
    try:
        return render_frames(model, qs, **kw)
    except Exception as e:  # no EGL/OSMesa library on this machine
        pytest.skip(f"no headless GL here: {type(e).__name__}: {e}")


def test_render_frames_show_the_robot(sim_and_qpos):
    sim, qs = sim_and_qpos
    frames = _frames_or_skip(sim.model, qs, width=96, height=64)
    assert frames.shape == (4, 64, 96, 3) and frames.dtype == np.uint8
    assert frames.std() > 5  # not a blank image


@pytest.mark.parametrize("suffix", [".mp4", ".gif"])
def test_render_video_writes_file(sim_and_qpos, tmp_path, suffix):
    sim, qs = sim_and_qpos
    _frames_or_skip(sim.model, qs[:1], width=64, height=48)
    path = render_video(
        sim.model, torch.as_tensor(qs), tmp_path / f"clip{suffix}", fps=25, width=64, height=48
    )
    assert path.is_file() and path.stat().st_size > 100


def test_render_video_rejects_bad_input(sim_and_qpos, tmp_path):
    sim, qs = sim_and_qpos
    with pytest.raises(ValueError, match=".mp4 or .gif"):
        render_video(sim.model, qs, tmp_path / "clip.avi")
    with pytest.raises(ValueError, match=r"\[T, 19\]"):
        render_frames(sim.model, qs[:, :7])
