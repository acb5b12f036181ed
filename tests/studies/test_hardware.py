"""The sim-to-sim hardware study: per-trial outcomes, the paper's table, the report."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pandas as pd
import pytest
import torch

from riskloco.studies import hardware
from riskloco.studies.hardware import (
    TABLE_COLUMNS,
    TASKS,
    TRIAL_COLUMNS,
    HardwareTask,
    run_hardware,
    run_task,
)

LIMIT = 0.5  # seconds: 25 control steps
SHORT = {name: replace(task, time_limit_s=LIMIT) for name, task in TASKS.items()}


def _zero(obs):
    return torch.zeros(obs.shape[0], 12)


def _flail(obs):
    g = torch.Generator().manual_seed(int(obs.abs().sum() * 1e3) % 1000)
    return torch.where(torch.rand(obs.shape[0], 12, generator=g) < 0.5, -6.0, 6.0)


def test_run_hardware_table_and_report(family, tmp_path):
    ckpts = [family["ppo"], family["a0.05_s1"], family["a0.25"]]
    paths = run_hardware(
        ckpts, tmp_path, scenes=("flat", "ramp", "grass"), trials=2, tasks=SHORT, progress=False
    )
    assert set(paths) == {"trials", "table", "report"}
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        [p.name for p in paths.values()] + ["per_policy"]
    )
    trials = pd.read_csv(paths["trials"])
    assert list(trials.columns) == ["policy", "seed", *TRIAL_COLUMNS]
    assert len(trials) == 3 * 3 * 2
    table = pd.read_csv(paths["table"])
    assert list(table.columns) == list(TABLE_COLUMNS)
    assert len(table) == 9 and (table["trials"] == 2).all()
    # paper order: flat, ramp, grass; alpha ascending, then PPO
    assert table["scene"].tolist() == ["flat"] * 3 + ["ramp"] * 3 + ["grass"] * 3
    assert table["policy"].tolist()[:3] == ["alpha=0.05", "alpha=0.25", "PPO"]
    assert table["success_pct"].between(0, 100).all()
    assert (table["ttl_s"] > 0).all() and (table["ttl_s"] <= LIMIT + 1e-9).all()
    assert (table["ttl_s_std"] >= 0).all()
    # Time/TTL: completion time over successes (none in half a second: n/a), TTL on grass
    course = table[table["scene"] != "grass"]
    assert (course["successes"] == 0).all() and course["time_s"].isna().all()
    assert (course["time_n"] == 0).all()
    grass = table[table["scene"] == "grass"]
    np.testing.assert_allclose(grass["time_s"], grass["ttl_s"])
    assert (grass["time_n"] == 2).all()
    assert np.isfinite(table["reward_per_s"]).all() and (table["reward_per_s"] >= 0).all()
    assert (table["distance_m"] >= 0).all()
    # nobody walks 3 m (flat) or past the ramp in half a second
    assert (table.loc[table["scene"] != "grass", "success_pct"] == 0).all()
    md = paths["report"].read_text()
    assert "# Hardware-like study" in md and "paper succ (%)" in md
    assert "| ramp | alpha=0.25 |" in md and "70" in md  # the paper's ramp number beside ours
    assert "n/a (no success)" in md
    assert "## Paired differences against PPO" in md and "| flat | alpha=0.05 |" in md

    # a rerun reuses every checkpoint's trials (none simulated again) and writes the same table
    import riskloco.studies.hardware as hw

    real, calls = hw.run_task, []
    hw.run_task = lambda *a, **k: calls.append(1) or real(*a, **k)
    try:
        again = run_hardware(
            ckpts, tmp_path, scenes=("flat", "ramp", "grass"), trials=2, tasks=SHORT, progress=False
        )
        assert calls == []
        pd.testing.assert_frame_equal(pd.read_csv(again["trials"]), trials)
        run_hardware(ckpts[:1], tmp_path, scenes=("flat",), trials=2, tasks=SHORT, progress=False)
        assert len(calls) == 1  # other settings (scenes): simulated
    finally:
        hw.run_task = real


def test_grass_success_is_survival_while_tracking():
    task = replace(TASKS["grass"], time_limit_s=LIMIT, swap_s=0.2)
    stand = run_task(_zero, task, trials=3)
    assert list(stand.columns) == list(TRIAL_COLUMNS)
    # standing still survives but does not track: not a success
    assert not stand["fell"].any() and not stand["success"].any()
    lenient = run_task(_zero, replace(task, min_track_fraction=0.0), trials=3)
    assert lenient["success"].all()
    assert np.allclose(stand["time_s"], LIMIT)  # time-to-live capped at the limit
    assert stand["distance_m"].between(0, 0.5).all()  # sways from its random initial velocity
    flail = run_task(_flail, replace(task, time_limit_s=2.0), trials=3)
    assert flail["fell"].all() and not flail["success"].any()
    assert (flail["time_s"] < 2.0).all()  # a fall ends the trial early
    # the split by time since the spawn, from the simulated trials: a fall at ttl <= 1 s is
    # a spawn fall, a later one a walking fall, and every fall is exactly one of the two
    early = flail["ttl_s"] <= hardware.SPAWN_S
    assert (flail["spawn_fall"] == (flail["fell"] & early)).all()
    assert (flail["walk_fall"] == (flail["fell"] & ~early)).all()
    assert not stand["spawn_fall"].any() and not stand["walk_fall"].any()


def test_falls_split_by_time_since_the_spawn_in_table_and_comparisons():
    # 8 trials, the pattern of 4 twice: PPO falls at 0.5 s in trials 0-1 (spawn) and at 3 s
    # in trial 2 (walking); alpha=0.05 never falls at the spawn but falls at 3 s in trials 2-3
    rows = []
    for pol, ttl, fell in (
        ("PPO", [0.5, 0.5, 3.0, 10.0], [True, True, True, False]),
        ("alpha=0.05", [10.0, 10.0, 3.0, 3.0], [False, False, True, True]),
    ):
        for i in range(8):
            f, t = fell[i % 4], ttl[i % 4]
            rows.append(
                {"policy": pol, "seed": 0, "trial": i, "scene": "grass", "success": not f,
                 "fell": f, "time_s": t, "completion_s": np.nan, "ttl_s": t,
                 "reward_per_s": 1.0, "distance_m": 1.0}
            )  # fmt: skip
    t = hardware.hardware_table(pd.DataFrame(rows)).set_index("policy")
    assert t.loc["PPO", "spawn_fall_pct"] == 50.0 and t.loc["PPO", "walk_fall_pct"] == 50.0
    assert t.loc["alpha=0.05", "spawn_fall_pct"] == 0.0
    assert t.loc["alpha=0.05", "walk_fall_pct"] == 50.0
    c = hardware.hardware_comparisons(pd.DataFrame(rows), n_boot=300).set_index("quantity")
    sp = c.loc["falls in the first 1 s"]
    # fewer falls is better: the verdict reads the sign the other way round from success
    assert sp["difference"] == pytest.approx(-0.5) and sp["verdict"] == "alpha=0.05 better"
    assert sp["lo"] >= -1.0 and sp["hi"] <= 1.0


def test_ramp_completion_time(monkeypatch):
    # move the finish line behind the start: every standing trial completes at once
    monkeypatch.setattr(hardware, "_ramp_end", lambda env: -1.0)
    df = run_task(_zero, replace(TASKS["ramp"], time_limit_s=LIMIT), trials=2)
    assert df["success"].all()
    assert np.allclose(df["time_s"], 0.02)  # one control step
    assert np.allclose(df["completion_s"], 0.02) and np.allclose(df["ttl_s"], 0.02)
    assert (df["reward_per_s"] >= 0).all()


def test_completion_time_is_over_successes_only():
    # two successes at 10 s and 12 s, one fall at 3 s: completion 11 s (n=2), TTL over all
    trials = pd.DataFrame(
        {
            "policy": "PPO",
            "seed": 0,
            "trial": [0, 1, 2],
            "scene": "ramp",
            "success": [True, True, False],
            "fell": [False, False, True],
            "time_s": [10.0, 12.0, 3.0],
            "completion_s": [10.0, 12.0, np.nan],
            "ttl_s": [10.0, 12.0, 3.0],
            "reward_per_s": [1.0, 1.0, 0.5],
            "distance_m": [5.0, 5.0, 1.0],
        }
    )
    row = hardware.hardware_table(trials).iloc[0]
    assert row["time_s"] == pytest.approx(11.0) and row["time_n"] == 2
    assert row["time_s_std"] == pytest.approx(1.0)
    assert row["ttl_s"] == pytest.approx(25.0 / 3)
    assert row["successes"] == 2


def test_comparisons_are_paired_by_trial():
    # B is A minus 0.1 reward/s on every trial, trials differ a lot: the paired interval is
    # tight around -0.1 (an unpaired one would straddle 0)
    rng = np.random.default_rng(0)
    base = rng.normal(1.0, 0.5, size=15)
    rows = []
    for pol, shift in (("PPO", 0.0), ("alpha=0.05", -0.1)):
        for i, b in enumerate(base):
            rows.append(
                {"policy": pol, "seed": 0, "trial": i, "scene": "flat", "success": True,
                 "ttl_s": 10.0, "reward_per_s": b + shift}
            )  # fmt: skip
    c = hardware.hardware_comparisons(pd.DataFrame(rows), n_boot=500)
    r = c[c["quantity"] == "reward/s"].iloc[0]
    assert r["difference"] == pytest.approx(-0.1)
    assert r["lo"] == pytest.approx(-0.1) and r["hi"] == pytest.approx(-0.1)
    assert r["verdict"] == "PPO better"
    s = c[c["quantity"] == "success"].iloc[0]
    assert s["difference"] == 0.0 and s["verdict"] == "tie"


def test_share_and_time_intervals_stay_in_range_with_two_seeds():
    """Two seeds that disagree (one never succeeds, one always does): the share difference's
    interval stays within [-1, 1] and the time-to-live difference's within +- the time limit;
    without the limit only the share is bounded."""
    rows = []
    for i in range(15):
        for s in (0, 1):
            rows.append(
                {
                    "policy": "alpha=0.25",
                    "seed": s,
                    "trial": i,
                    "scene": "ramp",
                    "success": bool(s),
                    "ttl_s": 30.0 * s,
                    "reward_per_s": 1.0 + s,
                }
            )
        rows.append({"policy": "PPO", "seed": 0, "trial": i, "scene": "ramp", "success": i < 5,
                     "ttl_s": 10.0, "reward_per_s": 1.0})  # fmt: skip
    df = pd.DataFrame(rows)
    c = hardware.hardware_comparisons(df, n_boot=2000, limits={"ramp": 30.0}).set_index("quantity")
    assert -1.0 <= c.loc["success", "lo"] <= c.loc["success", "hi"] <= 1.0
    assert c.loc["success", "lo"] == -1.0 and c.loc["success", "hi"] == 1.0  # cut, not narrowed
    assert c.loc["time-to-live (s)", "lo"] >= -30.0 and c.loc["time-to-live (s)", "hi"] <= 30.0
    assert c.loc["success", "verdict"] == "tie"
    free = hardware.hardware_comparisons(df, n_boot=2000)
    free = free[free["seed"] == "all"].set_index("quantity")
    assert free.loc["time-to-live (s)", "hi"] > 30.0 and free.loc["success", "hi"] == 1.0


def test_each_training_seed_is_compared_beside_the_pooled_difference():
    """Two seeds of each: the pooled share difference ties (1-dof seed term), each seed's own
    paired difference is printed with its own interval, and the report has both tables."""
    rows = []
    for i in range(30):
        for pol, shares in (("alpha=0.75", (0.6, 0.4)), ("PPO", (0.1, 0.0))):
            for s, share in enumerate(shares):
                ok = (i + 0.5) / 30 < share
                rows.append({"policy": pol, "seed": s, "trial": i, "scene": "ramp",
                             "success": ok, "ttl_s": 30.0 if ok else 5.0, "time_s": 30.0,
                             "completion_s": 20.0 if ok else float("nan"), "distance_m": 1.0,
                             "reward_per_s": 1.0})  # fmt: skip
    c = hardware.hardware_comparisons(pd.DataFrame(rows), n_boot=1000, limits={"ramp": 30.0})
    succ = c[c["quantity"] == "success"].set_index("seed")
    assert list(succ.index) == ["all", 0, 1]
    assert succ.loc["all", "difference"] == pytest.approx(0.45)
    assert succ.loc[0, "difference"] == pytest.approx(0.5)
    assert succ.loc[1, "difference"] == pytest.approx(0.4)
    assert succ.loc[0, "lo"] > 0 and succ.loc[1, "lo"] > 0  # each seed: alpha=0.75 ahead
    table = hardware.hardware_table(pd.DataFrame(rows))
    md = hardware.hardware_markdown(table, 30, "fast", None, c)
    assert "## Paired differences against PPO" in md and "### Each training seed" in md
    assert "| ramp | alpha=0.75 | 1 | 0.40 [" in md
    one = hardware.hardware_comparisons(pd.DataFrame(rows).query("seed == 0"), n_boot=200)
    assert set(one["seed"]) == {"all"}


def test_tasks_are_validated(family, tmp_path):
    with pytest.raises(ValueError, match="unknown hardware scene"):
        HardwareTask("moon", speed=0.5, time_limit_s=1.0)
    with pytest.raises(ValueError, match="course_m"):
        HardwareTask("flat", speed=0.5, time_limit_s=1.0)
    with pytest.raises(ValueError, match="unknown hardware scene 'moon'"):
        run_hardware([family["ppo"]], tmp_path, scenes=("moon",), progress=False)
    with pytest.raises(ValueError, match="trials"):
        run_task(_zero, SHORT["flat"], trials=0)
