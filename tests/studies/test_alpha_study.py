"""The alpha study (riskloco.studies.alpha_study): its statistics against closed forms and
known values, its metrics on hand-made episodes, and one pass of run() over finished runs."""

from __future__ import annotations

import json
import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from riskloco.studies import alpha_study as A
from riskloco.studies.core.configs import AlphaStudy


def test_the_config_asks_for_the_tested_alphas():
    with pytest.raises(ValueError, match="must hold 0.05, 0.25 and 1"):
        AlphaStudy(alphas=(0.05, 0.5))
    assert [r for r, _, _ in A.run_specs(AlphaStudy(seeds=2))] == [
        "ppo_robust_s0", "alpha-dppo_robust_s0", "ppo_robust_s1", "alpha-dppo_robust_s1"
    ]  # fmt: skip
    cfg = A.train_config(AlphaStudy(), "alpha-dppo", 3, Path("runs"))
    from riskloco.envs.config import ROBUST_TRAINING_PERTURBATIONS

    assert cfg.env.perturbations == ROBUST_TRAINING_PERTURBATIONS and cfg.seed == 3


# -- one pass over finished runs (tiny worlds) --------------------------------------------------


@pytest.fixture(scope="module")
def finished_runs(tmp_path_factory):
    """runs/ppo_robust_s0 (the shipped PPO policy) and runs/alpha-dppo_robust_s0 (one
    iteration of alpha-DPPO on 8 Go2 worlds), each with a DONE marker at 1000 env steps."""
    from riskloco.policies import shipped_family
    from riskloco.rl.config import Go2EnvConfig, RunnerConfig, TrainConfig
    from riskloco.rl.runner import Runner

    root = tmp_path_factory.mktemp("alpha_study")
    runs = root / "runs"
    ppo = runs / "ppo_robust_s0" / "checkpoints"
    ppo.mkdir(parents=True)
    src = next(p for p in shipped_family() if Path(p).name == "ppo.pt")
    shutil.copy(src, ppo / "last.pt")
    cfg = TrainConfig(algo="alpha-dppo", total_steps=8 * 24, env=Go2EnvConfig(num_envs=8),
                      runner=RunnerConfig(progress=False, tensorboard=False))  # fmt: skip
    cfg = replace(cfg, alpha_dppo=replace(cfg.alpha_dppo, num_quantiles=16))
    Runner(cfg.make_env(), cfg, runs / "alpha-dppo_robust_s0").learn()
    for r in ("ppo_robust_s0", "alpha-dppo_robust_s0"):
        (runs / r / "DONE").write_text(json.dumps({"env_steps": 1000}))
        (runs / r / "config.json").write_text("{}")
    return root


def test_run_evaluates_every_alpha_and_writes_the_report(finished_runs, monkeypatch):
    from riskloco.studies.core import evaluate as E

    # protocol long cut to 1 s episodes: the wiring is the same, the run 20x shorter
    monkeypatch.setitem(E.PROTOCOLS, "long", E.EvalProtocol("long", 256, 50, 50, first_only=True))
    cfg = AlphaStudy(out=str(finished_runs), seeds=1, steps=1000, nominal_worlds=2,
                     shifted_worlds=1, train=False, walk_metrics=False, progress=False,
                     records=str(finished_runs / "records"))  # fmt: skip
    # the per-bin logs a longer run writes (one iteration of 8 Go2 worlds ends no episode)
    from torch.utils.tensorboard import SummaryWriter

    w = SummaryWriter(str(finished_runs / "runs" / "alpha-dppo_robust_s0"))
    for b in (0, 4):
        for tag, v in (
            ("return", 1.0 + b),
            ("falls", 0.1),
            ("below_var", 0.05),
            ("alpha_mean", 0.06),
        ):
            w.add_scalar(f"alpha/b{b}/{tag}", v, 1)
    w.close()
    paths = A.run(cfg)
    eps = pd.read_csv(paths["episodes"])
    assert sorted(eps["policy"].unique()) == [
        "alpha-dppo@0.05", "alpha-dppo@0.25", "alpha-dppo@1", "ppo"
    ]  # fmt: skip
    per = eps.groupby("policy")["part"].value_counts().unstack()
    assert (per["nominal"] == 2).all() and (per[list(A.SHIFTED_WORLDS)] == 1).all().all()
    text = Path(paths["report"]).read_text()
    assert "primary 1: knob" in text and "n = 1: no interval" in text
    # the alpha-DPPO run's training per bin: in the report, and kept in its records
    assert "## Training per alpha bin" in text and Path(paths["training"]).is_file()
    assert (finished_runs / "records" / "alpha-dppo_robust_s0" / "alpha_bins.csv.gz").is_file()
    # the final policy is committed without its optimiser, and loads at an alpha
    from riskloco.rl.checkpoint import load_checkpoint, load_policy

    slim = finished_runs / "records" / "alpha-dppo_robust_s0" / "policy.pt"
    assert "optimizer" not in load_checkpoint(slim)
    assert load_policy(f"{slim}@0.25").alpha == 0.25
    # what was evaluated is the committed final policy (its bytes), not the run's last.pt
    import hashlib

    for run, pol in (("ppo_robust_s0", "ppo"), ("alpha-dppo_robust_s0", "alpha-dppo_a0.25")):
        key = json.loads((finished_runs / "eval_parts" / f"{run}__{pol}.json").read_text())
        kept = finished_runs / "records" / run / "policy.pt"
        assert key["checkpoint_sha256"] == hashlib.sha256(kept.read_bytes()).hexdigest()
    # a rerun keeps the records of a finished run as they are (nothing to commit again)
    stamp = {p.name: p.stat().st_mtime_ns for p in slim.parent.iterdir()}
    assert A.keep_records(cfg, finished_runs / "runs", finished_runs / "records") == [
        "ppo_robust_s0", "alpha-dppo_robust_s0"
    ]  # fmt: skip
    assert {p.name: p.stat().st_mtime_ns for p in slim.parent.iterdir()} == stamp
    # a second pass reuses every cached part (same rows, nothing evaluated again)
    before = {p.name: p.stat().st_mtime_ns for p in (finished_runs / "eval_parts").glob("*.csv")}
    A.run(cfg)
    after = {p.name: p.stat().st_mtime_ns for p in (finished_runs / "eval_parts").glob("*.csv")}
    assert before == after and len(before) == 4
    # a fresh clone: no runs folder, only the committed records (and the cached parts); the
    # study is read from them without training (train=True would train a missing run)
    fresh = finished_runs / "fresh"
    shutil.copytree(finished_runs / "eval_parts", fresh / "eval_parts")
    again = A.run(replace(cfg, out=str(fresh), train=True))
    assert not (fresh / "runs").exists()
    text2 = Path(again["report"]).read_text()
    assert "Runs finished: 2 of 2" in text2 and "## Falls in each world" in text2
    assert pd.read_csv(again["tests"]).equals(pd.read_csv(paths["tests"]))


