"""The study registry: every study is one typed config and one ``run(cfg) -> paths``, and
``riskloco study NAME`` dispatches through it."""

from __future__ import annotations

import dataclasses
import inspect
import typing
from pathlib import Path

import pytest

from riskloco.domains import Checked
from riskloco.studies.registry import STUDIES


def test_every_study_is_one_config_and_one_run_of_it():
    assert set(STUDIES) == {
        "training",
        "robustness",
        "hardware",
        "bandit",
        "risk",
        "alpha",
        "convergence",
        "reread",
    }
    for name, study in STUDIES.items():
        assert dataclasses.is_dataclass(study.config) and issubclass(study.config, Checked), name
        run = study.load()
        hints = typing.get_type_hints(run)
        assert list(inspect.signature(run).parameters) == ["cfg"], name
        assert hints["cfg"] is study.config, name
        assert hints["return"] == dict[str, Path], name
        assert (run.__doc__ or "").strip(), name  # the line `riskloco study --help` shows


def test_the_cli_lists_and_runs_the_registered_studies(capsys, monkeypatch, tmp_path):
    from riskloco.cli import main

    assert main(["study", "--help"]) == 0
    listing = capsys.readouterr().out
    for name, study in STUDIES.items():
        first = " ".join(study.load().__doc__.strip().split("\n\n")[0].split())
        assert f"  {name:<11s} {first}" in listing

    seen = []

    def fake_run(cfg):
        seen.append(cfg)
        return {"report": Path(cfg.out) / "hardware.md"}

    monkeypatch.setattr("riskloco.studies.hardware.run", fake_run)
    fake_run.__doc__ = "fake"
    out = tmp_path / "hw"
    assert main(["study", "hardware", "--trials", "3", "--out", str(out)]) == 0
    assert seen == [STUDIES["hardware"].config(trials=3, out=str(out))]
    assert capsys.readouterr().out == f"report: {out / 'hardware.md'}\n"
    assert main(["study", "hardware", "--trials", "0"]) == 2  # the domain, named by its flag
    assert "--trials" in capsys.readouterr().err


def test_the_fields_the_pipeline_sets_reach_the_studies(monkeypatch, tmp_path):
    # what reproduce and demo used to pass by hand travels in the typed configs now
    import riskloco.studies.bandit_study as B
    import riskloco.studies.hardware as H
    import riskloco.studies.robustness as R
    from riskloco.studies.core.configs import BanditStudy, HardwareStudy, RobustnessStudy
    from riskloco.studies.registry import run_study

    got: dict[str, dict] = {}

    def capture(name):
        def fn(*args, **kwargs):
            got[name] = kwargs
            return {}

        return fn

    monkeypatch.setattr(H, "run_hardware", capture("hardware"))
    monkeypatch.setattr(R, "run_robustness", capture("robustness"))
    monkeypatch.setattr(B, "run_bandit_study", capture("bandit"))
    monkeypatch.setattr(B, "paper_arms", lambda ckpts: list(ckpts))
    run_study("hardware", HardwareStudy(out=str(tmp_path / "h"), time_limit_scale=0.1))
    assert {k: t.time_limit_s for k, t in got["hardware"]["tasks"].items()} == {
        k: t.time_limit_s * 0.1 for k, t in H.TASKS.items()
    }
    run_study("hardware", HardwareStudy(out=str(tmp_path / "h")))
    assert got["hardware"]["tasks"] is None  # the scenes' own limits
    run_study("robustness", RobustnessStudy(out=str(tmp_path / "r"), reuse=False))
    assert got["robustness"]["reuse"] is False
    run_study("bandit", BanditStudy(out=str(tmp_path / "b"), reference_steps=500))
    assert got["bandit"]["reference_steps"] == 500
    with pytest.raises(ValueError, match="takes a HardwareStudy"):
        run_study("hardware", BanditStudy())
    with pytest.raises(ValueError, match="unknown study 'nope'"):
        run_study("nope", BanditStudy())
