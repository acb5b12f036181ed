"""The screen's axes of `riskloco study risk` (issue #21, docs/risk.md 'Screen') at smoke scale
on the tiny env: candidates, training distributions and lam_max as run folders; the shared
warm-up only within a training distribution; members kept apart in the episodes; the score
against the PPO of the member's own distribution; a rerun skips everything; a folder that
holds another member is refused."""

from __future__ import annotations

import json
from dataclasses import replace

import pandas as pd
import pytest

from riskloco.rl.config import PolicyConfig, PPOConfig, RunnerConfig, TinyEnvConfig, TrainConfig
from riskloco.rl.risk import LagrangianConfig
from riskloco.studies.core.configs import RiskStudy
from riskloco.studies.core.evaluate import EvalProtocol
from riskloco.studies.risk import (
    RunSpec,
    run_risk_study,
    run_specs,
    run_state,
    screen_decision,
    spec_config,
)
from riskloco.studies.risk.runs import _spec_mismatch

BATCH = 16 * 8
STEPS = 4 * BATCH
PROTO = EvalProtocol("t", num_envs=12, num_steps=90, episode_steps=40)


def base_cfg() -> TrainConfig:
    # a 2-iteration warm-up with checkpoints every 2: the CVaR-PPO runs start from PPO's
    return TrainConfig(
        env=TinyEnvConfig(num_envs=16),
        policy=PolicyConfig(hidden_dims=(16, 16)),
        ppo=PPOConfig(num_steps=8),
        risk=replace(
            TrainConfig().risk, lagrangian=LagrangianConfig(lam_warmup_iters=2, lam_init=0.2)
        ),
        runner=RunnerConfig(tensorboard=False, progress=False, save_interval=2),
    )


STUDY = dict(
    alphas=(0.25,),
    seeds=1,
    steps=STEPS,
    n_boot=200,
    candidates=("paper", "step-baseline@perturbed", "dppo@perturbed"),
    train_dists=("nominal", "perturbed"),
    screen=True,
    spawn_steps=20,
)


def test_run_specs_names_and_order():
    specs = run_specs((0.05, 0.25), 1, ("paper", "piece-adv@perturbed"), ("nominal", "perturbed"))
    assert [s.name for s in specs] == [
        "ppo_s0", "cvar-ppo_a0.05_s0", "cvar-ppo_a0.25_s0",
        "ppo_perturbed_s0", "cvar-ppo_a0.05_perturbed_s0", "cvar-ppo_a0.25_perturbed_s0",
        "piece-adv_a0.05_perturbed_s0", "piece-adv_a0.25_perturbed_s0",
    ]  # fmt: skip
    assert specs[4].label == "alpha=0.05 [perturbed]"
    assert specs[6].label == "alpha=0.05 piece-adv [perturbed]"
    lam = run_specs((0.05,), 1, ("step-baseline", "dppo"), lam_maxes=(0.5, 1.0))
    assert [s.name for s in lam] == [
        "ppo_s0", "step-baseline_a0.05_lam0.5_s0", "step-baseline_a0.05_lam1_s0", "dppo_a0.05_s0"
    ]  # fmt: skip
    cfg = spec_config(base_cfg(), lam[2])
    assert cfg.risk.estimator == "step_baseline" and cfg.risk.lagrangian.lam_max == 1.0
    assert cfg.risk.alpha == 0.05 and cfg.algo == "cvar-ppo"
    fixed = run_specs((0.05,), 1, ("step-baseline-fixed",), lam_maxes=(0.5,))[1]
    fcfg = spec_config(base_cfg(), fixed)
    assert fcfg.risk.lagrangian.beta_mode == "fixed" and fcfg.risk.lagrangian.lam_max == 0.5
    assert spec_config(base_cfg(), replace(fixed, lam_max=None)).risk.lagrangian.lam_max == 1.0
    assert _spec_mismatch(fcfg, fixed) is None
    assert "lam_max" in _spec_mismatch(fcfg, replace(fixed, lam_max=None))
    pert = spec_config(base_cfg(), specs[6])
    assert pert.env.step_size == pytest.approx(0.08)  # the tiny env's training perturbation
    for bad, msg in (
        ((("nope",), ("nominal",)), "unknown candidate"),
        ((("paper@perturbed",), ("nominal",)), "not in --train-dists"),
        ((("paper",), ("windy",)), "unknown training distribution"),
        ((("paper", "paper@nominal"), ("nominal",)), "repeats"),
    ):
        with pytest.raises(ValueError, match=msg):
            run_specs((0.25,), 1, *bad)


@pytest.fixture(scope="module")
def screen(tmp_path_factory):
    out = tmp_path_factory.mktemp("screen")
    paths = run_risk_study(
        RiskStudy(out=str(out), **STUDY), base=base_cfg(), protocol=PROTO, progress=False
    )
    return out, paths


