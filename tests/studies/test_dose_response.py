"""The dose-response study at smoke scale on the tiny env: run layout, train / resume /
skip, the same worlds for every policy, paired summaries, the ordering verdict, D~ curves."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from riskloco.rl.config import PolicyConfig, PPOConfig, RunnerConfig, TinyEnvConfig, TrainConfig
from riskloco.studies.core.configs import RiskStudy
from riskloco.studies.core.evaluate import EvalProtocol
from riskloco.studies.risk import (
    METRICS,
    RECORD_FILES,
    RunSpec,
    copy_records,
    dtilde_curves,
    run_risk_study,
    run_specs,
    run_state,
    tail_order,
)

BATCH = 16 * 8  # tiny env worlds x rollout steps
STEPS = 3 * BATCH
PROTO = EvalProtocol("t", num_envs=12, num_steps=90, episode_steps=40)


def base_cfg() -> TrainConfig:
    return TrainConfig(
        env=TinyEnvConfig(num_envs=16),
        policy=PolicyConfig(hidden_dims=(16, 16)),
        ppo=PPOConfig(num_steps=8),
        runner=RunnerConfig(tensorboard=False, progress=False),
    )


def _study(out: Path, **kw) -> RiskStudy:
    return RiskStudy(out=str(out), steps=STEPS, n_boot=200, **kw)


def _pretrain(out: Path, spec: RunSpec, steps: int) -> Path:
    """What the lead does with `riskloco train` into the study's folder."""
    from riskloco.rl.runner import train

    cfg = replace(
        base_cfg(),
        algo=spec.algo,
        seed=spec.seed,
        total_steps=steps,
        risk=replace(base_cfg().risk, alpha=spec.alpha if spec.algo != "ppo" else 0.25),
        runner=replace(base_cfg().runner, log_dir=str(out / "runs"), run_name=spec.name),
    )
    return Path(train(cfg))


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    out = tmp_path_factory.mktemp("risk")
    # one run pre-trained to the budget (skipped), one short of it (resumed)
    _pretrain(out, RunSpec("ppo", 1.0, 1), STEPS)
    _pretrain(out, RunSpec("cvar-ppo", 0.05, 0), BATCH)
    paths = run_risk_study(_study(out), base=base_cfg(), protocol=PROTO, progress=False)
    return out, paths


def test_layout_and_train_resume_skip(study):
    out, paths = study
    names = sorted(p.name for p in (out / "runs").iterdir())
    assert names == sorted(
        ["ppo_s0", "ppo_s1", "cvar-ppo_a0.05_s0", "cvar-ppo_a0.05_s1",
         "cvar-ppo_a0.25_s0", "cvar-ppo_a0.25_s1"]
    )  # fmt: skip
    for n in names:
        d = out / "runs" / n
        assert (d / "config.json").is_file() and (d / "metrics.csv").is_file()
        assert (d / "checkpoints" / "last.pt").is_file()
        # DONE marks the runs this study trained or resumed; the pre-trained one has none
        assert (d / "DONE").is_file() == (n != "ppo_s1")
    runs = pd.read_csv(paths["runs"]).set_index("run")
    assert runs.loc["ppo_s1", "before"] == "finished"
    assert runs.loc["cvar-ppo_a0.05_s0", "before"] == "partial"
    assert runs.loc["ppo_s0", "before"] == "missing"
    assert (runs["env_steps"] == STEPS).all()  # equal budgets, the resumed one included
    m = pd.read_csv(out / "runs" / "cvar-ppo_a0.05_s0" / "metrics.csv")
    it = m["iteration"].tolist()  # resumed: continued, not restarted (one row per iteration)
    assert len(it) == 3 and it == list(range(it[0], it[0] + 3))


def test_same_worlds_and_paired_summary(study):
    out, paths = study
    eps = pd.read_csv(paths["episodes"])
    assert set(eps["condition"]) == {"nominal", "perturbed"}
    assert set(eps["policy"]) == {"PPO", "alpha=0.05", "alpha=0.25"}
    assert set(eps.loc[eps["condition"] == "perturbed", "part"]) == {
        "weak actuator", "strong actuator", "small arena"
    }  # fmt: skip
    # every run met the same worlds: the same world ids per condition
    worlds = eps.groupby(["run", "condition"])["world"].apply(lambda w: tuple(sorted(set(w))))
    for cond in ("nominal", "perturbed"):
        assert worlds.xs(cond, level="condition").nunique() == 1
    summ = pd.read_csv(paths["summary"])
    assert len(summ) == 6 and (summ["seeds"] == 2).all()
    for m in ("mean", "cvar_0.1", "fall_rate"):
        assert (summ[f"{m}_lo"] <= summ[m] + 1e-9).all() and (
            summ[m] <= summ[f"{m}_hi"] + 1e-9
        ).all()
    assert (summ["cvar_0.1"] <= summ["mean"] + 1e-9).all()
    comps = pd.read_csv(paths["comparisons"])
    assert len(comps) == 2 * 3 * len(METRICS)  # conditions x pairs x metrics
    assert {"spawn_fall_rate", "walk_fall_rate"} <= set(METRICS)
    sh = summ[["fall_rate", "spawn_fall_rate"]]
    assert (sh["spawn_fall_rate"] <= sh["fall_rate"] + 1e-9).all()  # a part of the falls


