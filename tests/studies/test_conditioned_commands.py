"""Every command that takes policies takes one alpha-conditioned checkpoint at one or several
levels (``CKPT@0.05,1``), through the command line as a user types it; a conditioned one
without a level, or a plain one with a level, exits 2 naming why."""

from __future__ import annotations

import pandas as pd
import pytest

from riskloco.cli import main
from riskloco.studies.core import protocols as P


@pytest.fixture
def tiny_smoke(monkeypatch):
    monkeypatch.setitem(P.PROTOCOLS, "smoke", P.EvalProtocol("smoke", 4, 20, 10))


def run(argv, capsys):
    code = main([str(a) for a in argv])
    out = capsys.readouterr()
    return code, out.out + out.err


def test_evaluate_and_the_robustness_study_take_levels(conditioned, tmp_path, capsys, tiny_smoke):
    code, text = run(["evaluate", f"{conditioned}@0.05,1", "--scenarios", "nominal",
                      "--protocol", "smoke", "--out", tmp_path / "ev"], capsys)  # fmt: skip
    assert code == 0, text
    ep = pd.read_csv(tmp_path / "ev" / "episodes.csv")
    assert ep["policy"].nunique() == 2
    code, text = run(["study", "robustness", "--checkpoints", f"{conditioned}@0.25",
                      f"{conditioned}@1", "--scenarios", "nominal", "--protocol", "smoke",
                      "--out", tmp_path / "rob"], capsys)  # fmt: skip
    assert code == 0, text
    assert (tmp_path / "rob" / "robustness.md").is_file()


def test_select_and_the_hardware_study_take_levels(conditioned, tmp_path, capsys):
    code, text = run(["select", f"{conditioned}@0.05,1", "--scenario", "flat",
                      "--block-steps", 5, "--total-steps", 10, "--worlds", 2,
                      "--calibration-steps", 5, "--out", tmp_path / "sel"], capsys)  # fmt: skip
    assert code == 0, text
    code, text = run(["study", "hardware", "--checkpoints", f"{conditioned}@0.05",
                      f"{conditioned}@1", "--scenes", "flat", "--trials", 1,
                      "--time-limit-scale", 0.02, "--out", tmp_path / "hw"], capsys)  # fmt: skip
    assert code == 0, text


def test_a_level_where_none_belongs_or_none_where_one_must_be(
    conditioned, family, tmp_path, capsys, tiny_smoke
):
    code, text = run(["evaluate", conditioned, "--scenarios", "nominal", "--protocol", "smoke",
                      "--out", tmp_path / "a"], capsys)  # fmt: skip
    assert code == 2 and "@ALPHA" in text
    code, text = run(["evaluate", f"{family['ppo']}@0.25", "--scenarios", "nominal",
                      "--protocol", "smoke", "--out", tmp_path / "b"], capsys)  # fmt: skip
    assert code == 2 and "only an alpha-conditioned checkpoint" in text


def test_play_takes_a_level(conditioned):
    from riskloco.play import play_trajectory

    _, q_low = play_trajectory(f"{conditioned}@0.05", seconds=0.2)
    _, q_one = play_trajectory(f"{conditioned}@1", seconds=0.2)
    assert q_low.shape == q_one.shape and q_low.shape[1] == 19
    assert not (q_low == q_one).all()  # the level reached the network
