"""The bandit study: history, selection probabilities, regret, figures and report."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from riskloco.bandit.selector import HISTORY_COLUMNS
from riskloco.studies.bandit_study import (
    bandit_env_config,
    convergence_step,
    run_bandit_study,
)

TRIALS, T, TOTAL = 3, 5, 50


@pytest.fixture(scope="module")
def study(family, tmp_path_factory):
    out = tmp_path_factory.mktemp("bandit")
    paths = run_bandit_study(
        [family["ppo"], family["a0.05_s1"]],
        out,
        scenes=("flat",),
        trials=TRIALS,
        block_steps=T,
        total_steps=TOTAL,
        reference_worlds=2,
        reference_steps=20,
        progress=False,
    )
    return out, paths


def test_files_written(study):
    out, paths = study
    expected = {
        "cumulative_flat",
        "regret_flat",
        "history",
        "arm_means",
        "selection_probability",
        "regret",
        "report",
    }
    assert set(paths) == expected
    for p in paths.values():
        assert p.is_file() and p.stat().st_size > 0
    names = sorted(p.name for p in out.iterdir())
    assert names == sorted(
        [
            "bandit.md",
            "bandit_arm_means.csv",
            "bandit_history.csv",
            "bandit_regret.csv",
            "bandit_selection_probability.csv",
            "cumulative_selection_flat.png",
            "cumulative_selection_flat.svg",
            "regret_flat.png",
            "regret_flat.svg",
        ]
    )  # and no temporary files left behind


def test_history(study):
    h = pd.read_csv(study[1]["history"])
    assert list(h.columns) == ["scene", *HISTORY_COLUMNS]
    assert len(h) == TRIALS * (TOTAL // T)
    assert set(h["world"]) == set(range(TRIALS))
    assert sorted(set(h["step"])) == list(range(T, TOTAL + 1, T))
    assert set(h["policy"]) <= {"PPO", "alpha=0.05"}
    # every arm is pulled once per trial in the warm-up
    warm = h[h["block"] < 2].groupby("world")["arm"].nunique()
    assert (warm == 2).all()
    assert np.isfinite(h["return"]).all()


def test_selection_probability_table(study):
    p = pd.read_csv(study[1]["selection_probability"])
    # total 50 steps: the paper's 1250... are not reached, so the last step is reported
    assert list(p.columns) == ["scene", "policy", str(TOTAL)]
    assert p["policy"].tolist() == ["PPO", "alpha=0.05"]
    assert p[str(TOTAL)].between(0, 1).all()
    assert p[str(TOTAL)].sum() == pytest.approx(1.0)
    h = pd.read_csv(study[1]["history"])
    last = h[h["step"] == TOTAL]["policy"].value_counts(normalize=True)
    for _, row in p.iterrows():
        assert row[str(TOTAL)] == pytest.approx(last.get(row["policy"], 0.0))


def test_arm_means_regret_and_report(study):
    ref = pd.read_csv(study[1]["arm_means"])
    assert list(ref.columns) == ["scene", "policy", "arm", "mean", "std", "blocks"]
    assert (ref["blocks"] == 2 * (20 // T)).all()
    reg = pd.read_csv(study[1]["regret"])
    assert list(reg.columns) == ["scene", "step", "mean", "std", "n"]
    assert len(reg) == TOTAL // T and (reg["n"] == TRIALS).all()
    md = study[1]["report"].read_text()
    best = ref.loc[ref["mean"].idxmax(), "policy"]
    assert "## flat" in md and f"Best arm: **{best}**" in md
    assert "cumulative_selection_flat.png" in md


def test_duplicate_labels_get_their_seed(family, tmp_path):
    paths = run_bandit_study(
        [family["a0.05_s1"], family["a0.05_s2"]],
        tmp_path,
        scenes=("nominal",),
        trials=2,
        block_steps=2,
        total_steps=8,
        reference_worlds=1,
        reference_steps=4,
        progress=False,
    )
    h = pd.read_csv(paths["history"])
    assert set(h["policy"]) == {"alpha=0.05 (seed 1)", "alpha=0.05 (seed 2)"}


def test_bad_arguments_fail_before_running(family, tmp_path):
    ck = [family["ppo"]]
    with pytest.raises(ValueError, match="unknown bandit"):
        run_bandit_study(ck, tmp_path, bandit="nope")
    with pytest.raises(ValueError, match="total_steps"):
        run_bandit_study(ck, tmp_path, block_steps=10, total_steps=5)
    with pytest.raises(ValueError, match="unknown scenario"):
        run_bandit_study(ck, tmp_path, scenes=("moon",))
    with pytest.raises(ValueError, match="trials"):
        run_bandit_study(ck, tmp_path, trials=0)
    assert list(tmp_path.iterdir()) == []


def test_bandit_scenes():
    ramp = bandit_env_config("ramp", 4)
    assert ramp.scenario == "ramp" and ramp.num_envs == 4
    assert ramp.commands.lin_vel_x == (0.7, 0.7) and ramp.episode_length_s == 6.0
    assert bandit_env_config("push", 2).scenario == "push"


def test_convergence_step():
    h = pd.DataFrame(
        {
            "step": [10, 10, 20, 20, 30, 30, 40, 40],
            "policy": ["a", "b", "a", "a", "a", "b", "a", "a"],
        }
    )
    assert convergence_step(h, "a") == 40.0
    assert convergence_step(h, "a", share=0.5) == 10.0
    assert np.isnan(convergence_step(h, "b"))