def test_report_and_figure(study):
    out, paths = study
    md = paths["report"].read_text()
    assert "## Finding: does the lower tail order with alpha?" in md
    order = pd.read_csv(paths["order"])
    assert set(order["condition"]) == {"nominal", "perturbed"}
    assert set(order["verdict"]) <= {
        "orders", "orders partly", "no order detected (all tied)", "does not order"
    }  # fmt: skip
    if (order["verdict"] != "orders").any():
        assert "that is the" in md and "lambda" in md
    assert "## CVaR of D~ over training" in md
    assert paths["figure"].read_bytes()[:4] == b"\x89PNG"
    assert (out / "risk_tail.svg").is_file()


def test_dtilde_from_metrics(study):
    out, paths = study
    fin = pd.read_csv(paths["dtilde_final"])
    assert len(fin) == 6
    m = pd.read_csv(out / "runs" / "ppo_s0" / "metrics.csv")
    if "dtilde_cvar_0.05" in m.columns:
        assert np.isfinite(fin["dtilde_cvar_0.05"]).all()
        curves = pd.read_csv(paths["dtilde_curves"])
        assert set(curves["member"]) == {"PPO", "alpha=0.05", "alpha=0.25"}


def test_rerun_skips_everything(study):
    out, paths = study
    again = run_risk_study(_study(out), base=base_cfg(), protocol=PROTO, progress=False)
    runs = pd.read_csv(again["runs"])
    assert (runs["before"] == "finished").all()
    pd.testing.assert_frame_equal(pd.read_csv(again["summary"]), pd.read_csv(paths["summary"]))


def test_absent_dtilde_columns_are_reported(tmp_path):
    d = tmp_path / "runs" / "ppo_s0"
    d.mkdir(parents=True)
    pd.DataFrame({"iteration": [0, 1], "env_steps": [10, 20], "mean_return": [1.0, 2.0]}).to_csv(
        d / "metrics.csv", index=False
    )
    runs = pd.DataFrame([{"run": "ppo_s0", "member": "PPO", "seed": 0}])
    curves, finals, notes = dtilde_curves(runs, tmp_path / "runs")
    assert curves.empty and any("no dtilde_cvar_0.05 column" in n for n in notes)
    # the older name with a "risk/" prefix is read too
    pd.DataFrame(
        {"iteration": [0, 1], "env_steps": [10, 20], "risk/dtilde_cvar_0.05": [0.5, 0.7]}
    ).to_csv(d / "metrics.csv", index=False)
    curves, finals, notes = dtilde_curves(runs, tmp_path / "runs")
    assert finals["dtilde_cvar_0.05"].iloc[0] == pytest.approx(0.7)


def test_tail_order_verdicts():
    def comps(s1, s2):
        return pd.DataFrame(
            [
                {"condition": "c", "a": "alpha=0.05", "b": "alpha=0.25", "metric": "cvar_0.1",
                 "difference": 1.0, "lo": 0.5, "hi": 1.5, "sign": s1},
                {"condition": "c", "a": "alpha=0.25", "b": "PPO", "metric": "cvar_0.1",
                 "difference": 1.0, "lo": 0.5, "hi": 1.5, "sign": s2},
            ]
        )  # fmt: skip

    members = ["alpha=0.05", "alpha=0.25", "PPO"]
    assert tail_order(comps(1, 1), members)["verdict"].iloc[0] == "orders"
    assert tail_order(comps(1, 0), members)["verdict"].iloc[0] == "orders partly"
    assert tail_order(comps(0, 0), members)["verdict"].iloc[0] == "no order detected (all tied)"
    assert tail_order(comps(0, -1), members)["verdict"].iloc[0] == "does not order"


