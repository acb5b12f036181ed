"""The demo names each policy by its file and, for a conditioned checkpoint, its level."""

from __future__ import annotations

from riskloco.studies.pipeline.demo import spec_name


def test_spec_name_keeps_the_risk_level_and_drops_the_suffix(tmp_path):
    ck = tmp_path / "last.pt"
    ck.write_bytes(b"x")
    assert spec_name(str(ck)) == "last"
    assert spec_name(f"{ck}@0.05") == "last@0.05"  # Path.stem alone gave "last.pt@0"
    assert spec_name(f"{ck}@1") == "last@1"
    assert spec_name("runs/ppo_s0/checkpoints/ckpt_000100.pt") == "ckpt_000100"
