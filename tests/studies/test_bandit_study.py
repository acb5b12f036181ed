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
        reference_steps=20,
        prob_window=20,
        n_boot=200,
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
        "range",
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
            "bandit_range.csv",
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
    s = str(TOTAL)
    assert list(p.columns) == ["scene", "policy", s, f"{s}_lo", f"{s}_hi"]
    assert p["policy"].tolist() == ["PPO", "alpha=0.05"]
    assert p[s].between(0, 1).all()
    assert p[s].sum() == pytest.approx(1.0)
    assert (p[f"{s}_lo"] <= p[s] + 1e-12).all() and (p[s] <= p[f"{s}_hi"] + 1e-12).all()
    # the share is averaged over the blocks ending in (TOTAL - 20, TOTAL]: 4 blocks x 3 trials
    h = pd.read_csv(study[1]["history"])
    win = h[h["step"] > TOTAL - 20]["policy"].value_counts(normalize=True)
    for _, row in p.iterrows():
        assert row[s] == pytest.approx(win.get(row["policy"], 0.0))


def test_arm_means_regret_and_report(study):
    ref = pd.read_csv(study[1]["arm_means"])
    assert list(ref.columns) == [
        "scene", "policy", "arm", "mean", "lo", "hi", "std", "blocks", "in_best_set"
    ]  # fmt: skip
    # each arm alone in the bandit's own worlds: TRIALS worlds x 20 // T blocks
    assert (ref["blocks"] == TRIALS * (20 // T)).all()
    assert ref["in_best_set"].any()
    reg = pd.read_csv(study[1]["regret"])
    assert list(reg.columns) == [
        "scene", "step", "mean", "std", "lo", "hi", "n",
        "selection_mean", "selection_lo", "selection_hi", "uniform_selection",
    ]  # fmt: skip
    assert len(reg) == TOTAL // T and (reg["n"] == TRIALS).all()
    assert (reg["selection_mean"] >= -1e-12).all()  # a sum of gaps
    md = study[1]["report"].read_text()
    best = ref.loc[ref["mean"].idxmax(), "policy"]
    assert "## flat" in md and f"Best arm: **{best}**" in md
    assert "cumulative_selection_flat.png" in md
    # R and the confidence are printed, with the rule
    assert "confidence (delta) 0.05" in md and "R = " in md and "q95 - q05" in md
    rng = pd.read_csv(study[1]["range"])
    assert "rule: q95 - q05" in set(rng["R rule"]) and len(rng) >= 4


def test_regret_is_measured_against_the_bandits_own_worlds(study):
    # with the best arm's mean from the same worlds, the selection-only regret is the sum
    # of gaps of the arms chosen: recompute it from the history and the arm means
    out, paths = study
    h = pd.read_csv(paths["history"])
    ref = pd.read_csv(paths["arm_means"]).set_index("policy")["mean"]
    gaps = ref.max() - h["policy"].map(ref)
    per_trial = gaps.groupby(h["world"]).sum()
    reg = pd.read_csv(paths["regret"])
    assert reg["selection_mean"].iloc[-1] == pytest.approx(per_trial.mean())
    realised = (len(h) / TRIALS) * ref.max() - h.groupby("world")["return"].sum()
    assert reg["mean"].iloc[-1] == pytest.approx(realised.mean())


def test_reward_range_rule_and_options():
    from riskloco.studies.bandit_study import (
        bandit_kwargs,
        resolve_reward_range,
        reward_range_rule,
        window_shares,
    )

    x = np.concatenate([np.linspace(0.0, 1.0, 101), [-50.0]])  # one post-reset outlier
    assert reward_range_rule(x) == pytest.approx(0.9, abs=0.02)  # not 51
    assert resolve_reward_range("auto") == "auto" and resolve_reward_range(None) == "auto"
    assert resolve_reward_range("online") == "online" and resolve_reward_range("2.5") == 2.5
    for bad in ("-1", "0", "lots", float("inf")):
        with pytest.raises(ValueError, match="reward-range"):
            resolve_reward_range(bad)
    kw = bandit_kwargs("eb-ucb", 0.1, 2.0, 5)
    assert kw == {"reward_range": 2.0, "warmup": "random", "warmup_seed": 5, "confidence": 0.1}
    assert "confidence" not in bandit_kwargs("ucb1", 0.1, None, 5)
    assert bandit_kwargs("thompson", 0.1, None, 5)["seed"] == 5
    with pytest.raises(ValueError, match="--confidence"):
        bandit_kwargs("ucb1", 1.5, None, 0)
    h = pd.DataFrame(
        {"world": [0, 0, 1, 1], "block": [0, 1, 0, 1], "step": [10, 20, 10, 20],
         "policy": ["a", "b", "a", "a"]}
    )  # fmt: skip
    w = window_shares(h, [20], 20, ["a", "b"]).set_index("policy")
    assert w.loc["a", "share"] == pytest.approx(0.75) and w.loc["b", "share"] == 0.25
    assert w.loc["a", "trials"] == 2


def test_duplicate_labels_get_their_seed(family, tmp_path):
    paths = run_bandit_study(
        [family["a0.05_s1"], family["a0.05_s2"]],
        tmp_path,
        scenes=("nominal",),
        trials=2,
        block_steps=2,
        total_steps=8,
        reference_steps=4,
        prob_window=4,
        n_boot=50,
        progress=False,
    )
    h = pd.read_csv(paths["history"])
    assert set(h["policy"]) == {"alpha=0.05 (seed 1)", "alpha=0.05 (seed 2)"}


def test_bad_arguments_fail_before_running(family, tmp_path):
    ck = [family["ppo"]]
    with pytest.raises(ValueError, match="unknown bandit"):
        run_bandit_study(ck, tmp_path, bandit="nope")
    with pytest.raises(ValueError, match="--total-steps"):
        run_bandit_study(ck, tmp_path, block_steps=10, total_steps=5)
    with pytest.raises(ValueError, match="known scenario"):
        run_bandit_study(ck, tmp_path, scenes=("moon",))
    with pytest.raises(ValueError, match="--trials"):
        run_bandit_study(ck, tmp_path, trials=0)
    with pytest.raises(ValueError, match="reward-range"):
        run_bandit_study(ck, tmp_path, reward_range="wide")
    with pytest.raises(ValueError, match="confidence"):
        run_bandit_study(ck, tmp_path, confidence=0.0)
    with pytest.raises(ValueError, match="--prob-window"):
        run_bandit_study(ck, tmp_path, block_steps=10, prob_window=5)
    # the loader names the damaged file (riskloco.rl.checkpoint.CheckpointError, a ValueError)
    with pytest.raises(ValueError, match=r"bad\.pt is corrupt"):
        bad = tmp_path / "bad.pt"
        bad.write_bytes(b"junk")
        run_bandit_study([*ck, bad], tmp_path / "o")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.pt"]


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


def test_run_select_prints_r_and_confidence(family, tmp_path, capsys):
    from riskloco.studies.bandit_study import run_select

    res = run_select(
        [family["ppo"], family["a0.05_s1"]],
        "flat",
        block_steps=5,
        total_steps=20,
        worlds=2,
        calibration_steps=10,
        out=tmp_path,
        progress=False,
    )
    text = capsys.readouterr().out
    assert "confidence 0.05" in text and "R = " in text and "calibrated on 2 blocks" in text
    assert res["reward_range"] > 0 and res["path"].is_file()
    assert len(res["history"]) == 2 * 4
    fixed = run_select(
        [family["ppo"], family["a0.05_s1"]], "flat", block_steps=5, total_steps=10, worlds=2,
        reward_range=3.0, out=tmp_path, progress=False,
    )  # fmt: skip
    assert fixed["reward_range"] == 3.0 and "3 (given)" in capsys.readouterr().out
    with pytest.raises(ValueError, match="--worlds"):
        run_select([family["ppo"]], worlds=0, out=tmp_path)


def test_paper_arms_picks_the_papers_three_from_a_family():
    from pathlib import Path

    from riskloco.policies import shipped_family
    from riskloco.studies.bandit_study import paper_arms

    fam = shipped_family()
    arms = paper_arms(fam + fam)  # a second seed of each: the first one is taken
    assert [Path(a).stem for a in arms] == ["cvar_ppo_a0.05", "cvar_ppo_a0.25", "ppo"]
    assert all(a in fam[: len(fam)] for a in arms)
    ppo = [p for p in fam if Path(p).stem == "ppo"]
    assert paper_arms(ppo) == ppo  # fewer than two of the paper's arms: every checkpoint


def test_paper_arms_of_a_family_with_one_conditioned_network(conditioned, family, tmp_path):
    """A family holding levels of one conditioned network (and PPO beside it): the arms are
    the network's levels at the paper's alphas, 0.05, 0.25 and 1, so the bandit turns its
    knob; with fewer than two of those, every level; levels of two files are no knob."""
    from riskloco.studies.bandit_study import paper_arms
    from riskloco.studies.pipeline.demo import demo_scenes

    c = str(conditioned)
    fam = [f"{c}@{a}" for a in (0.05, 0.1, 0.25, 0.5, 1)] + [family["ppo"]]
    arms = paper_arms(fam)
    assert arms == [f"{c}@0.05", f"{c}@0.25", f"{c}@1"]
    assert demo_scenes(arms) == "ramp,grass"
    assert paper_arms([f"{c}@0.5", f"{c}@0.1", family["ppo"]]) == [f"{c}@0.1", f"{c}@0.5"]
    other = tmp_path / "other.pt"  # a second conditioned network
    other.write_bytes(conditioned.read_bytes())
    assert paper_arms([f"{c}@0.05", f"{other}@0.25"]) == [f"{c}@0.05", f"{other}@0.25"]
