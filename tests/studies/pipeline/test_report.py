"""Claim checks: symmetric (a tie is a tie whichever policy the paper names), with
intervals, nothing undefined dropped."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest

from riskloco.studies.pipeline.report import (
    HOLDS,
    NOT,
    PARTLY,
    bandit_claims,
    claim_checks,
    combine,
    hardware_claims,
    robustness_claims,
    training_claims,
    write_report,
)


def _eps(spec: dict[str, dict[str, float]], worlds: int = 30, per: int = 4, seed: int = 0):
    """spec[scenario][policy] = offset; each world has a large shared level."""
    rng = np.random.default_rng(seed)
    rows = []
    for scen, pols in spec.items():
        level = rng.normal(2.0, 0.5, size=(worlds, 1)) + rng.normal(0, 0.02, size=(worlds, per))
        for pol, off in pols.items():
            x = np.maximum(level + off, 0.01)
            for w in range(worlds):
                for e in range(per):
                    rows.append(
                        {"policy": pol, "seed": 0, "scenario": scen, "world": w,
                         "return": x[w, e], "terminated": False}
                    )  # fmt: skip
    return pd.DataFrame(rows)


def _verdict(table, claim_part):
    rows = table[table["claim (paper)"].str.contains(claim_part, regex=False)]
    assert len(rows) == 1, (claim_part, table["claim (paper)"].tolist())
    return rows.iloc[0]["verdict"]


def test_a_tie_is_a_tie_whichever_policy_is_named():
    three = {"alpha=0.05": 0.0, "alpha=0.25": 0.0, "PPO": 0.0}
    spec = {s: dict(three) for s in ("friction", "jitter", "gain", "incline")}
    spec["jitter"]["alpha=0.25"] = 0.3  # the named one clearly ahead: holds
    spec["incline"]["alpha=0.05"] = 0.3  # another one ahead of the named PPO: does not hold
    t = robustness_claims(_eps(spec), n_boot=400)
    assert _verdict(t, "friction: alpha=0.25 performs best") == PARTLY  # three-way tie
    assert _verdict(t, "gain: PPO performs best") == PARTLY  # the same tie, PPO named
    assert _verdict(t, "jitter: alpha=0.25 performs best") == HOLDS
    assert _verdict(t, "incline: PPO performs best") == NOT
    assert _verdict(t, "no policy is best in every scenario") == HOLDS  # jitter vs incline


def test_robustness_beats_and_nearly_twice_carry_intervals():
    spec = {
        "brownian": {"alpha=0.05": 2.5, "PPO": 0.0},  # ~2.25x PPO: nearly twice, beats
        "delay": {"alpha=0.05": 0.0, "PPO": 0.0},  # tie
        "rough": {"alpha=0.05": -0.4, "PPO": 0.0},  # PPO ahead
        "push": {"alpha=0.05": 0.3, "PPO": 0.0},
    }
    t = robustness_claims(_eps(spec), n_boot=400)
    assert _verdict(t, "brownian: alpha=0.05 beats PPO") == HOLDS
    assert _verdict(t, "delay: alpha=0.05 beats PPO") == NOT  # a tie does not count
    assert _verdict(t, "rough: alpha=0.05 beats PPO") == NOT
    assert _verdict(t, "all four") == PARTLY
    assert _verdict(t, "brownian: alpha=0.05 has nearly twice") == HOLDS
    assert _verdict(t, "delay: alpha=0.05 has nearly twice") == NOT
    assert _verdict(t, "in Brownian or Delay") == HOLDS
    row = t[t["claim (paper)"].str.startswith("brownian: alpha=0.05 has")].iloc[0]
    assert "[" in row["measured effect (95% CI)"]  # the ratio has an interval
    row = t[t["claim (paper)"].str.startswith("delay: alpha=0.05 beats")].iloc[0]
    assert "tie" in row["measured effect (95% CI)"]


def test_an_undefined_ratio_is_said_not_dropped():
    spec = {"brownian": {"alpha=0.05": 0.0, "PPO": -10.0}}  # PPO's returns clip to 0.01
    e = _eps(spec)
    e.loc[e["policy"] == "PPO", "return"] = 0.0
    t = robustness_claims(e, n_boot=100)
    row = t[t["claim (paper)"].str.startswith("brownian: alpha=0.05 has")].iloc[0]
    assert "undefined" in row["measured effect (95% CI)"]
    assert row["verdict"] == "n/a (no data)"


def test_training_claims_use_welch_over_seeds():
    rows = []
    for algo, early, final in (("ppo", 1.0, 3.0), ("cvar-ppo", 0.5, 3.0), ("cppo", 1.0, 3.0)):
        for seed in range(3):
            for i, x in enumerate(np.linspace(0, 1, 41)):
                y = early + (final - early) * min(1.0, 2 * x) + 0.01 * seed
                rows.append({"algo": algo, "seed": seed, "env_steps": i * 1000, "mean_return": y})
    t = training_claims(pd.DataFrame(rows))
    assert _verdict(t, "CVaR-PPO learns more slowly than PPO at first") == HOLDS
    assert _verdict(t, "CVaR-PPO ends close to PPO") == HOLDS
    assert _verdict(t, "cppo learns more slowly") == NOT  # same early curve: a tie
    one = pd.DataFrame(rows)
    one = one[one["seed"] == 0]
    t1 = training_claims(one)
    assert "needs >= 2 seeds" in t1.iloc[0]["measured effect (95% CI)"]


def test_bandit_claims():
    arm = pd.DataFrame(
        {
            "scene": "flat",
            "policy": ["alpha=0.05", "alpha=0.25", "PPO"],
            "arm": [0, 1, 2],
            "mean": [1.0, 1.5, 1.52],
            "lo": [0.9, 1.4, 1.42],
            "hi": [1.1, 1.6, 1.62],
            "in_best_set": [False, True, True],
        }
    )
    prob = pd.DataFrame(
        {"scene": "flat", "policy": ["alpha=0.05", "alpha=0.25", "PPO"],
         "50": [0.1, 0.3, 0.6], "50_lo": [0.0, 0.1, 0.45], "50_hi": [0.2, 0.5, 0.75]}
    )  # fmt: skip
    reg = pd.DataFrame(
        {"scene": ["flat"], "step": [50], "mean": [3.0], "lo": [1.0], "hi": [5.0],
         "selection_mean": [1.0], "selection_lo": [0.5], "selection_hi": [1.5],
         "uniform_selection": [2.0]}
    )  # fmt: skip
    t = bandit_claims(arm, prob, reg)
    assert _verdict(t, "flat: the best arm is PPO") == PARTLY  # tied with alpha=0.25
    # the tied pair: 0.9 > 2/3 but a sum of shares has no interval here, so it is not shown
    assert _verdict(t, "prefer the best arm") == NOT
    assert _verdict(t, "ramp: best arm") == "n/a (no data)"
    alone = arm.assign(in_best_set=[False, False, True])
    t = bandit_claims(alone, prob, reg)
    assert _verdict(t, "flat: the best arm is PPO") == HOLDS
    assert _verdict(t, "prefer the best arm") == HOLDS  # PPO's share 0.6 [0.45, 0.75] > 1/3
    tie = prob.assign(**{"50_lo": [0.0, 0.1, 0.30]})  # PPO 0.6 [0.30, 0.75]: reaches 1/3
    assert _verdict(bandit_claims(alone, tie, reg), "prefer the best arm") == NOT  # a tie
    t = bandit_claims(arm.assign(in_best_set=True), prob, reg)
    assert _verdict(t, "prefer the best arm") == "n/a (no data)"  # all tied: nothing to prefer
    row = t[t["claim (paper)"].str.contains("prefer")].iloc[0]
    assert "every arm is tied" in row["measured effect (95% CI)"]


def test_combine():
    assert combine([HOLDS, HOLDS]) == HOLDS
    assert combine([NOT, NOT]) == NOT
    assert combine([HOLDS, NOT]) == PARTLY
    assert combine(["n/a (no data)"]) == "n/a (no data)"


def test_write_report_with_claims(tmp_path):
    (tmp_path / "robustness").mkdir()
    _eps({"brownian": {"alpha=0.05": 1.0, "PPO": 0.0}}).to_csv(
        tmp_path / "robustness" / "robustness_episodes.csv", index=False
    )
    path = write_report(tmp_path, SimpleNamespace(name="smoke"))
    md = path.read_text()
    assert "## Checks of the paper's claims" in md and "brownian: alpha=0.05 beats PPO" in md
    claims = pd.read_csv(tmp_path / "claims.csv")
    assert {"finding", "verdict"} <= set(claims.columns)
    assert "_(missing: training.md)_" in md


@pytest.mark.parametrize("named", ["alpha=0.25", "PPO"])
def test_symmetry_two_policies(named):
    t = robustness_claims(
        _eps(
            {"friction": {"alpha=0.25": 0.0, "PPO": 0.0}, "gain": {"alpha=0.25": 0.0, "PPO": 0.0}}
        ),
        n_boot=300,
    )
    scen = "friction" if named == "alpha=0.25" else "gain"
    assert _verdict(t, f"{scen}: {named} performs best") == PARTLY


def test_per_seed_effects_beside_the_pooled_one():
    """With two seeds per member the claim row also gives each seed's paired difference, so
    seeds that agree in direction are visible even when the pooled interval (its seed term
    has one degree of freedom) is a tie; one seed: no per-seed text."""
    spec = {"push": {"alpha=0.05": 0.3, "PPO": 0.0}}
    one = robustness_claims(_eps(spec), n_boot=200)
    two = pd.concat([_eps(spec, seed=0), _eps(spec, seed=1).assign(seed=1)], ignore_index=True)
    t = robustness_claims(two, n_boot=200)
    txt = t[t["claim (paper)"].str.startswith("push: alpha=0.05 beats")].iloc[0][
        "measured effect (95% CI)"
    ]
    assert "(tie)" in txt  # pooled over 2 seeds: the seed term makes it a tie
    assert "per seed: seed 0: mean 0.300 [0.300" in txt and "seed 1: mean 0.300 [0.300" in txt
    row1 = one[one["claim (paper)"].str.startswith("push: alpha=0.05 beats")].iloc[0]
    assert "per seed" not in row1["measured effect (95% CI)"]


def _trials(spec: dict[str, dict[str, list[float]]], n: int = 30) -> pd.DataFrame:
    """spec[scene][policy] = per-seed success shares; trial i succeeds when its shared world
    difficulty u_i (the same for every policy) is below the share. Success gives a full
    time-to-live; completion takes 12 s plus the difficulty."""
    u = (np.arange(n) + 0.5) / n
    limit = {"flat": 40.0, "ramp": 30.0, "grass": 80.0}
    rows = []
    for scene, pols in spec.items():
        for pol, shares in pols.items():
            for s, share in enumerate(shares):
                ok = u < share
                for i in range(n):
                    rows.append(
                        {"policy": pol, "seed": s, "trial": i, "scene": scene,
                         "success": bool(ok[i]),
                         "completion_s": 12.0 + u[i] if ok[i] else float("nan"),
                         "ttl_s": limit[scene] if ok[i] else limit[scene] * u[i] * share,
                         "reward_per_s": 1.0 + share}
                    )  # fmt: skip
    return pd.DataFrame(rows)


def test_hardware_claims_best_set_rule_and_symmetry():
    """The paper's ramp finding (alpha=0.25 succeeds most, PPO least) holds when the data
    show it beyond the intervals, does not hold when the data show the reverse, and is only
    partly there when the three policies tie; shares' intervals stay in [-1, 1]."""
    lim = {"flat": 40.0, "ramp": 30.0, "grass": 80.0}
    paper = _trials({"ramp": {"alpha=0.05": [0.4], "alpha=0.25": [0.85], "PPO": [0.15]}})
    t = hardware_claims(paper, "fast", lim, n_boot=500)
    assert _verdict(t, "ramp: alpha=0.25 has the highest success rate") == HOLDS
    assert _verdict(t, "ramp: PPO has the lowest success rate") == HOLDS
    assert _verdict(t, "grass: alpha=0.05 has the best success rate") == "n/a (no data)"
    rev = _trials({"ramp": {"alpha=0.05": [0.4], "alpha=0.25": [0.15], "PPO": [0.85]}})
    t = hardware_claims(rev, "fast", lim, n_boot=500)
    assert _verdict(t, "ramp: alpha=0.25 has the highest success rate") == NOT
    assert _verdict(t, "ramp: PPO has the lowest success rate") == NOT
    tie = _trials({"ramp": {"alpha=0.05": [0.5], "alpha=0.25": [0.5], "PPO": [0.5]}})
    t = hardware_claims(tie, "fast", lim, n_boot=500)
    assert _verdict(t, "ramp: alpha=0.25 has the highest success rate") == PARTLY
    assert _verdict(t, "ramp: PPO has the lowest success rate") == PARTLY
    # only the paper's three policies take part
    extra = pd.concat([paper, _trials({"ramp": {"alpha=0.75": [1.0]}})], ignore_index=True)
    t = hardware_claims(extra, "fast", lim, n_boot=500)
    assert _verdict(t, "ramp: alpha=0.25 has the highest success rate") == HOLDS
    assert "alpha=0.75" not in " ".join(t["measured effect (95% CI)"])