# -- the screen re-read ------------------------------------------------------------------------


def test_screen_reread_gives_the_followups_paired_interval(tmp_path):
    """From the committed CSVs: DPPO alpha 0.25 [perturbed] minus PPO [perturbed] over four
    seeds is -4.5 points [-11.3, +2.4] (the screen's bootstrap had reported [-20.3, +12.9])."""
    from riskloco.studies.core.configs import ScreenReread

    root = Path(__file__).resolve().parents[2] / "results/risk_study"
    cfg = ScreenReread(
        per_seed=(str(root / "screen/risk_per_seed.csv"),
                  str(root / "dppo_followup/risk_per_seed.csv")),
        out=str(tmp_path),
    )  # fmt: skip
    t = pd.read_csv(A.screen_reread(cfg)["csv"]).set_index(["member", "reference"])
    r = t.loc[("dppo_a0.25_perturbed", "own")]
    assert r["seeds"] == 4
    assert (r["falls_pts"], r["falls_lo"], r["falls_hi"]) == pytest.approx(
        (-4.45, -11.3, 2.4), abs=0.1
    )
    assert ("cvar-ppo_a0.05", "own") in t.index and ("cvar-ppo_a0.05", "nominal PPO") not in t.index


def test_every_world_draws_its_own_bootstrap():
    from riskloco.studies.risk import world_replicates

    rows = []
    for part in ("push", "delay"):
        for pol in ("a", "b"):
            for w in range(30):
                rows.append({"condition": "perturbed", "part": part, "policy": pol, "seed": 0,
                             "world": w, "return": float(w % 7), "length": 1000,
                             "terminated": w % 5 == 0})  # fmt: skip
    reps = world_replicates(pd.DataFrame(rows), n_boot=50, seed=0, spawn_steps=50)
    a, b = reps[("perturbed", "push")], reps[("perturbed", "delay")]
    assert np.array_equal(a.point["mean"], b.point["mean"])  # the same episodes...
    assert not np.array_equal(a.reps["mean"], b.reps["mean"])  # ...resampled independently


def test_the_bandits_arms_can_be_alphas_of_one_checkpoint(finished_runs, tmp_path):
    from riskloco.studies.bandit_study import run_select

    ck = finished_runs / "runs" / "alpha-dppo_robust_s0" / "checkpoints" / "last.pt"
    res = run_select([f"{ck}@0.05,1"], worlds=2, block_steps=5, total_steps=20,
                     reward_range=1.0, out=tmp_path, progress=False)  # fmt: skip
    # two arms, one network: alpha 1 is labelled as the plain algorithm
    assert set(res["history"]["policy"]) == {"alpha-dppo", "alpha-dppo alpha=0.05"}
