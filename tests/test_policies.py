"""The shipped family's manifest: plain members are their files; members that are levels of
one alpha-conditioned network are ``FILE@ALPHA``, as every command takes them."""

from __future__ import annotations

import json
from pathlib import Path

import riskloco.policies as P


def test_the_shipped_family_is_its_files_in_manifest_order():
    fam = P.shipped_family()
    assert [Path(f).name for f in fam] == [m["file"] for m in P.manifest()]
    assert all("@" not in f and Path(f).is_file() for f in fam)


def test_levels_of_one_conditioned_network_are_specs(tmp_path, monkeypatch):
    (tmp_path / "alpha_dppo.pt").write_bytes(b"x")
    (tmp_path / "ppo.pt").write_bytes(b"x")
    (tmp_path / "fixed.pt").write_bytes(b"x")
    members = [
        {
            "label": "alpha=0.05",
            "algo": "alpha-dppo",
            "alpha": 0.05,
            "file": "alpha_dppo.pt",
            "conditioned": True,
        },
        {
            "label": "alpha=1",
            "algo": "alpha-dppo",
            "alpha": 1.0,
            "file": "alpha_dppo.pt",
            "conditioned": True,
        },
        # alpha-DPPO trained at one fixed alpha: a plain file
        {"label": "fixed", "algo": "alpha-dppo", "alpha": 0.25, "file": "fixed.pt"},
        {"label": "PPO", "algo": "ppo", "alpha": 1.0, "file": "ppo.pt"},
        {"label": "gone", "algo": "ppo", "alpha": 1.0, "file": "missing.pt"},
    ]
    (tmp_path / "MANIFEST.json").write_text(json.dumps({"members": members}))
    monkeypatch.setattr(P, "DIR", tmp_path)
    assert P.shipped_family() == [
        f"{tmp_path / 'alpha_dppo.pt'}@0.05",
        f"{tmp_path / 'alpha_dppo.pt'}@1",
        str(tmp_path / "fixed.pt"),
        str(tmp_path / "ppo.pt"),
    ]