def test_hardware_claims_per_seed_and_bounded_intervals():
    """Two seeds that agree in direction: the pooled share interval (seed term with 1 dof)
    is cut to [-1, 1] and ties, each seed's own paired difference is printed beside it."""
    two = _trials({"grass": {"alpha=0.05": [0.9, 0.6], "alpha=0.25": [0.3, 0.2],
                             "PPO": [0.25, 0.35]}})  # fmt: skip
    t = hardware_claims(two, "accurate", {"grass": 80.0}, n_boot=1000)
    row = t[t["claim (paper)"] == "grass: alpha=0.05 has the best success rate"].iloc[0]
    assert row["finding"] == "hardware (accurate)"
    txt = row["measured effect (95% CI)"]
    # shares 27/30 and 18/30 against 7/30 and 10/30: each seed's own difference is clear
    assert "alpha=0.05 - PPO 0.47 [-1.00, 1.00] (tie)" in txt
    per = txt.split("alpha=0.05 - PPO ")[1].split("[per seed: ")[1]
    for s, d in (("0", "0.67"), ("1", "0.27")):
        part = per.split(f"seed {s}: ")[1]
        assert part.startswith(f"{d} [")
        assert float(part.split("[")[1].split(",")[0]) > 0.0  # above 0 beyond its interval
    pooled = txt.split("alpha=0.05 - PPO ")[1].split(" (")[0]
    lo, hi = (float(x) for x in pooled.split("[")[1].rstrip("]").split(", "))
    assert -1.0 <= lo <= hi <= 1.0
    ttl = t[t["claim (paper)"] == "grass: alpha=0.05 has the longest time-to-live"].iloc[0]
    for part in ttl["measured effect (95% CI)"].split("[")[1:]:
        if "," in part.split("]")[0]:
            a, b = (float(x) for x in part.split("]")[0].split(", "))
            assert -80.0 <= a <= b <= 80.0


