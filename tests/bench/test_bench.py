"""`riskloco bench NAME` runs every benchmark from the installed package (no source checkout
needed), at tiny sizes here, and checks what each prints and returns is measured."""

from __future__ import annotations

import math

import pytest

from riskloco.bench import BENCHMARKS, load
from riskloco.cli import main
from riskloco.rl.config import ALGORITHMS


def test_every_benchmark_is_importable_and_documented():
    for name in BENCHMARKS:
        fn = load(name)
        assert callable(fn) and fn.__doc__, name
    with pytest.raises(ValueError, match="unknown benchmark"):
        load("nope")


def test_bench_env_and_sim(capsys):
    rows = load("env")(sizes=(8,), seconds=0.02)
    n, full, phys, ratio, stand = rows[0]
    assert n == 8 and full > 0 and phys >= full * 0.99 and 0 < ratio <= 1.01 and stand > 0
    assert (
        main(["bench", "sim", "--steps", "2", "--sizes", "8", "--variants", "fast", "--quick"]) == 0
    )
    out = capsys.readouterr().out
    assert "warm start" in out and "fast" in out


@pytest.mark.parametrize("algo", ALGORITHMS)
def test_bench_update(capsys, algo):
    """Every algorithm's update is timed (alpha-DPPO's stored observations carry its alpha
    feature, one column more than the env's)."""
    pts = load("update")(repeats=1, algo=algo, sizes=(16,), hidden=(8,), epochs=(1,))
    (hidden, epochs, n, secs) = pts[0]
    assert hidden == (8, 8, 8) and epochs == 1 and n == 16 and 0 < secs < 60
    assert "update s/iter" in capsys.readouterr().out


def test_bench_update_compile_times_the_compiled_loss_beside_the_eager(capsys, monkeypatch):
    """--compile builds each point again with ``torch.compile`` of the algorithm's loss, which
    every minibatch of the update then calls (torch.compile replaced here by a wrapper that
    counts calls, so the plumbing is checked without a C++ compiler)."""
    import torch

    wrapped: list[int] = []

    def fake_compile(fn, dynamic=None):
        def counted(*a, **k):
            wrapped.append(1)
            return fn(*a, **k)

        return counted

    monkeypatch.setattr(torch, "compile", fake_compile)
    load("update")(repeats=2, sizes=(16,), hidden=(8,), epochs=(2,), compile=True)
    out = capsys.readouterr().out
    assert "compiled s/iter" in out and "compile s" in out
    # 2 epochs x 4 minibatches per update: the compile-time update and the 2 timed ones
    assert len(wrapped) == 3 * 2 * 4


def test_bench_bandit(capsys):
    code = main(
        ["bench", "bandit", "--trials", "3", "--horizons", "20", "40", "--worlds", "4"]
        + ["--history", "5", "--timing-reps", "2"]
    )
    assert code == 0
    out = capsys.readouterr().out
    for label in ("eb-ucb", "ucb1", "thompson", "cvar-ucb"):
        assert f"| {label}" in out


def _tiny_walk(tmp_path, **kw):
    (res,) = load("walk")(
        algos=("ppo",),
        num_envs=8,
        max_minutes=1e-4,
        eval_every=64,
        out=str(tmp_path),
        check_worlds=2,
        check_seconds=0.2,
        **kw,
    )
    return res


def test_bench_walk_writes_its_figures(tmp_path):
    res = _tiny_walk(tmp_path)
    assert res["algo"] == "ppo" and res["alpha"] == 1.0 and res["history"]
    assert 0 < res["history"][0]["curriculum"] <= 1  # the command curriculum's level, logged
    assert math.isfinite(res["train_steps_per_s"]) and res["train_steps_per_s"] > 0
    assert (tmp_path / "ppo_a1_s0" / "time_to_walk.json").is_file()


def test_bench_walk_on_another_robot(tmp_path):
    res = _tiny_walk(tmp_path, task="riskloco/Go1Velocity-v0", symmetry="augment")
    assert res["task"] == "riskloco/Go1Velocity-v0" and res["symmetry"] == "augment"
    with pytest.raises(ValueError, match="--task 'riskloco/Tiny-v0': a robot task.*Go1"):
        _tiny_walk(tmp_path, task="riskloco/Tiny-v0")


def test_walk_trainer_settings_reach_the_config_and_bad_ones_name_the_flag():
    from riskloco.bench.walk import trainer_config

    assert trainer_config() is None  # the defaults, as a fresh `bench walk` has them
    cfg = trainer_config("augment", 2)
    assert cfg.ppo.symmetry == "augment" and cfg.ppo.num_epochs == 2
    assert cfg.runner.save_interval >= 10**9  # no periodic checkpoints in a timing
    with pytest.raises(ValueError, match="--symmetry 'mirror': valid: none, augment"):
        trainer_config("mirror")
    with pytest.raises(ValueError, match="--epochs must be >= 1"):
        trainer_config(epochs=0)
    assert trainer_config(overlap=True).ppo.overlap is True


def test_bench_walk_with_overlap_records_it_and_the_env_alone_rate_is_measured(tmp_path):
    res = _tiny_walk(tmp_path, overlap=True)
    assert res["overlap"] is True and res["train_steps_per_s"] > 0
    from riskloco.bench.env import env_alone_rate
    from riskloco.bench.peer import _row

    rate = env_alone_rate(num_envs=8, seconds=0.05)
    assert math.isfinite(rate) and rate > 0
    line = _row(dict(res, trainer="riskloco", env_alone_steps_per_s=rate))
    assert "beside the rollout (--overlap)" in line
    assert f"{res['train_steps_per_s'] / rate:.0%}" in line
    with pytest.raises(ValueError, match="seconds > 0"):
        env_alone_rate(num_envs=8, seconds=0)
