"""Where a run's nominal return stops rising (riskloco.studies.convergence): the plateau rule
on known curves, and convergence() over a run's checkpoints, resumed elsewhere."""

from __future__ import annotations

import math
import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from riskloco.studies import convergence as C
from riskloco.studies.core.configs import ConvergenceStudy


def test_plateau_step_finds_where_the_slope_falls_below_the_threshold():
    steps = np.arange(1, 41) * 1e6
    values = np.where(steps < 20e6, steps / 1e6, 20.0)  # +1 per M until 20M, then flat
    p = C.plateau_step(steps, values, window=5e6, threshold=0.005)
    assert 24e6 <= p <= 26e6  # the first window wholly on the flat part
    assert math.isnan(C.plateau_step(steps, steps / 1e6, window=5e6, threshold=0.005))


def test_convergence_needs_numbered_checkpoints(tmp_path):
    (tmp_path / "run" / "checkpoints").mkdir(parents=True)
    with pytest.raises(ValueError, match="no numbered checkpoints"):
        C.convergence(ConvergenceStudy(run=str(tmp_path / "run"), out=str(tmp_path / "o")))


def test_convergence_keeps_the_rows_of_checkpoints_gone_from_a_resumed_run(family, tmp_path):
    """A run resumed on another machine holds only its later numbered checkpoints: the curve
    keeps the earlier rows of its committed convergence.csv (same run, level, worlds and seed),
    and evaluates the rest."""
    from riskloco.io import atomic_torch_save
    from riskloco.rl.checkpoint import load_checkpoint

    run = tmp_path / "ppo_robust_s9"
    (run / "checkpoints").mkdir(parents=True)
    base = load_checkpoint(family["ppo"])

    def ckpt(i: int) -> Path:
        return atomic_torch_save({**base, "env_steps": 1000 * i}, run / "checkpoints" /
                                 f"ckpt_{i:06d}.pt")  # fmt: skip

    for i in (1, 2, 3):
        ckpt(i)
    cfg = ConvergenceStudy(run=str(run), out=str(tmp_path / "conv"), worlds=2)
    first = pd.read_csv(C.convergence(cfg)["csv"])
    assert first["env_steps"].tolist() == [1000, 2000, 3000]
    assert set(first["run"]) == {"ppo_robust_s9"} and first["alpha"].isna().all()
    for i in (1, 2):  # the machine that resumed it has only the later ones
        (run / "checkpoints" / f"ckpt_{i:06d}.pt").unlink()
    ckpt(4)
    shutil.rmtree(tmp_path / "conv" / "parts")  # nothing cached either
    again = pd.read_csv(C.convergence(cfg)["csv"])
    assert again["env_steps"].tolist() == [1000, 2000, 3000, 4000]
    pd.testing.assert_frame_equal(again.iloc[:3], first)
    # another number of worlds (or another run, level or seed) keeps nothing
    other = pd.read_csv(C.convergence(replace(cfg, worlds=3))["csv"])
    assert other["env_steps"].tolist() == [3000, 4000]


def test_plateau_step_on_checkpoints_that_miss_the_windows_ends():
    """Checkpoints every 0.983M steps (40 iterations of 1024 x 24): a 5M window holds five
    intervals, 4.9M, and is judged."""
    steps = np.arange(1, 31) * 983_040.0
    values = np.minimum(steps / 1e6, 10.0)
    p = C.plateau_step(steps, values, window=5e6, threshold=0.005)
    assert 13e6 <= p <= 16e6, p


def test_the_convergence_report_shows_a_rise_after_the_plateau(tmp_path):
    """A stall (flat at 12 from 2.5M to 10M steps, then a climb to 36): the rule's first
    plateau is the stall, and the report says how far the mean rose after it; the figure is
    one PNG, written without a temporary left behind."""
    steps = np.arange(1, 21) * 1.25e6
    mean = np.where(steps <= 10e6, 12.0, np.minimum(36.0, 12.0 + (steps - 10e6) / 1e6 * 6))
    table = pd.DataFrame({"env_steps": steps.astype(int), "mean": mean, "fall_rate": 0.0})
    cfg = ConvergenceStudy(alpha=0.05)
    plat = C.plateau_step(table["env_steps"], table["mean"], cfg.window, cfg.threshold)
    assert plat <= 10e6  # the stall
    md = C._convergence_md(table, plat, cfg, "run at alpha 0.05")
    assert "# Convergence of run at alpha 0.05" in md
    assert "from 12.00 to at most 36.00 (+200.0%)" in md
    assert "(0.00% of its mean return)" in md  # flat again at the end
    png = C._plot_convergence(table, plat, tmp_path / "c" / "convergence.png", "run", 128)
    assert png.read_bytes()[:4] == b"\x89PNG" and [q.name for q in png.parent.iterdir()] == [
        "convergence.png"
    ]