def test_hardware_completion_time_on_trials_all_completed(tmp_path):
    """Flat: completion times exist only for completed trials, so "PPO is the fastest" is
    compared on the trials every policy and seed completed; claim_checks reads the hardware
    study's trial tables of both contact variants."""
    df = _trials({"flat": {"alpha=0.05": [0.9], "alpha=0.25": [1.0], "PPO": [1.0]}})
    df.loc[df["policy"] == "PPO", "completion_s"] -= 1.0  # PPO one second faster everywhere
    t = hardware_claims(df, "fast", {"flat": 40.0}, n_boot=300)
    row = t[t["claim (paper)"] == "flat: PPO is the fastest"].iloc[0]
    assert (
        row["verdict"] == HOLDS
        and "on the 27 trials every policy and seed completed" in (row["measured effect (95% CI)"])
    )
    (tmp_path / "hardware").mkdir()
    df.to_csv(tmp_path / "hardware" / "hardware_trials_fast.csv", index=False)
    df.to_csv(tmp_path / "hardware" / "hardware_trials_accurate.csv", index=False)
    checks = claim_checks(tmp_path, hardware_limits={"flat": 40.0})
    assert set(checks["finding"]) == {"hardware (fast)", "hardware (accurate)"}
    assert _verdict(checks[checks["finding"] == "hardware (accurate)"], "PPO is the fastest") == (
        HOLDS
    )
