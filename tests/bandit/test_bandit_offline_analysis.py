"""Offline replay on logged returns and the analysis helpers (probabilities, regret, figures)."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from riskloco.bandit import analysis
from riskloco.bandit.offline import arm_pools, replay


def _logged(seed=0, n=200):
    rng = np.random.default_rng(seed)
    rows = []
    for policy, mu in [("alpha=0.05", 2.0), ("alpha=0.25", 6.0), ("ppo", 4.0)]:
        for scenario in ("ice", "rough"):
            for x in rng.normal(mu, 0.5, n):
                rows.append({"policy": policy, "scenario": scenario, "return": x})
    return pd.DataFrame(rows)


def test_replay_finds_the_best_policy_and_reports_regret():
    logged = _logged()
    res = replay(logged, "eb-ucb", n_trials=40, n_blocks=600, block_steps=10, seed=1)
    assert res.policies == ["alpha=0.05", "alpha=0.25", "ppo"]
    expected_means = logged.groupby("policy")["return"].mean()
    np.testing.assert_allclose(res.arm_means.to_numpy(), expected_means[res.policies].to_numpy())
    assert res.best_mean == pytest.approx(expected_means.max())
    h = res.history
    assert len(h) == 40 * 600
    assert h["step"].max() == 6000 and h["step"].min() == 10
    assert res.final_selection_share(100)["alpha=0.25"] > 0.7
    # every replayed return is one of the logged returns of that policy (bootstrap)
    pools = dict(zip(*arm_pools(logged)))
    for name, grp in h.groupby("policy"):
        assert np.isin(grp["return"].to_numpy(), pools[name]).all()
    # regret column = Eq. (problem2), recomputed independently for one trial
    t3 = h[h["trial"] == 3].sort_values("block")
    hand = np.arange(1, 601) * res.best_mean - np.cumsum(t3["return"].to_numpy())
    np.testing.assert_allclose(t3["regret"].to_numpy(), hand)
    gaps = res.best_mean - res.arm_means[t3["policy"]].to_numpy()
    np.testing.assert_allclose(t3["pseudo_regret"].to_numpy(), np.cumsum(gaps))
    # the analysis helper gives the same regret
    r = analysis.regret_curves(h, res.best_mean)
    np.testing.assert_allclose(
        r.sort_values(["trial", "block"])["regret"].to_numpy(),
        h.sort_values(["trial", "block"])["regret"].to_numpy(),
    )


def test_replay_is_seeded_and_takes_every_bandit():
    logged = _logged(n=50)
    a = replay(logged, "thompson", n_trials=5, n_blocks=30, seed=4)
    b = replay(logged, "thompson", n_trials=5, n_blocks=30, seed=4)
    c = replay(logged, "thompson", n_trials=5, n_blocks=30, seed=5)
    pd.testing.assert_frame_equal(a.history, b.history)
    assert not a.history["return"].equals(c.history["return"])
    for name in ("ucb1", "sw-eb-ucb", "cvar-ucb"):
        r = replay(logged[logged["scenario"] == "ice"], name, n_trials=3, n_blocks=20)
        assert len(r.history) == 60


def test_replay_rejects_bad_input():
    logged = _logged(n=5)
    with pytest.raises(ValueError, match="valid names"):
        replay(logged, "greedy")
    with pytest.raises(ValueError, match="'ret'"):
        replay(logged, return_col="ret")
    with pytest.raises(ValueError, match="no logged returns"):
        replay(logged, policies=["alpha=0.05", "missing"])
    bad = logged.copy()
    bad.loc[0, "return"] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        replay(bad)
    with pytest.raises(ValueError, match="n_trials"):
        replay(logged, n_trials=0)


def _tiny_history():
    # 2 trials x 4 blocks of T = 10 steps; arms a / b; returns chosen by hand
    return pd.DataFrame(
        {
            "world": [0, 0, 0, 0, 1, 1, 1, 1],
            "block": [0, 1, 2, 3, 0, 1, 2, 3],
            "step": [10, 20, 30, 40, 10, 20, 30, 40],
            "arm": [0, 1, 1, 1, 0, 1, 0, 0],
            "policy": ["a", "b", "b", "b", "a", "b", "a", "a"],
            "return": [1.0, 3.0, 2.0, 4.0, 2.0, 0.0, 1.0, 1.0],
        }
    )


def test_selection_probability_and_cumulative_selections_by_hand():
    h = _tiny_history()
    p = analysis.selection_probability(h, steps=[10, 15, 30, 40, 50])
    assert list(p.index) == ["a", "b"]
    np.testing.assert_allclose(p[10], [1.0, 0.0])
    np.testing.assert_allclose(p[15], [0.0, 1.0])  # step 15 lies in block 1 (steps 11-20)
    np.testing.assert_allclose(p[30], [0.5, 0.5])
    np.testing.assert_allclose(p[40], [0.5, 0.5])
    assert p[50].isna().all()
    w = analysis.selection_probability(h, steps=[40], window=20)  # blocks ending at 30, 40
    np.testing.assert_allclose(w[40], [0.5, 0.5])

    c = analysis.cumulative_selections(h)
    t1b = c[(c["world"] == 1) & (c["policy"] == "a")].sort_values("block")
    np.testing.assert_array_equal(t1b["count"], [1, 1, 2, 3])
    np.testing.assert_allclose(t1b["fraction"], [1.0, 0.5, 2 / 3, 0.75])
    mean = analysis.mean_cumulative_fraction(h)
    np.testing.assert_allclose(mean.loc[40], [(0.25 + 0.75) / 2, (0.75 + 0.25) / 2])


def test_regret_by_hand():
    h = _tiny_history()
    r = analysis.regret_curves(h, best_mean=3.0)
    # trial 0: 3*H - cumsum(1, 3, 2, 4) = 2, 2, 3, 2 ; trial 1: cumsum(2, 0, 1, 1) -> 1, 4, 6, 8
    np.testing.assert_allclose(r[r["world"] == 0]["regret"], [2.0, 2.0, 3.0, 2.0])
    np.testing.assert_allclose(r[r["world"] == 1]["regret"], [1.0, 4.0, 6.0, 8.0])
    s = analysis.regret_summary(h, best_mean=3.0)
    np.testing.assert_allclose(s["mean"], [1.5, 3.0, 4.5, 5.0])
    np.testing.assert_allclose(s["std"], np.std([[2, 1], [2, 4], [3, 6], [2, 8]], axis=1, ddof=1))
    assert (s["n"] == 2).all()
    with pytest.raises(ValueError, match="finite"):
        analysis.regret_curves(h, best_mean=float("nan"))


def test_plots_write_png_and_svg(tmp_path):
    h = _tiny_history()
    paths = analysis.plot_cumulative_selection(h, tmp_path / "figs" / "cumsel.png", trial=0)
    paths += analysis.plot_cumulative_selection(h, tmp_path / "cumsel_mean")
    paths += analysis.plot_regret({"eb-ucb": h, "other": h}, 3.0, tmp_path / "regret")
    assert [p.suffix for p in paths] == [".png", ".svg"] * 3
    for p in paths:
        assert p.exists() and p.stat().st_size > 1000
    assert paths[0].read_bytes()[:4] == b"\x89PNG"
    assert b"<svg" in paths[1].read_bytes()[:500]