def test_grid_warm_up_shared_within_a_distribution(screen):
    out, paths = screen
    runs = pd.read_csv(paths["runs"]).set_index("run")
    assert sorted(runs.index) == sorted(
        ["ppo_s0", "cvar-ppo_a0.25_s0", "ppo_perturbed_s0", "cvar-ppo_a0.25_perturbed_s0",
         "step-baseline_a0.25_perturbed_s0", "dppo_a0.25_perturbed_s0"]
    )  # fmt: skip
    assert (runs["env_steps"] == STEPS).all()
    assert runs.loc["step-baseline_a0.25_perturbed_s0", "train_dist"] == "perturbed"
    for name, src in (
        ("cvar-ppo_a0.25_s0", "ppo_s0"),
        ("cvar-ppo_a0.25_perturbed_s0", "ppo_perturbed_s0"),
        ("step-baseline_a0.25_perturbed_s0", "ppo_perturbed_s0"),
    ):
        warm = (out / "runs" / name / "WARM_START").read_text()
        assert f"/{src}/checkpoints/" in warm, (name, warm)
        assert json.loads((out / "runs" / name / "DONE").read_text())["config_hash"]
    assert not (out / "runs" / "dppo_a0.25_perturbed_s0" / "WARM_START").exists()
    cfg = json.loads(
        (out / "runs" / "step-baseline_a0.25_perturbed_s0" / "config.json").read_text()
    )
    cfg = cfg["config"]
    assert cfg["risk"]["estimator"] == "step_baseline"
    assert cfg["env"]["step_size"] == pytest.approx(0.08)


def test_members_apart_and_scored_against_their_own_ppo(screen):
    out, paths = screen
    eps = pd.read_csv(paths["episodes"])
    members = {
        "PPO", "alpha=0.25", "PPO [perturbed]", "alpha=0.25 [perturbed]",
        "alpha=0.25 step-baseline [perturbed]", "alpha=0.25 dppo [perturbed]",
    }  # fmt: skip
    assert set(eps["policy"]) == members
    scores = pd.read_csv(paths["screen"]).set_index("member")
    assert set(scores.index) == members - {"PPO"}
    assert scores.loc["alpha=0.25 step-baseline [perturbed]", "reference"] == "PPO [perturbed]"
    assert scores.loc["alpha=0.25", "reference"] == "PPO"
    assert scores.loc["PPO [perturbed]", "reference"] == "PPO"  # the randomisation alone
    assert (scores["worlds"] == 3).all()  # the tiny env's three perturbed worlds
    worlds = pd.read_csv(paths["screen_worlds"])
    g = worlds[worlds["member"] == "alpha=0.25 dppo [perturbed]"]
    assert scores.loc["alpha=0.25 dppo [perturbed]", "score"] == pytest.approx(
        g["difference"].mean()
    )
    for m, r in scores.iterrows():
        ok = (
            r["nominal_mean"]
            >= r["reference_nominal_mean"] - 0.1 * abs(r["reference_nominal_mean"])
            and r["spawn_fall_share"] <= r["reference_spawn_fall_share"] + 0.01
        )
        assert bool(r["eligible"]) == ok, m
    md = paths["report"].read_text()
    assert "## Screen (issue #21)" in md and ("**Winner:" in md or "**No winner:" in md)
    # the lower tail is ordered within each family, against the PPO of its distribution
    order = pd.read_csv(paths["order"], keep_default_na=False)
    assert set(order["family"]) == {
        "", "[perturbed]", "step-baseline [perturbed]", "dppo [perturbed]"
    }  # fmt: skip
    row = order[(order["family"] == "dppo [perturbed]") & (order["condition"] == "perturbed")]
    assert (
        row["adjacent differences"]
        .iloc[0]
        .startswith("alpha=0.25 dppo [perturbed] - PPO [perturbed]")
    )


def test_rerun_skips_and_a_wrong_member_is_refused(screen):
    out, paths = screen
    again = run_risk_study(
        RiskStudy(out=str(out), **STUDY), base=base_cfg(), protocol=PROTO, progress=False
    )
    assert (pd.read_csv(again["runs"])["before"] == "finished").all()
    # the screen is strict: a member trained from another base config is refused
    other = replace(base_cfg(), ppo=replace(base_cfg().ppo, num_epochs=2))
    with pytest.raises(ValueError, match="not the study's config"):
        run_risk_study(RiskStudy(out=str(out), **STUDY), base=other, protocol=PROTO, progress=False)
    spec = RunSpec("cvar-ppo", 0.25, 0, candidate="piece-adv", dist="perturbed")
    with pytest.raises(ValueError, match="estimator"):
        run_state(out / "runs" / "step-baseline_a0.25_perturbed_s0", spec, STEPS)


