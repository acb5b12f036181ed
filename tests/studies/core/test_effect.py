"""Scenario effects against nominal: paired intervals over worlds; a no-op is a tie."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
import torch

from riskloco.studies.core.effect import paired_interval, per_world, scenario_effects


def test_paired_interval_against_hand_computed_t():
    d = np.array([0.1, 0.3, -0.1, 0.5])
    m, lo, hi = paired_interval(d)
    # mean 0.2, sd 0.2582, se 0.1291, t_{0.975, 3} = 3.1824
    assert m == pytest.approx(0.2)
    assert hi - m == pytest.approx(3.182 * 0.2581989 / 2.0, rel=1e-5)
    assert m - lo == pytest.approx(hi - m)
    assert paired_interval(np.zeros(5)) == (0.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="at least 2"):
        paired_interval(np.array([1.0]))


def test_per_world_means_and_missing_worlds():
    ep = pd.DataFrame(
        {"world": [0, 0, 2], "return": [1.0, 3.0, 5.0], "terminated": [True, False, False]}
    )
    w = per_world(ep, 3)
    assert w["return"].tolist()[0] == 2.0 and w["falls"].tolist()[0] == 0.5
    assert math.isnan(w["return"][1]) and w["return"][2] == 5.0


def _standing(obs: torch.Tensor) -> torch.Tensor:
    return torch.zeros(obs.shape[0], 12)


def test_noop_scenario_is_an_exact_tie_and_a_real_one_is_not():
    """'flat' changes nothing: same seed, identical episodes, a zero-width interval at 0.
    'gain' (kp in [10, 50]) changes how a standing robot holds itself: a non-zero effect."""
    eff = scenario_effects(
        _standing, ["flat", "gain"], num_envs=6, num_steps=40, episode_steps=20, progress=False
    )
    flat, gain = eff
    assert flat.d_return == 0.0 and flat.d_return_ci == (0.0, 0.0) and flat.return_tie
    assert flat.falls_tie and flat.worlds == 6
    assert gain.d_return != 0.0
    assert gain.scenario_return == pytest.approx(flat.nominal_return + gain.d_return)


def test_bad_arguments():
    with pytest.raises(ValueError, match="volcano"):
        scenario_effects(_standing, ["volcano"], num_envs=2, num_steps=20, episode_steps=10)
    with pytest.raises(ValueError, match="num_envs"):
        scenario_effects(_standing, ["push"], num_envs=1, num_steps=20, episode_steps=10)
    with pytest.raises(ValueError, match="episode_steps"):
        scenario_effects(_standing, ["push"], num_envs=2, num_steps=5, episode_steps=10)


def test_per_world_splits_falls_by_time_since_the_spawn():
    # world 0: a fall at step 10 (spawn) and one at step 80 (walking) of the 2 that lived past
    # 50 steps; world 1: a spawn fall only (no episode lived past the spawn: walk undefined)
    ep = pd.DataFrame(
        {
            "world": [0, 0, 0, 1],
            "return": [0.1, 0.8, 1.0, 0.1],
            "terminated": [True, True, False, True],
            "length": [10, 80, 100, 30],
        }
    )
    w = per_world(ep, 2)
    assert w.loc[0, "spawn"] == pytest.approx(1 / 3) and w.loc[0, "walk"] == pytest.approx(0.5)
    assert w.loc[1, "spawn"] == 1.0 and math.isnan(w.loc[1, "walk"])


def test_effect_reports_spawn_and_walking_falls_in_mujoco():
    # a standing Go2 on the real env: on the incline it slides over within a second of its
    # spawn (spawn falls); pushes knock it over later (walking falls, none at the spawn)
    incline, push = scenario_effects(
        _standing, ["incline", "push"], num_envs=8, num_steps=150, episode_steps=150,
        progress=False,
    )  # fmt: skip
    assert incline.d_spawn_falls > 0.5 and incline.d_spawn_falls_ci[0] > 0
    assert incline.scenario_spawn_falls <= incline.scenario_falls + 1e-12
    assert push.d_spawn_falls == 0.0 and push.d_spawn_falls_ci == (0.0, 0.0)
    assert push.d_walk_falls > 0 and push.d_walk_falls == pytest.approx(push.d_falls)
