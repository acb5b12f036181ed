"""Evaluation: the episode table, its summary (mean, CVaR, intervals) and the labels."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest
import torch

from riskloco.envs.velocity import VelocityEnv
from riskloco.studies.core.evaluate import (
    EPISODE_COLUMNS,
    PROTOCOLS,
    EvalProtocol,
    PolicyId,
    eval_env_config,
    evaluate,
    get_protocol,
    policy_label,
    summarize,
    t95,
)

TINY = EvalProtocol("tiny", num_envs=6, num_steps=40, episode_steps=20)


@pytest.fixture(scope="module")
def episodes(family):
    ckpts = [family["ppo"], family["a0.05_s1"], family["a0.05_s2"]]
    return evaluate(ckpts, ["nominal"], TINY, progress=False)


def test_episode_table_columns_and_labels(episodes, family):
    assert list(episodes.columns) == list(EPISODE_COLUMNS)
    assert set(episodes["policy"]) == {"PPO", "alpha=0.05"}
    assert set(episodes.loc[episodes["policy"] == "PPO", "alpha"]) == {1.0}
    assert set(episodes.loc[episodes["policy"] == "alpha=0.05", "algo"]) == {"cvar-ppo"}
    assert set(episodes.loc[episodes["policy"] == "alpha=0.05", "seed"]) == {1, 2}
    assert set(episodes["checkpoint"]) == {str(family[k]) for k in ("ppo", "a0.05_s1", "a0.05_s2")}
    assert set(episodes["scenario"]) == {"nominal"}
    assert np.isfinite(episodes["return"]).all()
    assert (episodes["return"] >= 0).all()  # the per-step reward is clipped at 0


def test_episode_lengths_follow_the_protocol(episodes):
    # time-outs last exactly episode_steps; falls end earlier
    timeouts = episodes[~episodes["terminated"]]
    assert (timeouts["length"] == TINY.episode_steps).all()
    assert (episodes["length"] <= TINY.episode_steps).all()
    # no world's completed episodes add up to more than the steps it ran
    used = episodes.groupby(["policy", "seed", "world"])["length"].sum()
    assert (used <= TINY.num_steps).all()
    assert set(episodes["world"]) <= set(range(TINY.num_envs))
    # every world finishes at least one episode (episode_steps <= num_steps)
    assert episodes.groupby(["policy", "seed"])["world"].nunique().eq(TINY.num_envs).all()


def test_summary_cvar_below_mean_and_finite_intervals(episodes):
    s = summarize(episodes, alphas=(0.1, 0.25))
    assert list(s.columns) == [
        "policy", "scenario", "seeds", "episodes",
        "mean", "mean_ci", "cvar_0.1", "cvar_0.1_ci", "cvar_0.25", "cvar_0.25_ci",
        "fall_rate", "fall_rate_ci", "spawn_fall_rate", "spawn_fall_rate_ci",
        "walk_fall_rate", "walk_fall_rate_ci",
    ]  # fmt: skip
    assert (s["cvar_0.1"] <= s["cvar_0.25"] + 1e-12).all()
    assert (s["cvar_0.25"] <= s["mean"] + 1e-12).all()
    assert s["fall_rate"].between(0, 1).all()
    two = s[s["policy"] == "alpha=0.05"].iloc[0]
    assert two["seeds"] == 2
    assert two["episodes"] == (episodes["policy"] == "alpha=0.05").sum()
    for c in ("mean_ci", "cvar_0.1_ci", "cvar_0.25_ci", "fall_rate_ci"):
        assert math.isfinite(two[c]) and two[c] >= 0
    one = s[s["policy"] == "PPO"].iloc[0]  # one seed: bootstrap over its episodes
    assert one["seeds"] == 1 and math.isfinite(one["mean_ci"]) and one["mean_ci"] >= 0


def test_summary_student_t_interval_over_seeds():
    # two seeds whose episodes all return 1 and 3: mean 2, sample std sqrt(2), so the
    # 95% half width is t(1 dof) * sqrt(2) / sqrt(2) = 12.706
    ep = pd.DataFrame(
        {
            "policy": "alpha=0.1",
            "seed": [0, 0, 1, 1],
            "scenario": "nominal",
            "return": [1.0, 1.0, 3.0, 3.0],
            "terminated": [False, True, False, False],
        }
    )
    s = summarize(ep, alphas=(0.5,)).iloc[0]
    assert s["mean"] == pytest.approx(2.0) and s["cvar_0.5"] == pytest.approx(2.0)
    assert s["mean_ci"] == pytest.approx(12.706)
    assert s["fall_rate"] == pytest.approx(0.25)  # 0.5 and 0.0 over the two seeds
    assert s["fall_rate_ci"] == pytest.approx(12.706 * 0.25)  # std sqrt(1/8), / sqrt(2)


def test_bootstrap_interval_is_zero_for_constant_returns():
    ep = pd.DataFrame(
        {"policy": "PPO", "seed": 0, "scenario": "push", "return": [2.0] * 10, "terminated": False}
    )
    s = summarize(ep).iloc[0]
    assert s["mean"] == 2.0 and s["mean_ci"] == 0.0 and s["cvar_0.1_ci"] == 0.0


def test_t95_matches_student_t_quantiles():
    for dof, ref in (
        (1, 12.706),
        (10, 2.228),
        (30, 2.042),
        (40, 2.021),
        (120, 1.980),
        (10**6, 1.960),
    ):
        assert t95(dof) == pytest.approx(ref, abs=1.5e-3)
    assert math.isnan(t95(0))


def test_protocols_and_env_config():
    assert get_protocol("smoke") is PROTOCOLS["smoke"]
    assert get_protocol(TINY) is TINY
    with pytest.raises(ValueError, match="unknown protocol 'nope'"):
        get_protocol("nope")
    with pytest.raises(ValueError, match="episode_steps"):
        EvalProtocol("bad", 4, 10, 20)
    with pytest.raises(ValueError, match="num_envs"):
        EvalProtocol("bad", 0, 10, 5)
    cfg = eval_env_config("push", TINY, variant="fast", seed=3)
    assert cfg.num_envs == TINY.num_envs and cfg.seed == 3 and cfg.scenario == "push"
    assert cfg.max_episode_steps == TINY.episode_steps
    assert cfg.commands.curriculum is False
    with pytest.raises(ValueError, match="known scenario"):
        eval_env_config("moon", TINY)


def test_policy_labels():
    def lab(algo, alpha):
        return policy_label(SimpleNamespace(algo=algo, alpha=alpha))

    assert lab("ppo", 1.0) == "PPO"
    assert lab("cvar-ppo", 0.05) == "alpha=0.05"
    assert lab("cvar-ppo", 0.25) == "alpha=0.25"
    assert lab("cppo", 0.25) == "cppo alpha=0.25"
    assert lab("cvar-ppo", 1.0) == "cvar-ppo"


class _Scripted:
    """A policy object as evaluate() accepts it: a callable that declares who it is (a
    scripted controller, no family member: its name is its label)."""

    def __init__(self, name, fn):
        self.name, self.fn = name, fn
        self.policy_id = PolicyId("scripted", 1.0, 0, name=name)

    def __call__(self, obs):
        return self.fn(obs)


def test_standing_still_beats_flailing():
    zero = _Scripted("zero", lambda obs: torch.zeros(obs.shape[0], 12))
    g = torch.Generator().manual_seed(0)
    flail = _Scripted(
        "flail", lambda obs: torch.where(torch.rand(obs.shape[0], 12, generator=g) < 0.5, -6.0, 6.0)
    )
    proto = EvalProtocol("t", num_envs=6, num_steps=60, episode_steps=30)
    ep = evaluate([zero, flail], ["nominal"], proto, progress=False)
    s = summarize(ep).set_index("policy")
    assert s.loc["zero", "mean"] > s.loc["flail", "mean"]
    assert s.loc["zero", "fall_rate"] < s.loc["flail", "fall_rate"]
    assert s.loc["flail", "fall_rate"] > 0.5
    assert set(ep["algo"]) == {"scripted"} and set(ep["alpha"]) == {1.0}


def _flail(seed: int) -> _Scripted:
    g = torch.Generator().manual_seed(seed)
    return _Scripted(
        "flail", lambda obs: torch.where(torch.rand(obs.shape[0], 12, generator=g) < 0.5, -6.0, 6.0)
    )


def test_long_protocol_keeps_one_spawn_per_world():
    # in MuJoCo: a flailing Go2 falls, is reset and falls again; the long protocol keeps
    # only each world's first episode (one spawn per world), which is the same episode the
    # resetting protocol saw first
    many = EvalProtocol("t", num_envs=4, num_steps=120, episode_steps=120)
    once = EvalProtocol("t", num_envs=4, num_steps=120, episode_steps=120, first_only=True)
    a = evaluate([_flail(0)], ["nominal"], many, progress=False)
    b = evaluate([_flail(0)], ["nominal"], once, progress=False)
    assert a.groupby("world").size().max() > 1  # falls restart episodes without first_only
    assert sorted(b["world"]) == [0, 1, 2, 3]
    first = a.groupby("world", sort=True).head(1).sort_values("world").reset_index(drop=True)
    got = b.sort_values("world").reset_index(drop=True)
    pd.testing.assert_frame_equal(first[["world", "return", "length", "terminated"]],
                                  got[["world", "return", "length", "terminated"]])  # fmt: skip
    assert b["terminated"].all() and (b["length"] <= 50).all()  # it falls at the spawn
    s = summarize(b).iloc[0]
    assert s["spawn_fall_rate"] == 1.0 and s["fall_rate"] == 1.0
    assert math.isnan(s["walk_fall_rate"])  # no episode lived past the spawn
    long = PROTOCOLS["long"]
    assert long.first_only and long.episode_steps == long.num_steps == 1000
    assert "one episode each" in long.describe()
    assert long.per_part(32) == EvalProtocol("long", 32, 1000, 1000, first_only=True)


def test_same_worlds_for_every_policy():
    # the eval env is rebuilt from the same seed: one policy evaluated twice gives the
    # same episodes, and it matches a hand-run env with that config
    zero = _Scripted("zero", lambda obs: torch.zeros(obs.shape[0], 12))
    proto = EvalProtocol("t", num_envs=3, num_steps=20, episode_steps=10)
    a = evaluate([zero], ["nominal"], proto, progress=False)
    b = evaluate([zero], ["nominal"], proto, progress=False)
    pd.testing.assert_frame_equal(a, b)
    env = VelocityEnv(eval_env_config("nominal", proto))
    env.reset()
    total = torch.zeros(3, dtype=torch.float64)
    for _ in range(10):
        total += env.step(torch.zeros(3, 12))[2].double()
    first = a.groupby("world")["return"].first().to_numpy()
    np.testing.assert_allclose(first, total.numpy(), rtol=1e-6)


def test_evaluate_rejects_bad_input(family):
    with pytest.raises(ValueError, match="known scenario"):
        evaluate([family["ppo"]], ["moon"], TINY, progress=False)
    with pytest.raises(ValueError, match="at least one"):
        evaluate([], ["nominal"], TINY, progress=False)


def test_same_checkpoint_twice_is_refused_and_the_same_run_twice_warns(family, tmp_path):
    """The same checkpoint (its path twice, or a byte-identical copy) would count its episodes
    twice: refused before any simulation. Two policies of one training run (a loaded object
    beside its file here) are pooled as one seed, with a warning."""
    import shutil

    from riskloco.rl.checkpoint import load_policy

    proto = EvalProtocol("t", num_envs=2, num_steps=10, episode_steps=10)
    with pytest.raises(ValueError, match="is the same checkpoint as .*counted twice"):
        evaluate([family["ppo"], str(family["ppo"])], ["nominal"], proto, progress=False)
    copy = tmp_path / "copy.pt"
    shutil.copyfile(family["ppo"], copy)
    with pytest.raises(ValueError, match=r"copy\.pt is the same checkpoint as .*same content"):
        evaluate([family["ppo"], copy], ["nominal"], proto, progress=False)
    with pytest.warns(UserWarning, match="pooled as one seed"):
        ep = evaluate(
            [load_policy(family["ppo"]), str(family["ppo"])], ["nominal"], proto, progress=False
        )
    assert len(ep) == 4


# --------------------------------------------------------------------------------------
# run_evaluate: checks before simulating, per-policy results, progress
# --------------------------------------------------------------------------------------


def test_run_evaluate_checks_everything_before_simulating(family, tmp_path, monkeypatch):
    from riskloco.studies.core import evaluate as ev

    calls = []
    monkeypatch.setattr(ev, "rollout_returns", lambda *a, **k: calls.append(a) or 1 / 0)
    good = [str(family["ppo"])]
    afile = tmp_path / "afile"
    afile.write_text("x")
    bad_ckpt = tmp_path / "corrupt.pt"
    bad_ckpt.write_bytes(b"not a checkpoint")
    cases = [
        (dict(cvar_alpha=(0.1, 1.5)), r"--cvar-alpha must be a number in \(0, 1\], got 1.5"),
        (dict(cvar_alpha=()), "--cvar-alpha"),
        (dict(out=afile), "is a regular file; give a folder"),
        (dict(out=afile / "sub"), "regular file"),
        (dict(scenarios="moon"), "known scenario"),
        (dict(checkpoints=good + [str(bad_ckpt)]), "checkpoint .*corrupt.pt is corrupt"),
        (dict(checkpoints=good + [str(tmp_path / "nope.pt")]), "not found"),
        (dict(checkpoints=good + [str(tmp_path)]), "is a folder"),
    ]
    for kw, msg in cases:
        args = dict(checkpoints=good, scenarios="nominal", protocol=TINY, out=tmp_path / "o")
        args.update(kw)
        with pytest.raises(ValueError, match=msg):
            ev.run_evaluate(progress=False, **args)
    assert calls == []  # nothing was simulated
    assert not (tmp_path / "o").exists()


def test_policy_for_another_env_is_refused(tmp_path):
    from riskloco.studies.core.evaluate import check_policy_fits, load_policies

    pol = SimpleNamespace(env_spec={"env_id": "riskloco/Tiny-v0", "num_obs": 4, "num_actions": 2})
    with pytest.raises(ValueError, match="trained on riskloco/Tiny-v0"):
        check_policy_fits(pol, "x.pt", "riskloco/Go2Velocity-v0", 45, 12)
    pol.env_spec["env_id"] = "riskloco/Go2Velocity-v0"
    with pytest.raises(ValueError, match="expects obs 4"):
        check_policy_fits(pol, "x.pt", "riskloco/Go2Velocity-v0", 45, 12)
    with pytest.raises(ValueError, match="no checkpoint"):
        load_policies([])


def test_run_evaluate_writes_each_policy_as_it_finishes_and_reuses_it(family, tmp_path, capsys):
    from riskloco.studies.core import evaluate as ev

    ckpts = [str(family["ppo"]), str(family["a0.05_s1"])]
    res = ev.run_evaluate(ckpts, "nominal,push", TINY, out=tmp_path, progress=True)
    parts = sorted(p.name for p in (tmp_path / "parts").iterdir())
    assert parts == [
        "000_PPO_s0.csv",
        "000_PPO_s0.json",
        "001_alpha_0.05_s1.csv",
        "001_alpha_0.05_s1.json",
    ]
    eps = pd.read_csv(tmp_path / "episodes.csv")
    assert set(eps["policy"]) == {"PPO", "alpha=0.05"} and set(eps["scenario"]) == {
        "nominal",
        "push",
    }
    assert len(res["summary"]) == 4
    md = (tmp_path / "summary.md").read_text()
    assert "## Paired differences against PPO" in md and "mean − PPO" in md
    out = capsys.readouterr().out
    assert "[evaluate]" in out and "ETA" in out and "100.0%" in out
    # a second run reuses both parts (nothing simulated) and gives the same table
    again = ev.run_evaluate(ckpts, "nominal,push", TINY, out=tmp_path, progress=True)
    assert "reused" in capsys.readouterr().out
    pd.testing.assert_frame_equal(again["summary"], res["summary"])
    # a later evaluation of other policies into the folder replaces the earlier one whole:
    # no part of the earlier one is left beside its own (its episodes.csv is rewritten)
    ev.run_evaluate(ckpts[1:], "nominal,push", TINY, out=tmp_path, progress=True)
    assert "removed 4 part file(s) of an earlier evaluation" in capsys.readouterr().out
    assert sorted(p.name for p in (tmp_path / "parts").iterdir()) == [
        "000_alpha_0.05_s1.csv",
        "000_alpha_0.05_s1.json",
    ]
    assert set(pd.read_csv(tmp_path / "episodes.csv")["policy"]) == {"alpha=0.05"}
    # another seed of the eval env is other work: not reused
    third = ev.run_evaluate(ckpts[:1], "nominal", TINY, out=tmp_path / "b", seed=1, progress=False)
    assert len(third["episodes"]) > 0


def test_finished_policies_survive_a_failure_in_a_later_one(family, tmp_path, monkeypatch):
    from riskloco.studies.core import evaluate as ev

    real = ev.evaluate_policy
    seen = []

    def failing(pol, *a, **k):
        seen.append(pol)
        if len(seen) == 2:
            raise RuntimeError("simulated crash in the second policy")
        return real(pol, *a, **k)

    monkeypatch.setattr(ev, "evaluate_policy", failing)
    ckpts = [str(family["ppo"]), str(family["a0.25"])]
    with pytest.raises(RuntimeError, match="second policy"):
        ev.run_evaluate(ckpts, "nominal", TINY, out=tmp_path, progress=False)
    eps = pd.read_csv(tmp_path / "episodes.csv")
    assert set(eps["policy"]) == {"PPO"} and len(eps) > 0  # the first one is on disk
    assert (tmp_path / "summary.csv").is_file()


def test_progress_eta():
    from riskloco.progress import Progress, format_duration

    t = [0.0]
    lines = []

    class S:
        def write(self, x):
            lines.append(x)

        def flush(self):
            pass

    p = Progress(100, "x", min_interval_s=5, stream=S(), clock=lambda: t[0])
    t[0] = 10.0
    p.advance(25, "a")  # 25 units in 10 s: 75 left -> 30 s
    assert p.eta() == pytest.approx(30.0)
    assert "25.0%" in lines[0] and "ETA 30s" in lines[0]
    t[0] = 11.0
    p.advance(5)  # within min_interval_s: no line
    assert len([x for x in lines if x.strip()]) == 1
    p.skip(20, "reused")  # reused work does not speed up the measured rate
    assert p.eta() == pytest.approx(50 * 11.0 / 30)
    assert format_duration(185) == "3m05s" and format_duration(3725) == "1h02m"
    assert format_duration(float("nan")) == "?"


def test_policy_identity_is_a_type(family):
    from riskloco.rl.checkpoint import load_policy
    from riskloco.studies.core.evaluate import file_digest, policy_id

    a = policy_id(load_policy(family["a0.05_s1"]), family["a0.05_s1"])
    b = policy_id(load_policy(family["a0.05_s2"]), family["a0.05_s2"])
    assert (a.algo, a.alpha, a.label) == ("cvar-ppo", 0.05, "alpha=0.05")
    assert a.member == b.member and a.run != b.run  # one member, two training runs
    assert a.checkpoint == file_digest(family["a0.05_s1"]) != b.checkpoint
    assert PolicyId("ppo", 1.0, 3).label == "PPO"
    assert PolicyId("cppo", 0.25, 0).label == "cppo alpha=0.25"
    assert PolicyId("scripted", 1.0, 0, name="zero").label == "zero"


def test_an_eval_protocol_is_a_checked_config():
    """Its fields declare their domains (checked when it is built, naming the field) and the
    rule between two of them is its cross check."""
    import pytest as _pytest

    from riskloco.domains import DomainError
    from riskloco.studies.core.protocols import EvalProtocol

    with _pytest.raises(DomainError, match=r"EvalProtocol.num_envs must be an integer in \[1, "):
        EvalProtocol("x", 0, 10, 5)
    with _pytest.raises(DomainError, match="EvalProtocol.num_steps"):
        EvalProtocol("x", 4, True, 5)
    with _pytest.raises(ValueError, match=r"episode_steps \(50\) must be <= .*num_steps \(10\)"):
        EvalProtocol("x", 4, 10, 50)
    assert EvalProtocol("x", 4, 10, 10).per_part(2).num_envs == 2