def test_screen_decision_rule():
    """A candidate wins only with an eligible best member whose interval is above 0 and its
    other alpha eligible and not below 0; PPO rows never win."""

    def row(member, family, score, lo, hi, eligible=True):
        return dict(member=member, family=family, score=score, lo=lo, hi=hi, eligible=eligible)

    base = [
        row("PPO [perturbed]", "[perturbed]", 3.0, 2.0, 4.0),  # randomisation alone: no winner
        row("alpha=0.05 a [perturbed]", "a [perturbed]", 1.0, 0.2, 1.8),
        row("alpha=0.25 a [perturbed]", "a [perturbed]", -0.1, -0.5, 0.3),
        row("alpha=0.05 b [perturbed]", "b [perturbed]", 2.0, 0.5, 3.5),
        row("alpha=0.25 b [perturbed]", "b [perturbed]", -1.0, -1.5, -0.2),  # below 0
    ]
    assert screen_decision(pd.DataFrame(base))[0] == "a [perturbed]"
    base[2]["eligible"] = False  # a's other alpha fails a guard
    assert screen_decision(pd.DataFrame(base))[0] is None
    base[2]["eligible"] = True
    base[1]["lo"] = -0.1  # a's best no longer above 0 beyond its interval
    win, why = screen_decision(pd.DataFrame(base))
    assert win is None and "stays the paper's" in why


def test_frontier_is_written_and_agrees_with_its_worlds(screen):
    out, paths = screen
    front = pd.read_csv(paths["frontier"]).set_index("member")
    scores = pd.read_csv(paths["screen"]).set_index("member")
    assert set(front.index) == set(scores.index)
    fw = pd.read_csv(paths["frontier_worlds"])
    for m, r in front.iterrows():
        d = fw[(fw["member"] == m) & (fw["condition"] != "nominal")]
        assert r["fall_rate_diff"] == pytest.approx(
            d[d["metric"] == "fall_rate"]["difference"].mean()
        )
        nom = fw[(fw["member"] == m) & (fw["condition"] == "nominal") & (fw["metric"] == "mean")]
        assert r["nominal_mean_diff"] == pytest.approx(nom["difference"].iloc[0])
    # better / worse are the interval's side, falls counted lower-is-better
    falls = fw[fw["metric"] == "fall_rate"]
    assert (falls["better"] == (falls["hi"] < 0)).all() and (
        falls["worse"] == (falls["lo"] > 0)
    ).all()
    tail = fw[fw["metric"] == "cvar_0.1"]
    assert (tail["better"] == (tail["lo"] > 0)).all()
    assert paths["frontier_figure"].is_file()
    assert "### Frontier" in paths["report"].read_text()


def test_frontier_counts_a_member_that_falls_less_in_every_world():
    """Synthetic episodes: the member falls in 2 of 40 worlds per scenario (one at the spawn),
    PPO in 20 (ten at the spawn); the same nominal return."""
    from riskloco.studies.risk import screen_frontier

    specs = run_specs([0.25], 1, ["step-baseline@perturbed"], ["perturbed"])
    rows = []
    for cond, parts in (("nominal", ["nominal"]), ("perturbed", ["push", "delay", "rough"])):
        for part in parts:
            for w in range(40):
                for pol, falls in (
                    ("PPO [perturbed]", 20),
                    ("alpha=0.25 step-baseline [perturbed]", 2),
                ):
                    fell = cond != "nominal" and w < falls
                    spawn = fell and w % 2 == 0
                    length = 10 if spawn else (400 if fell else 1000)
                    rows.append({"policy": pol, "seed": 0, "condition": cond, "part": part,
                                 "world": w, "return": length / 100 + 0.01 * w,
                                 "terminated": fell, "length": length})  # fmt: skip
    eps = pd.DataFrame(rows)
    front, pw = screen_frontier(eps, specs, n_boot=300, spawn_steps=50)
    r = front.set_index("member").loc["alpha=0.25 step-baseline [perturbed]"]
    assert r["fall_rate_diff"] == pytest.approx(-18 / 40)
    assert r["spawn_fall_rate_diff"] == pytest.approx(-9 / 40)
    assert r["fall_rate_hi"] < 0 and r["nominal_mean_diff"] == pytest.approx(0.0)
    assert r["paper_worlds_better"] == 3 and r["paper_worlds_worse"] == 0
    assert r["fall_points_by_seed"] == "s0 -45.0" and r["nominal_mean_diff_by_seed"] == "s0 +0.00"
    assert -1.0 <= r["fall_rate_lo"] <= r["fall_rate_hi"] <= 1.0
