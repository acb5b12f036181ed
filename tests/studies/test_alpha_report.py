"""The alpha study's report (riskloco.studies.alpha_report): the decision it writes follows
the pre-registered rule (Holm and the direction), states power where a test does not hold,
and the report gives the one-sided bound, spawn falls with intervals and every seed's walk."""

from __future__ import annotations

import pandas as pd
import pytest

from riskloco.studies import alpha_study as A
from riskloco.studies.alpha_report import decision, report
from riskloco.studies.core.configs import AlphaStudy


def _tables(build, knob: float, seeds: int = 5):
    """Metrics and tests where alpha 0.05 falls ``knob`` (a fraction) more than alpha 1 in
    every shifted world, with a little seed noise; PPO as alpha 1."""
    falls = {}
    for s in range(seeds):
        jitter = 0.01 * ((s * 7) % 3 - 1)
        falls[("ppo", s)] = 0.30 + 0.02 * s
        falls[("alpha-dppo@1", s)] = 0.30 + 0.02 * s
        falls[("alpha-dppo@0.25", s)] = 0.30 + 0.02 * s + jitter
        falls[("alpha-dppo@0.05", s)] = 0.30 + 0.02 * s + knob + jitter
    m = A.per_policy_metrics(build(falls))
    return m, A.primary_tests(m)


def test_the_decision_follows_holm_and_the_direction(fall_episodes):
    _, holds = _tables(fall_episodes, -0.10)
    text = "\n".join(decision(holds, 10, 10))
    assert "**Primary 1 holds**" in text and "Amendment 5's family ships" in text
    assert "Provisional" not in text
    _, other_way = _tables(fall_episodes, +0.10)
    text = "\n".join(decision(other_way, 10, 10))
    assert "rejected the other way" in text and "Nothing ships" in text
    _, null = _tables(fall_episodes, 0.0)
    text = "\n".join(decision(null, 6, 10))
    assert "**Primary 1 does not hold**" in text and "Nothing ships" in text
    assert "Provisional: 6 of 10 runs finished" in text
    # the power it had: detectable_effect at the observed per-seed sd and seed count
    p1 = null.set_index("test").loc["primary 1: knob"]
    d = A.detectable_effect(float(p1["sd"]), int(p1["n"]))
    assert f"smallest difference it detects with 80% power is {100 * d:.2f} pts" in text


def test_the_report_gives_the_one_sided_bound_spawn_intervals_and_every_seeds_walk(
    fall_episodes,
):
    m, tests = _tables(fall_episodes, -0.10, seeds=3)
    walk = pd.DataFrame(
        [
            {
                "policy": p,
                "seed": s,
                "tracking_error": 0.2,
                "survival": 0.9,
                "mean_return": 30.0,
                "episodes": 64,
                "speed": 0.5 + 0.1 * s,
            }
            for p in ("ppo", "alpha-dppo@0.05")
            for s in range(3)
        ]  # fmt: skip
    )
    cvar = pd.DataFrame({"policy": ["ppo"], "part": ["push"], "episodes": [384], "cvar_0.1": [1.0]})
    cfg = AlphaStudy(seeds=3, steps=1000)
    text = report(cfg, tests, m, cvar, walk, ["ppo_robust_s0"], 6)
    ni = tests.set_index("test").loc["non-inferiority: nominal return"]
    assert f"one-sided 95% lower bound {ni['lo_one']:+.2f}" in text
    assert "## Spawn falls" in text
    spawn = [ln for ln in text.splitlines() if ln.startswith("| alpha-dppo@0.05 | 3 |")]
    assert len(spawn) == 1 and spawn[0].count("[") == 2  # an interval in both columns
    assert "| alpha-dppo@0.05 | 2 | 0.7 |" in text  # every seed's speed
    assert "| alpha-dppo@0.05 | mean | 0.6 |" in text
    assert "384 episodes per cell" in text
    assert "## Decision (item 8)" in text and "Provisional: 1 of 6 runs" in text
    # which alphas differ in what: every level against alpha 1 and PPO, falls in points
    assert "## Which alphas differ in what" in text
    lines = text.splitlines()
    row = next(ln for ln in lines if ln.startswith("| alpha-dppo@0.05 - alpha-dppo@1 |"))
    header = next(ln for ln in lines if ln.startswith("| a - b | seeds |"))
    assert header.split(" | ")[2] == "shifted falls (pts)" and "speed (m/s)" in header
    assert row.split(" | ")[1:3] == ["3", "-10.00 [-10.00, -10.00]"]
    assert row.endswith(
        "| - | - |"
    )  # no walk of alpha 1: its speed and tracking not paired  # 20 worlds: no jitter left


def test_a_decision_without_estimates_decides_nothing():
    empty = pd.DataFrame(
        [
            {
                "test": "primary 1: knob",
                "mean": float("nan"),
                "lo": float("nan"),
                "hi": float("nan"),
                "p": float("nan"),
                "holm_reject": False,
                "n": 0.0,
                "sd": float("nan"),
            }
        ]  # fmt: skip
    )
    assert "nothing is decided" in "\n".join(decision(empty, 0, 10))
    with pytest.raises(KeyError):
        decision(empty.drop(columns="holm_reject").assign(mean=-1.0), 10, 10)


def test_the_per_world_table_shows_where_a_difference_comes_from(fall_episodes):
    """Alpha 0.05 falls less than alpha 1 only under pushes: the push row carries the whole
    difference, with an interval below 0, and every other world's contrast is 0."""
    from riskloco.studies.alpha_report import per_world_lines

    falls = {(p, s): 0.2 + 0.05 * s for p in ("ppo", "alpha-dppo@0.05", "alpha-dppo@1",
                                              "alpha-dppo@0.25") for s in range(3)}  # fmt: skip
    eps = fall_episodes(falls)
    # under pushes alpha 0.05 falls in 0, 2 and 2 of 20 worlds at seeds 0-2 (alpha 1: 4, 5, 6)
    push = (eps["policy"] == "alpha-dppo@0.05") & (eps["part"] == "push")
    keep = {0: 0, 1: 2, 2: 2}
    eps.loc[push, "terminated"] = eps.loc[push, "world"] < eps.loc[push, "seed"].map(keep)
    lines = per_world_lines(A.per_policy_metrics(eps))
    text = "\n".join(lines)
    assert "exploratory, not pre-registered" in text
    assert lines[4].endswith("| alpha-dppo@0.05 - alpha-dppo@1 | alpha-dppo@0.25 - ppo |")
    rows = {ln.split(" | ")[0].lstrip("| "): ln.strip(" |").split(" | ") for ln in lines[6:]}
    assert set(rows) == {"nominal", *A.SHIFTED_WORLDS}
    cols = lines[4].strip(" |").split(" | ")
    row = dict(zip(cols, rows["push"], strict=True))
    assert row["alpha-dppo@0.05"] == "6.7" and row["alpha-dppo@1"] == "25.0"
    d, lo, hi = (float(x.strip("[],")) for x in row["alpha-dppo@0.05 - alpha-dppo@1"].split())
    assert d == pytest.approx(-18.3) and lo < hi < 0  # -20, -15, -20 points per seed
    assert row["alpha-dppo@0.25 - ppo"] == "+0.0 [+0.0, +0.0]"  # the same falls every seed
    gain = dict(zip(cols, rows["gain"], strict=True))
    assert (
        gain["alpha-dppo@0.05 - alpha-dppo@1"].startswith("+0.0 ")
        and gain["alpha-dppo@1"] == "25.0"
    )
    assert dict(zip(cols, rows["nominal"], strict=True))["ppo"] == "0.0"
