"""The demo names each policy by its file and, for a conditioned checkpoint, its level."""

from __future__ import annotations

import pandas as pd

from riskloco.studies.pipeline.demo import spec_name


def test_spec_name_keeps_the_risk_level_and_drops_the_suffix(tmp_path):
    ck = tmp_path / "last.pt"
    ck.write_bytes(b"x")
    assert spec_name(str(ck)) == "last"
    assert spec_name(f"{ck}@0.05") == "last@0.05"  # Path.stem alone gave "last.pt@0"
    assert spec_name(f"{ck}@1") == "last@1"
    assert spec_name("runs/ppo_s0/checkpoints/ckpt_000100.pt") == "ckpt_000100"


def test_the_bandit_turns_one_networks_knob_on_the_ramp_and_grass(tmp_path, monkeypatch):
    from riskloco.studies.pipeline.demo import demo_scenes, levels_of_one_network

    monkeypatch.chdir(tmp_path)
    a, b = tmp_path / "a.pt", tmp_path / "b.pt"
    for f in (a, b):
        f.write_bytes(b"x")
    levels = [f"{a}@0.05", f"{a}@0.25", f"{a}@1"]
    assert levels_of_one_network(levels) and demo_scenes(levels) == "ramp,grass"
    assert levels_of_one_network([f"./{a.relative_to(tmp_path)}@0.05", f"{a}@1"])  # one file
    repeated = [f"{a}@0.05", f"{a}@0.05"]  # one level twice is no knob
    for family in ([str(a), str(b)], [f"{a}@0.05", f"{b}@1"], [f"{a}@0.05", str(a)], levels[:1],
                   repeated):  # fmt: skip
        assert not levels_of_one_network(family) and demo_scenes(family) == "flat,ramp"


def test_the_demo_of_one_conditioned_network(conditioned, tmp_path, monkeypatch, capsys):
    """``demo --checkpoints CKPT@0.05,1`` (the comma form expanded): the knob in the report,
    its figure linked where it is, and the bandit among the levels on the ramp and grass."""
    from dataclasses import replace

    import riskloco.studies.pipeline.demo as D
    from riskloco.studies.core import protocols as P

    monkeypatch.setitem(P.PROTOCOLS, "demo", P.EvalProtocol("demo", 4, 20, 10))
    real = D.bandit_config
    monkeypatch.setattr(D, "bandit_config", lambda out, arms: replace(
        real(out, arms), trials=2, block_steps=5, total_steps=20, reference_steps=10))  # fmt: skip
    report = D.run_demo(str(tmp_path), [f"{conditioned}@0.05,1"], video=False)
    text = report.read_text()
    assert "Policies: last@0.05, last@1." in text
    assert "## The risk knob" in text and "](robustness/knob.png)" in text
    assert (tmp_path / "robustness" / "knob.png").is_file()
    assert "](robustness/robustness.png)" in text and "](robustness.png)" not in text
    scenes = set(pd.read_csv(tmp_path / "bandit" / "bandit_regret.csv")["scene"])
    assert scenes == {"ramp", "grass"}
    assert "arms (one network's levels): last@0.05, last@1" in capsys.readouterr().out