def test_bad_input_and_wrong_folders(tmp_path):
    with pytest.raises(ValueError, match="--alphas"):
        run_specs((0.05, 1.0), 2)
    with pytest.raises(ValueError, match="repeated"):
        run_specs((0.05, 0.05), 2)
    with pytest.raises(ValueError, match="--seeds"):
        run_specs((0.05,), 0)
    with pytest.raises(ValueError, match="no-train"):
        run_risk_study(
            _study(tmp_path, train=False), base=base_cfg(), protocol=PROTO, progress=False
        )
    # a folder named for PPO seed 0 holding a CVaR-PPO run is refused
    d = _pretrain(tmp_path / "w", RunSpec("cvar-ppo", 0.25, 0), BATCH)
    wrong = d.parent / "ppo_s0"
    d.rename(wrong)
    with pytest.raises(ValueError, match="folder name says ppo"):
        run_state(wrong, RunSpec("ppo", 1.0, 0), STEPS)
    (tmp_path / "afile").write_text("x")
    with pytest.raises(ValueError, match="is a regular file; give a folder"):
        run_risk_study(RiskStudy(out=str(tmp_path / "afile")), base=base_cfg(), progress=False)
    assert json.loads(json.dumps(RunSpec("ppo", 1.0, 3).name)) == "ppo_s3"


def test_go2_conditions_are_nominal_and_the_eight_perturbations():
    from riskloco.envs.scenarios import PAPER_SCENARIOS
    from riskloco.rl.config import Go2EnvConfig
    from riskloco.studies.risk import eval_conditions

    conds = eval_conditions(Go2EnvConfig(num_envs=4), EvalProtocol("t", 16, 20, 10), "fast", 3)
    assert [p for p, *_ in conds["nominal"]] == ["nominal"] and conds["nominal"][0][2] == 16
    assert [p for p, *_ in conds["perturbed"]] == list(PAPER_SCENARIOS)
    assert all(k == 2 for *_, k in conds["perturbed"])  # 16 worlds shared among eight
    env = conds["perturbed"][0][1]()  # a real Go2 env in that scenario, seeded 3
    try:
        assert env.num_envs == 2 and env.cfg.scenario == PAPER_SCENARIOS[0]
        assert env.cfg.seed == 3 and env.cfg.commands.curriculum is False
    finally:
        env.close()


def test_missing_cvar_runs_share_their_seeds_ppo_warmup(tmp_path):
    """With a lambda warm-up that ends on a saved PPO checkpoint, the study's missing CVaR-PPO
    runs start from it (the sweep's shared warm-up) and are marked with the config hash."""
    from riskloco.rl.config import RiskConfig
    from riskloco.rl.risk import LagrangianConfig
    from riskloco.studies.risk import run_specs, train_runs

    b = base_cfg()
    b = replace(
        b,
        risk=RiskConfig(lagrangian=LagrangianConfig(lam_warmup_iters=1)),
        runner=replace(b.runner, save_interval=1),
    )
    specs = run_specs([0.25], 1)
    rows = train_runs(specs, tmp_path, 3 * BATCH, b, progress=False)
    assert (rows["env_steps"] == 3 * BATCH).all()
    cvar = tmp_path / "cvar-ppo_a0.25_s0"
    assert "ppo_s0" in (cvar / "WARM_START").read_text()
    assert json.loads((cvar / "DONE").read_text())["config_hash"]
    assert not (tmp_path / "ppo_s0" / "WARM_START").exists()


def test_per_seed_table_is_written_by_the_study(study):
    # risk_per_seed.csv (one row per condition and run) comes from the study itself
    _out, paths = study
    per = pd.read_csv(paths["per_seed"])
    eps = pd.read_csv(paths["episodes"])
    assert len(per) == eps.groupby(["condition", "run"]).ngroups
    row = per.iloc[0]
    g = eps[(eps["condition"] == row["condition"]) & (eps["run"] == row["run"])]
    assert row["episodes"] == len(g)
    assert row["mean"] == pytest.approx(round(g["return"].mean(), 4), abs=1e-12)
    assert row["fall_rate"] == pytest.approx(round(g["terminated"].mean(), 4), abs=1e-12)


def test_finished_runs_records_are_copied_for_committing(study, tmp_path):
    # train_runs(records=...) on the finished study: each run with a DONE marker gets its
    # small records (no checkpoint) byte for byte; the pre-trained run without one gets none
    from riskloco.studies.risk import train_runs

    out, _paths = study
    specs = run_specs((0.05, 0.25), 2)
    rec = tmp_path / "records"
    train_runs(specs, out / "runs", STEPS, base_cfg(), train=False, progress=False, records=rec)
    for s in specs:
        src, dst = out / "runs" / s.name, rec / s.name
        if not (src / "DONE").is_file():
            assert not dst.exists()
            continue
        got = sorted(p.name for p in dst.iterdir())
        assert got == sorted(n for n in RECORD_FILES if (src / n).is_file())
        assert "metrics.csv" in got and "DONE" in got
        for n in got:
            assert (dst / n).read_bytes() == (src / n).read_bytes()
    assert sorted(p.name for p in rec.iterdir()) == sorted(
        s.name for s in specs if (out / "runs" / s.name / "DONE").is_file()
    )
    assert copy_records(tmp_path / "nothing", tmp_path / "x") == []


