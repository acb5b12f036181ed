"""Study helpers: atomic writes, family order and labels, Markdown tables."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from riskloco.studies.core.common import (
    atomic_path,
    atomic_write_csv,
    atomic_write_text,
    family_order,
    markdown_table,
    pm_cell,
    save_figure,
    unique_labels,
)


def test_atomic_write_replaces_and_leaves_no_temp(tmp_path):
    p = atomic_write_text(tmp_path / "sub" / "a.md", "one")
    assert p.read_text() == "one"
    atomic_write_text(p, "two")
    assert p.read_text() == "two"
    assert [q.name for q in p.parent.iterdir()] == ["a.md"]
    df = pd.DataFrame({"x": [1, 2], "y": ["a", "b"]})
    pd.testing.assert_frame_equal(pd.read_csv(atomic_write_csv(df, tmp_path / "t.csv")), df)


def test_failed_write_keeps_the_old_file(tmp_path):
    p = atomic_write_text(tmp_path / "a.csv", "old")
    with pytest.raises(RuntimeError), atomic_path(p) as tmp:
        assert tmp.suffix == ".csv" and tmp.parent == tmp_path
        tmp.write_text("half")
        raise RuntimeError("crash while writing")
    assert p.read_text() == "old"
    assert [q.name for q in tmp_path.iterdir()] == ["a.csv"]


def test_save_figure_png_and_svg(tmp_path):
    from matplotlib.figure import Figure

    fig = Figure(figsize=(2, 2))
    fig.add_subplot().plot([0, 1], [1, 0])
    png, svg = save_figure(fig, tmp_path / "fig")
    assert (png.name, svg.name) == ("fig.png", "fig.svg")
    assert png.read_bytes()[:4] == b"\x89PNG" and b"<svg" in svg.read_bytes()
    assert sorted(q.name for q in tmp_path.iterdir()) == ["fig.png", "fig.svg"]


def test_save_figure_one_format_and_bad_formats(tmp_path):
    from matplotlib.figure import Figure

    fig = Figure(figsize=(2, 2))
    fig.add_subplot().plot([0, 1], [1, 0])
    (png,) = save_figure(fig, tmp_path / "only.png", exts=("png",))
    assert png.read_bytes()[:4] == b"\x89PNG"
    assert [q.name for q in tmp_path.iterdir()] == ["only.png"]
    for bad in ((), ("pdf",), ("png", "jpg")):
        with pytest.raises(ValueError, match="png.*svg"):
            save_figure(fig, tmp_path / "x", exts=bad)
    assert [q.name for q in tmp_path.iterdir()] == ["only.png"]


def test_pm_cell():
    assert pm_cell(0.12345, 0.0321) == "0.123 ± 0.032"
    assert pm_cell(3.0, float("nan"), ".1f") == "3.0"
    assert pm_cell(float("nan"), 0.5) == "n/a"
    assert pm_cell(np.float64(-1.5), np.float64(0.25), ".2f") == "-1.50 ± 0.25"


def test_family_order():
    labels = ["PPO", "alpha=0.25", "cppo alpha=0.25", "alpha=0.05", "alpha=0.1", "PPO"]
    assert family_order(labels) == [
        "alpha=0.05",
        "alpha=0.1",
        "alpha=0.25",
        "PPO",
        "cppo alpha=0.25",
    ]
    assert family_order(["PPO", "alpha=0.5 (seed 2)", "alpha=0.05 (seed 1)"]) == [
        "alpha=0.05 (seed 1)",
        "alpha=0.5 (seed 2)",
        "PPO",
    ]


def test_unique_labels():
    assert unique_labels(["PPO", "alpha=0.05", "alpha=0.05"], [0, 1, 2]) == [
        "PPO",
        "alpha=0.05 (seed 1)",
        "alpha=0.05 (seed 2)",
    ]
    assert unique_labels(["PPO", "PPO"], [0, 0]) == ["PPO #1", "PPO #2"]
    assert unique_labels(["a", "b"]) == ["a", "b"]


def test_markdown_table():
    df = pd.DataFrame(
        {"name": ["a", "b"], "n": [1, 2], "x": [0.12345, np.nan], "ok": [True, False]}
    )
    assert markdown_table(df, ".2f").splitlines() == [
        "| name | n | x | ok |",
        "|---|---|---|---|",
        "| a | 1 | 0.12 | True |",
        "| b | 2 | n/a | False |",
    ]
