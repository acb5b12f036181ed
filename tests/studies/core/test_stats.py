"""Paired statistics: the weighted CVaR, the cluster bootstrap over shared worlds, the seed
term, ratios and best sets."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
import torch

from riskloco.rl.risk import cvar
from riskloco.studies.core.stats import (
    fmt_ci,
    metric_value,
    paired_markdown,
    paired_table,
    replicate,
    weighted_cvar,
    welch_interval,
)


def _episodes(values: dict[str, np.ndarray], seeds: dict[str, int] | None = None, fell=None):
    """values[policy]: [worlds, episodes per world] returns (all seeds share them unless a
    policy maps to a [seeds, worlds, eps] array)."""
    rows = []
    for pol, v in values.items():
        v = np.asarray(v, dtype=float)
        if v.ndim == 2:
            v = v[None]
        for s in range(v.shape[0]):
            for w in range(v.shape[1]):
                for e in range(v.shape[2]):
                    rows.append(
                        {
                            "policy": pol,
                            "seed": s,
                            "scenario": "x",
                            "world": w,
                            "return": v[s, w, e],
                            "terminated": bool(fell(pol, w, e)) if fell else False,
                        }
                    )
    return pd.DataFrame(rows)


def test_weighted_cvar_matches_the_training_estimator():
    rng = np.random.default_rng(0)
    for n in (1, 2, 7, 50):
        x = rng.normal(size=n)
        for a in (0.05, 0.1, 0.25, 0.5, 1.0):
            ref = float(cvar(torch.tensor(x), a))
            assert metric_value(x, np.zeros(n), f"cvar_{a:g}") == pytest.approx(ref, abs=1e-12)
    # integer weights = repeated samples
    x = np.sort(rng.normal(size=6))
    w = np.array([[2.0, 0.0, 1.0, 3.0, 0.0, 1.0]])
    rep = np.repeat(x, w[0].astype(int))
    assert weighted_cvar(x, w, 0.3)[0] == pytest.approx(float(cvar(torch.tensor(rep), 0.3)))
    assert math.isnan(weighted_cvar(x, np.zeros((1, 6)), 0.3)[0])


def test_shared_world_noise_cancels_in_the_paired_difference():
    # every world has a large common offset; B = A - 0.05 in every episode. Paired by world
    # the difference is exactly -0.05 in every replicate; the marginal intervals are wide.
    rng = np.random.default_rng(1)
    world = rng.normal(0.0, 1.0, size=(40, 1)) + rng.normal(0, 0.01, size=(40, 5))
    eps = _episodes({"PPO": world, "alpha=0.05": world - 0.05})
    reps = replicate(eps, ["mean", "cvar_0.25"], n_boot=400)
    assert reps.paired and reps.worlds == 40 and reps.seeds == {"alpha=0.05": 1, "PPO": 1}
    c = reps.compare("mean", "alpha=0.05", "PPO")
    assert c.estimate == pytest.approx(-0.05)
    assert c.lo == pytest.approx(-0.05) and c.hi == pytest.approx(-0.05)
    assert c.sign == -1
    lo, hi = reps.interval("mean", "PPO")
    assert hi - lo > 0.3  # the world spread, which the difference does not see
    # the same data without world ids: unpaired, the difference is a tie
    unpaired = replicate(eps.drop(columns="world"), ["mean"], n_boot=400)
    assert not unpaired.paired
    assert unpaired.compare("mean", "alpha=0.05", "PPO").sign == 0


def test_one_seed_interval_resamples_worlds_not_episodes():
    # 10 worlds, 20 identical episodes each: the episodes carry 10 values' worth of
    # information; an episode bootstrap would give an interval ~sqrt(20) times narrower
    rng = np.random.default_rng(2)
    w = np.repeat(rng.normal(size=(10, 1)), 20, axis=1)
    eps = _episodes({"PPO": w})
    lo, hi = replicate(eps, ["mean"], n_boot=2000).interval("mean", "PPO")
    se = w[:, 0].std(ddof=0) / math.sqrt(10)
    assert (hi - lo) / 2 == pytest.approx(1.96 * se, rel=0.25)
    lo_e, hi_e = replicate(eps.drop(columns="world"), ["mean"], n_boot=2000).interval("mean", "PPO")
    assert (hi_e - lo_e) < 0.5 * (hi - lo)


def test_seed_term_widens_intervals_with_few_seeds():
    base = np.zeros((20, 3))
    # two seeds of A at +1 and -1 around 0 on identical worlds: the world part is 0, so the
    # interval comes from the seed term alone: s / sqrt(2) * t_1 quantiles (s = sqrt(2))
    a = np.stack([base + 1.0, base - 1.0])
    eps = _episodes({"alpha=0.25": a, "PPO": base})
    reps = replicate(eps, ["mean"], n_boot=20000, seed=3)
    assert reps.seeds["alpha=0.25"] == 2
    lo, hi = reps.interval("mean", "alpha=0.25")
    assert hi == pytest.approx(12.706, rel=0.15) and lo == pytest.approx(-12.706, rel=0.15)
    c = reps.compare("mean", "alpha=0.25", "PPO")
    assert c.sign == 0 and c.seeds_a == 2 and c.seeds_b == 1
    # without the seed term only the (zero) world part is left
    assert replicate(eps, ["mean"], n_boot=200, seed_term=False).interval("mean", "alpha=0.25") == (
        0.0,
        0.0,
    )


def test_ratio_and_its_undefined_cases():
    rng = np.random.default_rng(4)
    w = rng.uniform(1.0, 2.0, size=(30, 4))
    eps = _episodes({"alpha=0.05": 2.0 * w, "PPO": w})
    reps = replicate(eps, ["mean"], n_boot=300)
    r = reps.ratio("mean", "alpha=0.05", "PPO", threshold=1.7)
    assert r.estimate == pytest.approx(2.0) and r.lo == pytest.approx(2.0)
    assert r.sign == 1 and r.kind == "ratio"
    zero = _episodes({"alpha=0.05": w, "PPO": 0.0 * w})
    rz = replicate(zero, ["mean"], n_boot=50).ratio("mean", "alpha=0.05", "PPO")
    assert math.isnan(rz.estimate) and "undefined" in rz.note and rz.sign == 0
    assert "undefined" in rz.text()


def test_best_set_is_symmetric_about_ties():
    rng = np.random.default_rng(5)
    w = rng.normal(0.0, 1.0, size=(30, 1)) + rng.normal(0, 0.3, size=(30, 4))
    noise = rng.normal(0, 0.3, size=(30, 4))
    eps = _episodes({"alpha=0.05": w + 1.0, "alpha=0.25": w + 1.0 + noise, "PPO": w})
    reps = replicate(eps, ["mean"], n_boot=500)
    best = reps.best_set("mean")
    assert set(best) == {"alpha=0.05", "alpha=0.25"}  # the two cannot be told apart
    assert "PPO" not in best


def test_nan_returns_are_refused_not_dropped():
    eps = _episodes({"PPO": np.ones((3, 2))})
    eps.loc[2, "return"] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        replicate(eps, ["mean"])
    with pytest.raises(ValueError, match="one scenario"):
        replicate(pd.concat([eps.assign(scenario="a"), eps.assign(scenario="b")]), ["mean"])
    with pytest.raises(ValueError, match="unknown metric"):
        replicate(_episodes({"PPO": np.ones((3, 2))}), ["median"])


def test_paired_table_and_markdown():
    rng = np.random.default_rng(6)
    w = rng.normal(1.0, 1.0, size=(25, 1)) + rng.normal(0, 0.05, size=(25, 4))
    eps = pd.concat(
        [
            _episodes(
                {"PPO": w, "alpha=0.05": w + 0.5}, fell=lambda p, wi, e: p == "PPO" and e == 0
            ),
            _episodes({"PPO": w, "alpha=0.05": w}).assign(scenario="y"),
        ]
    )
    t = paired_table(eps, "PPO", ["mean", "fall_rate"], n_boot=300)
    x = t[(t["scenario"] == "x") & (t["metric"] == "mean")].iloc[0]
    assert x["difference"] == pytest.approx(0.5) and x["verdict"] == "alpha=0.05 better"
    f = t[(t["scenario"] == "x") & (t["metric"] == "fall_rate")].iloc[0]
    assert f["difference"] == pytest.approx(-0.25) and f["verdict"] == "alpha=0.05 better"
    y = t[(t["scenario"] == "y") & (t["metric"] == "mean")].iloc[0]
    assert y["verdict"] == "tie"
    md = paired_markdown(t, "PPO")
    assert "mean − PPO" in md and "| x | alpha=0.05 |" in md and "tie" in md
    assert paired_table(eps, "nobody").empty


def test_welch_and_formatting():
    est, lo, hi, dof = welch_interval([1.0, 2.0, 3.0], [0.0, 0.0, 0.0])
    assert est == pytest.approx(2.0) and dof == pytest.approx(2.0)
    assert hi - est == pytest.approx(4.303 * 1.0 / math.sqrt(3), rel=1e-3)
    assert math.isnan(welch_interval([1.0], [2.0, 3.0])[1])
    assert fmt_ci(1.0, 0.5, 1.5) == "1.000 [0.500, 1.500]"
    assert fmt_ci(float("nan"), 0, 1) == "n/a"


def test_bounded_metric_intervals_stay_in_what_the_metric_can_take():
    """A share lies in [0, 1]: with two seeds the seed term (t with 1 dof) alone would give a
    share difference an interval far past [-1, 1]; with the bounds the interval is cut to the
    possible range, the point estimate and the verdict stay as they were."""
    worlds = np.zeros((20, 3))
    a = np.stack([worlds, worlds + 1.0])  # seed 0 never succeeds, seed 1 always does
    eps = _episodes({"alpha=0.25": a, "PPO": worlds + 0.5})
    free = replicate(eps, ["mean"], n_boot=4000, seed=1)
    cf = free.compare("mean", "alpha=0.25", "PPO")
    assert cf.lo < -1.0 and cf.hi > 1.0  # the unbounded interval is past what a share can do
    bounded = replicate(eps, ["mean"], n_boot=4000, seed=1, bounds={"mean": (0.0, 1.0)})
    c = bounded.compare("mean", "alpha=0.25", "PPO")
    assert (c.lo, c.hi) == (-1.0, 1.0) and c.estimate == cf.estimate == 0.0 and c.sign == 0
    lo, hi = bounded.interval("mean", "alpha=0.25")
    assert 0.0 <= lo <= hi <= 1.0 and free.interval("mean", "alpha=0.25")[1] > 1.0
    # an interval already inside the range is not touched
    tight = replicate(_episodes({"A": worlds + 0.7, "B": worlds + 0.2}), ["mean"], n_boot=200,
                      bounds={"mean": (0.0, 1.0)})  # fmt: skip
    assert tight.compare("mean", "A", "B").lo == pytest.approx(0.5)
    # fall_rate is always a share: seed 0 of A always falls, seed 1 never
    fell = _episodes({"A": a, "B": worlds})
    fell["terminated"] = (fell["policy"] == "A") & (fell["seed"] == 0)
    cr = replicate(fell, ["fall_rate"], n_boot=2000, seed=2).compare("fall_rate", "A", "B")
    assert cr.estimate == 0.5 and (cr.lo, cr.hi) == (-1.0, 1.0)
    with pytest.raises(ValueError, match="min < max"):
        replicate(eps, ["mean"], n_boot=10, bounds={"mean": (1.0, 0.0)})


def test_falls_split_by_time_since_the_spawn():
    # 10 episodes of one world each: 3 fall within 50 steps (spawn), 2 of the 7 that live
    # past the spawn fall later (walking); the others time out
    length = np.array([5, 20, 50, 51, 300, 1000, 1000, 1000, 1000, 1000])
    fell = np.array([1, 1, 1, 1, 1, 0, 0, 0, 0, 0], dtype=bool)
    ret = length * 0.01
    assert metric_value(ret, fell, "spawn_fall_rate", length) == pytest.approx(0.3)
    assert metric_value(ret, fell, "walk_fall_rate", length) == pytest.approx(2 / 7)
    assert metric_value(ret, fell, "fall_rate", length) == pytest.approx(0.5)
    # the spawn is a parameter: with 60 steps the fall at 51 counts as a spawn fall
    assert metric_value(ret, fell, "spawn_fall_rate", length, spawn_steps=60) == pytest.approx(0.4)
    with pytest.raises(ValueError, match="needs the episodes' length"):
        metric_value(ret, fell, "walk_fall_rate")
    eps = pd.DataFrame(
        {"policy": "PPO", "seed": 0, "world": np.arange(10), "return": ret,
         "terminated": fell, "length": length}
    )  # fmt: skip
    other = eps.assign(policy="alpha=0.05", terminated=np.zeros(10, dtype=bool))
    r = replicate(pd.concat([eps, other]), ["spawn_fall_rate", "walk_fall_rate"], n_boot=400)
    assert r.value("spawn_fall_rate", "PPO") == pytest.approx(0.3)
    lo, hi = r.interval("walk_fall_rate", "PPO")
    assert 0.0 <= lo <= 2 / 7 <= hi <= 1.0
    c = r.compare("spawn_fall_rate", "alpha=0.05", "PPO")
    assert c.estimate == pytest.approx(-0.3) and c.hi < 0  # paired by world: beyond the interval
    with pytest.raises(ValueError, match="need the episodes' length"):
        replicate(eps.drop(columns=["length"]), ["spawn_fall_rate"], n_boot=10)
