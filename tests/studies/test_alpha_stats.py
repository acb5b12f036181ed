"""The alpha study's statistics and metrics (riskloco.studies.alpha_stats): against closed
forms and known values, and on hand-made episodes with known fall rates."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from riskloco.studies import alpha_stats as S

# -- statistics -------------------------------------------------------------------------------


def test_t_cdf_and_quantiles_match_tabulated_values():
    assert S._t_cdf(0.0, 3) == pytest.approx(0.5)
    assert S._t_cdf(3.182446, 3) == pytest.approx(0.975, abs=1e-6)
    assert S._t_cdf(2.776445, 4) == pytest.approx(0.975, abs=1e-6)
    assert S.t_quantile(0.95, 4) == pytest.approx(2.131847, abs=1e-5)
    assert S.t_quantile(0.8, 9) == pytest.approx(0.883404, abs=1e-5)


def test_t_tail_is_exact_far_out():
    """Two-sided p against closed forms (dof 1: Cauchy; dof 2), far into the tail where
    1 - CDF would cancel to nothing; the Simpson CDF this replaced gave 7e-5 at t = 1000 with
    4 dof (true 6e-12) and went negative by t = 1e4."""
    for t in (0.5, 3.0, 1e3, 1e4):
        cauchy = 2 * math.atan(1 / t) / math.pi  # 1 - 2 atan(t) / pi, without cancellation
        r = math.sqrt(2 + t * t)
        two = 2 / (r * (r + t))  # 1 - t / sqrt(2 + t^2)
        assert S.t_pvalue(t, 1) == pytest.approx(cauchy, rel=1e-10)
        assert S.t_pvalue(t, 2) == pytest.approx(two, rel=1e-10)
    # dof 4: P(|T| >= t) = 1 - (t / s)(1 + 2 / s^2) with s = sqrt(4 + t^2) ~ 6/t^4 far out
    for t in (1.0, 10.0, 1e3):
        s2 = 4 + t * t
        closed = 1 - t / math.sqrt(s2) * (1 + 2 / s2)
        far = 6 / t**4
        assert S.t_pvalue(t, 4) == pytest.approx(closed if t < 100 else far, rel=1e-6)
    assert S.paired_t([1.0, 1.0 + 1e-9, 1.0 - 1e-9, 1.0])["p"] > 0  # a huge t: tiny, not <= 0


def test_paired_t_by_hand():
    d = [1.0, 2.0, 3.0, 6.0]
    r = S.paired_t(d)
    sd = float(np.std(d, ddof=1))
    h = 3.182446 * sd / 2
    assert r["mean"] == pytest.approx(3.0) and r["sd"] == pytest.approx(sd)
    assert (r["lo"], r["hi"]) == pytest.approx((3 - h, 3 + h), abs=1e-3)  # t95 is tabulated
    # p: two-sided, t = 3 / (sd / 2) on 3 dof
    t = 3.0 / (sd / 2)
    assert r["p"] == pytest.approx(2 * (1 - S._t_cdf(t, 3)))
    assert r["p"] == pytest.approx(0.0691, abs=5e-4) and r["lo"] < 0  # p > 0.05: 0 inside
    one = S.paired_t([0.5])
    assert one["mean"] == 0.5 and math.isnan(one["lo"]) and math.isnan(one["p"])


def test_holm_steps_down():
    assert S.holm({"a": 0.01, "b": 0.04}) == {"a": True, "b": True}
    assert S.holm({"a": 0.03, "b": 0.04}) == {"a": False, "b": False}  # 0.03 > 0.05 / 2
    assert S.holm({"a": 0.02, "b": 0.2}) == {"a": True, "b": False}
    assert S.holm({"a": float("nan"), "b": 0.001}) == {"a": False, "b": True}


def test_detectable_effect_reproduces_the_reviews_power_figures():
    """docs/risk.md's power table: sd 4.4 points per seed pair, 80% power, two-sided 5%."""
    assert S.detectable_effect(4.4, 4) == pytest.approx(9.15, abs=0.05)
    assert S.detectable_effect(4.4, 5) == pytest.approx(7.3, abs=0.1)
    assert S.detectable_effect(4.4, 10) == pytest.approx(4.38, abs=0.05)
    assert S.detectable_effect(4.4, 10) < S.detectable_effect(4.4, 5)


# -- metrics on hand-made episodes -------------------------------------------------------------


