"""`riskloco reproduce`: the smoke scale end to end (what CI runs: every study writes its
files and the report carries the paper's numbers beside the measured ones), and `--only
STEP`, which runs one step alone (the studies replaced by recorders)."""

from __future__ import annotations

from pathlib import Path

import pytest

import riskloco.studies.pipeline.reproduce as rp
from riskloco.cli import main
from riskloco.studies.pipeline.reproduce import STEPS, run_reproduce
from riskloco.studies.registry import STUDIES


def test_reproduce_smoke(tmp_path):
    report = run_reproduce("smoke", str(tmp_path))
    text = report.read_text()
    for section in (
        "Training comparison",
        "Robustness",
        "Hardware study",
        "Online selection",
        "Dose response",
    ):
        assert section in text
    assert "Checks of the paper's claims" in text
    assert "18.0 ± 5.0" in text  # the paper's hardware table beside ours
    for f in (
        "training/training_curves.csv",
        "robustness/robustness_summary.csv",
        "robustness/robustness.png",
        "hardware/hardware_table_fast.csv",
        "hardware/hardware_table_accurate.csv",
        "bandit/bandit_selection_probability.csv",
        "risk/risk.md",
        "risk/risk_summary.csv",
    ):
        assert (tmp_path / f).is_file(), f
    # a second run skips every finished step
    again = run_reproduce("smoke", str(tmp_path))
    assert again == report


@pytest.fixture
def recorded(monkeypatch, tmp_path):
    """Every study of the pipeline replaced by a recorder: ``calls`` lists the step names in
    the order they ran; each writes one file so that the step has a path to record."""
    calls: list[str] = []

    def recorder(name: str):
        def fn():
            calls.append(name)
            p = tmp_path / "out" / f"{name}.txt"
            p.parent.mkdir(parents=True, exist_ok=True)
            p.write_text(name)
            return {"file": p}

        return fn

    def study(name, cfg):
        # every study step is one study's run(cfg): the hardware study runs once per variant
        step = f"hardware_{cfg.variant}" if name == "hardware" else name
        assert isinstance(cfg, STUDIES[name].config), (name, cfg)
        return recorder(step)()

    def family(spec, root, scale, address, workers, log=print, train=True):
        calls.append("family" if train else "family (as found)")
        return ["a.pt", "b.pt"]

    def report(out, scale):
        calls.append("report")
        return Path(out) / "REPORT.md"

    monkeypatch.setattr(rp, "family_checkpoints", family)
    monkeypatch.setattr(rp, "run_study", study)
    monkeypatch.setattr(rp, "paper_arms", lambda ckpts: list(ckpts))
    monkeypatch.setattr(rp, "write_report", report)
    return calls


def test_every_step_runs_in_order(recorded, tmp_path):
    path = run_reproduce("smoke", tmp_path / "out", progress=False)
    assert path == tmp_path / "out" / "REPORT.md"
    assert recorded == list(STEPS)


@pytest.mark.parametrize("step", [s for s in STEPS if s != "family"])
def test_only_runs_that_step(recorded, tmp_path, step):
    out = tmp_path / "out"
    res = run_reproduce("smoke", out, progress=False, only=step)
    uses_family = step in ("robustness", "hardware_fast", "hardware_accurate", "bandit")
    # a step that uses the family takes it as it is: the family is not trained for it
    assert recorded == (["family (as found)"] if uses_family else []) + [step]
    assert res == (out / "REPORT.md" if step == "report" else out)


def test_only_family_trains_the_family_alone(recorded, tmp_path):
    assert run_reproduce("smoke", tmp_path / "out", progress=False, only="family")
    assert recorded == ["family"]


def test_only_skips_a_step_done_earlier(recorded, tmp_path):
    run_reproduce("smoke", tmp_path / "out", progress=False, only="risk")
    run_reproduce("smoke", tmp_path / "out", progress=False, only="risk")
    assert recorded == ["risk"]


def test_only_rejects_an_unknown_step_with_the_list(recorded, tmp_path):
    with pytest.raises(ValueError) as e:
        run_reproduce("smoke", tmp_path / "out", progress=False, only="bandits")
    msg = str(e.value)
    assert "--only" in msg and "'bandits'" in msg
    for s in STEPS:
        assert s in msg
    assert recorded == []
    assert not (tmp_path / "out").exists()


def test_only_on_the_command_line(recorded, tmp_path, capsys):
    out = tmp_path / "cli"
    assert main(["reproduce", "--out", str(out), "--only", "risk"]) == 0
    assert recorded == ["risk"]
    assert main(["reproduce", "--out", str(out), "--only", "nope"]) == 2
    err = capsys.readouterr().err
    assert "nope" in err and "hardware_accurate" in err and "Traceback" not in err


def test_a_step_that_uses_the_family_needs_it_trained(tmp_path):
    # no recorders: the real family lookup, on an empty folder
    with pytest.raises(ValueError, match="not trained .*--only family"):
        run_reproduce("smoke", tmp_path / "out", progress=False, only="robustness")


def test_the_risk_step_is_the_dose_response_study_of_the_scale(tmp_path):
    study, base = rp.risk_setup(rp.SCALES["local"], tmp_path)
    # the local scale's study is `riskloco study risk` with its defaults (results/risk_study)
    from riskloco.studies.core.configs import RiskStudy

    default = RiskStudy()
    for f in ("alphas", "seeds", "steps", "num_envs", "protocol"):
        assert getattr(study, f) == getattr(default, f), f
    assert study.out == str(tmp_path / "risk")
    assert base.env.num_envs == default.num_envs


def test_the_help_names_every_step():
    import riskloco.commands as cm

    only = cm.reproduce.__doc__.split("only:")[1]
    for s in STEPS:
        assert s in only, s


def test_each_step_is_a_study_run_with_the_scales_config(monkeypatch, tmp_path):
    # the configs the pipeline hands each study's run(cfg): the scale's budgets, the base
    # TrainConfigs of training_setup / risk_setup, the family as the checkpoints
    seen: dict[str, object] = {}
    monkeypatch.setattr(rp, "paper_arms", lambda ckpts: list(ckpts)[:2])
    sc = rp.SCALES["smoke"]
    steps = rp._study_steps(sc, tmp_path, ["a.pt", "b.pt", "c.pt"], 1)
    monkeypatch.setattr(rp, "run_study", lambda name, cfg: seen.setdefault(name, cfg) and {})
    for name in ("training", "robustness", "hardware_fast", "bandit", "risk"):
        steps[name]()
    study, base = rp.training_setup(sc, tmp_path)
    assert seen["training"].base == base and seen["training"].steps == study.steps
    risk, risk_base = rp.risk_setup(sc, tmp_path)
    assert seen["risk"].base == risk_base and seen["risk"].out == risk.out
    assert seen["robustness"].checkpoints == ("a.pt", "b.pt", "c.pt")
    assert seen["robustness"].scenarios == sc.scenarios
    assert seen["robustness"].protocol == sc.protocol
    hw = seen["hardware"]
    assert hw.variant == "fast" and hw.trials == sc.hardware_trials
    assert hw.time_limit_scale == sc.hardware_limit_scale
    bandit = seen["bandit"]
    assert bandit.checkpoints == ("a.pt", "b.pt")
    assert (bandit.trials, bandit.total_steps, bandit.reference_steps) == (
        sc.bandit_trials,
        sc.bandit_steps,
        sc.bandit_reference_steps,
    )
