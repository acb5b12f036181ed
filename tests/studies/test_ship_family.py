"""scripts/ship_family.py: a family of one conditioned network's levels beside PPO, shipped from
a run folder and from a study's records, becomes the manifest the commands read."""

from __future__ import annotations

import importlib.util
import json
from functools import partial
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture
def ship(monkeypatch, tmp_path):
    spec = importlib.util.spec_from_file_location(
        "ship_family", ROOT / "scripts" / "ship_family.py"
    )
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    pkg = tmp_path / "policies"
    pkg.mkdir()
    (pkg / "cvar_ppo_a0.05.pt").write_bytes(b"old")  # the old family's files
    (pkg / "cvar_ppo_a0.05.json").write_text("{}")
    monkeypatch.setattr(mod, "DIR", pkg)
    monkeypatch.setattr(mod, "walk_metrics", partial(mod.walk_metrics, num_worlds=2, seconds=0.2))
    import riskloco.policies as P

    monkeypatch.setattr(P, "DIR", pkg)
    return mod


def test_a_conditioned_network_and_ppo_become_the_shipped_family(ship, conditioned, family,
                                                                  tmp_path):  # fmt: skip
    from riskloco.policies import manifest, shipped_family
    from riskloco.studies.alpha_study import save_records
    from riskloco.studies.bandit_study import paper_arms

    records = tmp_path / "records"
    save_records(conditioned.parent.parent, records)  # policy.pt, metrics.csv, config.json
    ppo_run = Path(family["ppo"]).parent.parent
    ship.main([f"{records}@0.05,0.25,1:riskloco study alpha", f"{ppo_run}:riskloco train"])
    pkg = ship.DIR
    assert sorted(p.name for p in pkg.iterdir()) == [
        "MANIFEST.json", "alpha_dppo.json", "alpha_dppo.pt", "ppo.json", "ppo.pt"]  # fmt: skip
    members = manifest()
    assert [(m["label"], m["alpha"], m.get("conditioned", False)) for m in members] == [
        ("alpha-dppo alpha=0.05", 0.05, True),
        ("alpha-dppo alpha=0.25", 0.25, True),
        ("alpha-dppo", 1.0, True),
        ("PPO", 1.0, False),
    ]
    fam = shipped_family()
    net = str(pkg / "alpha_dppo.pt")
    assert fam == [f"{net}@0.05", f"{net}@0.25", f"{net}@1", str(pkg / "ppo.pt")]
    assert paper_arms(fam) == fam[:3]  # the bandit turns the network's knob
    rec = json.loads((pkg / "alpha_dppo.json").read_text())
    assert rec["levels"] == [0.05, 0.25, 1.0] and set(rec["walk_check"]) == set(rec["labels"])
    assert json.loads((pkg / "ppo.json").read_text())["label"] == "PPO"


def test_levels_must_match_the_checkpoint(ship, conditioned, family):
    with pytest.raises(SystemExit, match="needs levels"):
        ship.main([f"{conditioned.parent.parent}:x"])
    with pytest.raises(SystemExit, match="takes no levels"):
        ship.main([f"{Path(family['ppo']).parent.parent}@0.25:x"])
    with pytest.raises(SystemExit, match=r"in \(0, 1\]"):
        ship.main([f"{conditioned.parent.parent}@0:x"])
    with pytest.raises(SystemExit, match="neither"):
        ship.main(["/nonexistent:x"])
    assert (ship.DIR / "cvar_ppo_a0.05.pt").read_bytes() == b"old"  # nothing shipped, nothing lost
