"""The config hash: what shapes a run, and fields added later that must not change the hash
of the runs trained before them."""

from __future__ import annotations

import json
from dataclasses import dataclass, replace

import pytest

import riskloco.rl.config as C
from riskloco.rl.config import PPOConfig, TrainConfig, config_hash, shaping_dict

#: the hash of the default TrainConfig (PPO on the Go2), as the screen's runs record it for
#: their own configs: a change here means every finished run of a study is refused
DEFAULT_PPO = TrainConfig()


def test_runner_and_budget_do_not_shape_a_run():
    a = TrainConfig()
    b = replace(a, total_steps=123, runner=replace(a.runner, run_name="x", progress=False))
    assert config_hash(a) == config_hash(b)
    assert config_hash(a) != config_hash(replace(a, ppo=replace(a.ppo, gamma=0.98)))


def test_a_field_added_later_keeps_old_hashes_at_its_neutral_value(monkeypatch):
    # a later field, simulated: PPOConfig gains 'later' (False reproduces the old trainer)
    @dataclass(frozen=True)
    class NewPPO(PPOConfig):
        later: bool = False

    old = TrainConfig()
    before = config_hash(old)
    new = replace(old, ppo=NewPPO(**{f: getattr(old.ppo, f) for f in old.ppo.__dataclass_fields__}))
    assert "later" in shaping_dict(new)["ppo"]
    assert config_hash(new) != before  # without the registry, every old run would be refused
    monkeypatch.setattr(C, "HASH_NEUTRAL", {**C.HASH_NEUTRAL, "ppo.later": False})
    assert config_hash(new) == before  # at its neutral value: the old hash
    on = replace(new, ppo=replace(new.ppo, later=True))
    assert config_hash(on) != before  # the new behaviour is a new run
    assert shaping_dict(on)["ppo"]["later"] is True


@pytest.mark.parametrize("field,on", [("symmetry", "augment"), ("overlap", True)])
def test_the_trainer_options_added_later_are_hash_neutral_off_and_shape_a_run_on(field, on):
    old = TrainConfig()
    assert field not in shaping_dict(old)["ppo"]
    changed = replace(old, ppo=replace(old.ppo, **{field: on}))
    assert config_hash(changed) != config_hash(old)
    assert shaping_dict(changed)["ppo"][field] == on


def test_neutral_paths_that_are_absent_are_ignored(monkeypatch):
    monkeypatch.setattr(
        C, "HASH_NEUTRAL", {**C.HASH_NEUTRAL, "nothing.here": 1, "ppo.no_such_field": 0}
    )
    assert config_hash(DEFAULT_PPO) == config_hash(TrainConfig())
    json.dumps(shaping_dict(DEFAULT_PPO))  # still a plain tree


@pytest.mark.parametrize("algo", ["ppo", "cvar-ppo"])
def test_shaping_dict_is_canonical(algo):
    cfg = TrainConfig(algo=algo)
    assert shaping_dict(cfg) == shaping_dict(TrainConfig(algo=algo))
    assert ("risk" in shaping_dict(cfg)) == (algo != "ppo")


def test_the_screens_ppo_hash_is_stable():
    """The risk screen's PPO runs (results/risk_study/screen/records/ppo_s0/DONE) were trained
    with this hash; a change to a shaping default would make the screen refuse them. If the
    change is deliberate, it starts a new screen: say so in docs/risk.md and update this."""
    from pathlib import Path

    from riskloco.rl.config import Go2EnvConfig
    from riskloco.studies.risk.runs import RunSpec, _train_config

    base = TrainConfig(env=Go2EnvConfig(num_envs=1024), total_steps=8_000_000)
    cfg = _train_config(base, RunSpec("ppo", 1.0, 0), Path("runs"), 8_000_000, False)
    assert config_hash(cfg) == "9e6a4b0abc041c6e"
    rec = Path(__file__).resolve().parents[2] / "results/risk_study/screen/records/ppo_s0/DONE"
    if rec.is_file():
        assert json.loads(rec.read_text())["config_hash"] == config_hash(cfg)
