"""The study registry: every study is one typed config and one ``run(cfg) -> paths``, and
``riskloco study NAME`` dispatches through it."""

from __future__ import annotations

import dataclasses
import inspect
import typing
from pathlib import Path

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
