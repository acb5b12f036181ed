"""Every benchmark flag declares its domain, bounded by this machine (riskloco.limits),
and a value outside it is refused before the first measurement, naming the flag."""

from __future__ import annotations

import dataclasses
import inspect
import os
import typing

import pytest

from riskloco import domains as D
from riskloco import limits as L
from riskloco.bench import BENCHMARKS, load
from riskloco.cli import main


def _leaf(hint):
    while typing.get_origin(hint) is typing.Annotated:
        hint = typing.get_args(hint)[0]
    return hint


def _numeric(hint) -> bool:
    t = _leaf(hint)
    args = [a for a in typing.get_args(t) if a is not type(None)]
    base = args[0] if args and typing.get_origin(t) is not typing.Literal else t
    return base in (int, float) or any(a in (int, float) for a in args)


def _flags():
    """(benchmark, flag, hint) of every parameter and config field of every benchmark."""
    for name in BENCHMARKS:
        try:
            fn = load(name)
        except ImportError:  # an optional extra of that benchmark is missing
            continue
        hints = typing.get_type_hints(fn, include_extras=True)
        for p in inspect.signature(fn).parameters:
            t = _leaf(hints[p])
            if dataclasses.is_dataclass(t):
                for f, dom, h in D.domain_fields(t):
                    yield name, D.flag_name("--", f), h, dom
            else:
                yield name, D.flag_name("--", p), hints[p], D._domain_in(hints[p])


def test_every_numeric_bench_flag_declares_its_domain():
    missing = [f"bench {b} {f}" for b, f, h, dom in _flags() if _numeric(h) and dom is None]
    assert not missing, "bench flags without a domain: " + ", ".join(missing)


def test_the_bounds_follow_this_machine():
    cpus = os.cpu_count() or 1
    assert L.MAX_THREADS == max(1, min(1024, 4 * cpus))
    assert L.memory_bytes() > 0
    with pytest.raises(D.DomainError, match="GiB of arrays"):
        L.check_memory("--worlds", 2.0 * L.memory_bytes())
    L.check_memory("--worlds", 1024.0)  # a small size passes


@pytest.mark.parametrize(
    "argv, flag",
    [
        (["update", f"--threads={L.MAX_THREADS + 1}"], "--threads"),
        (["update", "--sizes", "0"], "--sizes"),
        (["env", "--seconds", "0"], "--seconds"),
        (["estimator", "--seconds", "0"], "--seconds"),
        (["bandit", "--worlds", "100000000"], "--worlds"),
        (["walk", "--check-worlds", "0"], "--check-worlds"),
        (["floor", "--alone-seconds", "-1"], "--alone-seconds"),
        (
            ["profile", "--before-rollout-threads", str(L.MAX_THREADS + 1)],
            "--before-rollout-threads",
        ),
    ],
)
def test_a_value_outside_is_refused_before_any_measurement(
    argv, flag, capsys, tmp_path, monkeypatch
):
    monkeypatch.chdir(tmp_path)
    assert main(["bench", *argv]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"riskloco bench: error: {flag}") and "Traceback" not in err, err
    assert not list(tmp_path.iterdir())


def test_the_world_bound_is_the_trainings():
    from riskloco.rl.config import MAX_NUM_ENVS

    assert L.MAX_WORLDS == MAX_NUM_ENVS  # limits sits below rl: the number is kept twice