def test_evaluation_parts_are_reused_only_while_their_key_matches(study, monkeypatch):
    import riskloco.studies.risk.evaluation as dr

    out, paths = study
    runs = pd.read_csv(paths["runs"])
    parts = out / "eval_parts"
    assert sorted(p.stem for p in parts.glob("*.csv")) == sorted(runs["run"])
    fresh = dr.evaluate_runs(runs, out / "runs", PROTO, "fast", 0, progress=False)
    evaluated: list[str] = []
    real = dr._evaluate_run

    def counting(r, *a, **k):
        evaluated.append(r.run)
        return real(r, *a, **k)

    monkeypatch.setattr(dr, "_evaluate_run", counting)
    reused = dr.evaluate_runs(runs, out / "runs", PROTO, "fast", 0, False, parts_dir=parts)
    assert evaluated == []  # every part matched
    pd.testing.assert_frame_equal(reused, fresh, check_dtype=False)
    # a part stored for other worlds is evaluated again, and only that one
    victim = runs["run"].iloc[0]
    key = json.loads((parts / f"{victim}.json").read_text())
    (parts / f"{victim}.json").write_text(json.dumps({**key, "seed": 99}))
    again = dr.evaluate_runs(runs, out / "runs", PROTO, "fast", 0, False, parts_dir=parts)
    assert evaluated == [victim]
    pd.testing.assert_frame_equal(again, fresh, check_dtype=False)
    # another checkpoint under the same name: a new key (its bytes are hashed)
    ck = out / "runs" / victim / "checkpoints" / "last.pt"
    k0 = dr.eval_part_key(str(ck), PROTO, "fast", 0, {"nominal": []}, base_cfg().env)
    original = ck.read_bytes()
    try:
        ck.write_bytes(original + b"\0")
        k1 = dr.eval_part_key(str(ck), PROTO, "fast", 0, {"nominal": []}, base_cfg().env)
    finally:
        ck.write_bytes(original)
    assert k0["checkpoint_sha256"] != k1["checkpoint_sha256"]


def test_an_interim_report_skips_the_unfinished_runs_and_lists_them(tmp_path):
    _pretrain(tmp_path, RunSpec("ppo", 1.0, 0), STEPS)
    kw = dict(seeds=1, alphas=(0.05,), train=False)
    with pytest.raises(ValueError, match="--unfinished skip"):
        run_risk_study(_study(tmp_path, **kw), base=base_cfg(), protocol=PROTO, progress=False)
    paths = run_risk_study(
        _study(tmp_path, unfinished="skip", **kw), base=base_cfg(), protocol=PROTO, progress=False
    )
    assert list(pd.read_csv(paths["runs"])["run"]) == ["ppo_s0"]
    assert not (tmp_path / "runs" / "cvar-ppo_a0.05_s0").exists()  # nothing trained
    assert "**Interim: 1 run(s) of the grid were not finished" in paths["report"].read_text()
    assert "cvar-ppo_a0.05_s0" in paths["report"].read_text()
    empty = tmp_path / "empty"
    with pytest.raises(ValueError, match="no run of the study is finished"):
        run_risk_study(_study(empty, unfinished="skip", **kw), base=base_cfg(), protocol=PROTO,
                       progress=False)  # fmt: skip
    # a second study folder scores the same runs (--runs): its own report, the runs untouched
    runs_before = sorted(p.relative_to(tmp_path) for p in (tmp_path / "runs").rglob("*"))
    other = tmp_path / "other"
    study = _study(other, unfinished="skip", runs=str(tmp_path / "runs"), **kw)
    again = run_risk_study(study, base=base_cfg(), protocol=PROTO, progress=False)
    assert again["report"].parent == other and not (other / "runs").exists()
    assert list(pd.read_csv(again["runs"])["run"]) == ["ppo_s0"]
    assert sorted(p.relative_to(tmp_path) for p in (tmp_path / "runs").rglob("*")) == runs_before


def test_the_former_module_re_exports_the_study():
    # riskloco.studies.dose_response is the package riskloco.studies.risk under its old name
    import riskloco.studies.dose_response as old
    import riskloco.studies.risk as risk
    from riskloco.studies.registry import STUDIES

    assert old.__all__ == risk.__all__
    for name in risk.__all__:
        assert getattr(old, name) is getattr(risk, name), name
    assert STUDIES["risk"].load() is old.run