def test_metrics_and_primary_tests_on_known_fall_rates(fall_episodes):
    falls = {}
    for s in range(4):
        falls[("ppo", s)] = 0.30 + 0.05 * s
        falls[("alpha-dppo@1", s)] = 0.30 + 0.05 * s
        falls[("alpha-dppo@0.25", s)] = 0.25 + 0.05 * s
        falls[("alpha-dppo@0.05", s)] = 0.10 + 0.05 * s + (0.05 if s == 3 else 0.0)
    eps = fall_episodes(falls)
    m = S.per_policy_metrics(eps)
    row = m[(m.policy == "ppo") & (m.seed == 1) & (m.part == "push")].iloc[0]
    assert row.fall_rate == pytest.approx(0.35) and row.spawn_fall_rate == pytest.approx(0.35)
    assert row.rmst_s == pytest.approx(0.65 * 20.0 + 0.35 * 0.2)
    fall = S.shifted_fall_rate(m)
    assert (fall["worlds"] == 10).all()
    t = S.primary_tests(m).set_index("test")
    k = t.loc["primary 1: knob"]
    assert k["mean"] == pytest.approx(-0.1875) and k["seeds"] == "0 1 2 3"
    assert k["holm_reject"]
    p2 = t.loc["primary 2: vs PPO"]
    assert p2["mean"] == pytest.approx(-0.05) and p2["sd"] == pytest.approx(0.0, abs=1e-12)
    ni = t.loc["non-inferiority: nominal return"]
    assert ni["mean"] == pytest.approx(0.0) and ni["noninferior"]
    assert ni["margin"] == pytest.approx(-0.05 * 31.5)


def test_pooled_cvar_is_the_mean_of_the_lowest_tenth():
    eps = pd.DataFrame({"policy": "p", "part": "push", "return": np.arange(20, dtype=float)})
    c = S.pooled_cvar(eps)
    assert c["cvar_0.1"].iloc[0] == pytest.approx(0.5) and c["episodes"].iloc[0] == 20


def test_contrasts_pair_every_level_with_alpha_1_and_ppo_by_seed(fall_episodes):
    falls = {}
    for s in range(4):
        falls[("ppo", s)] = 0.30 + 0.05 * s
        falls[("alpha-dppo@1", s)] = 0.30 + 0.05 * s
        falls[("alpha-dppo@0.05", s)] = 0.20 + 0.05 * s  # 10 points fewer in every seed
    m = S.per_policy_metrics(fall_episodes(falls))
    walk = pd.DataFrame([{"policy": p, "seed": s, "speed": 0.5 + 0.1 * s - (0.1 if "0.05" in p
                          else 0.0), "tracking_error": 0.2} for p, _ in
                         [("ppo", 0), ("alpha-dppo@1", 0), ("alpha-dppo@0.05", 0)]
                         for s in range(4)])  # fmt: skip
    table = S.per_seed_table(m, walk)
    assert len(table) == 12 and set(table.columns) >= {"shifted_falls", "nominal_mean", "speed"}
    c = S.contrasts(table.sample(frac=1.0, random_state=0)).set_index(["a", "b", "metric"])
    k = c.loc[("alpha-dppo@0.05", "alpha-dppo@1", "shifted_falls")]
    assert k["mean"] == pytest.approx(-0.10) and k["n"] == 4 and k["sd"] == pytest.approx(0)
    assert c.loc[("alpha-dppo@0.05", "ppo", "speed")]["mean"] == pytest.approx(-0.1)
    assert c.loc[("alpha-dppo@1", "ppo", "nominal_mean")]["mean"] == pytest.approx(0.0)
    # a level that was not evaluated has no rows
    assert not any(a == "alpha-dppo@0.25" for a, _, _ in c.index)


def test_t_quantile_beyond_the_old_bracket_and_bad_inputs():
    assert S.t_quantile(0.995, 1) == pytest.approx(63.656741, rel=1e-6)  # was clipped at 50
    assert S.t_quantile(0.0005, 2) == pytest.approx(-31.599055, rel=1e-6)
    with pytest.raises(ValueError, match="q must be in"):
        S.t_quantile(1.0, 3)
    with pytest.raises(ValueError, match="at least 2 pairs"):
        S.detectable_effect(1.0, 1)


def test_a_seed_missing_a_shifted_world_is_not_paired(fall_episodes):
    falls = {(p, s): 0.3 for p in ("alpha-dppo@0.05", "alpha-dppo@1") for s in range(3)}
    eps = fall_episodes(falls)
    eps = eps[~((eps["seed"] == 2) & (eps["part"] == "grass") & (eps["policy"] == "alpha-dppo@1"))]
    m = S.per_policy_metrics(eps)
    fall = S.shifted_fall_rate(m).set_index(["policy", "seed"])
    assert fall.loc[("alpha-dppo@1", 2), "worlds"] == 9
    assert np.isnan(fall.loc[("alpha-dppo@1", 2), "fall_rate"])
    k = S.primary_tests(m).set_index("test").loc["primary 1: knob"]
    assert k["seeds"] == "0 1" and k["n"] == 2
    assert S.per_seed_table(m).set_index(["policy", "seed"])["shifted_falls"].isna().sum() == 1
