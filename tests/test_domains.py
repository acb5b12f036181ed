"""Every config field and every command flag declares its domain (riskloco.domains), and a value
outside it is refused wherever it comes from: building the config in a library call (named
``Class.field``), ``validate()`` (named by the flag) and the command line (exit 2, one line
naming the flag, nothing written). Values are drawn by hypothesis from outside each domain."""

from __future__ import annotations

import dataclasses
import inspect
import math
import re
import typing
from dataclasses import replace
from typing import Any, Literal

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from riskloco import domains as D
from riskloco.cli import main
from riskloco.envs.config import ScenarioName
from riskloco.rl.config import (
    GymEnvConfig,
    RiskChoiceEnvConfig,
    TinyEnvConfig,
    TrainConfig,
)

# -- the fields ------------------------------------------------------------------------------------


def _leaf_type(hint: Any) -> Any:
    while typing.get_origin(hint) is typing.Annotated:
        hint = typing.get_args(hint)[0]
    return hint


def _is_free(hint: Any) -> bool:
    """A field whose type is its whole domain (a bool, a Literal choice, a nested config)."""
    t = _leaf_type(hint)
    if t is bool or typing.get_origin(t) is Literal:
        return True
    return dataclasses.is_dataclass(t)


def _suppressed(hint: Any) -> bool:
    return "Suppress" in repr(hint)


def fields_of(obj: Any, prefix: str, path: tuple[str, ...] = ()):
    """(flag, path of field names from obj, domain, hint, suppressed) for every leaf field of
    the config tree ``obj``."""
    for name, dom, hint in D.domain_fields(type(obj)):
        value = getattr(obj, name)
        if dataclasses.is_dataclass(value) and not isinstance(value, type):
            yield from fields_of(value, D.flag_name(prefix, name) + ".", path + (name,))
        else:
            yield D.flag_name(prefix, name), path + (name,), dom, hint, _suppressed(hint)


ENV_ARGS = {
    "go2": (TrainConfig(), []),
    "tiny": (TrainConfig(env=TinyEnvConfig()), ["env:tiny"]),
    "risk-choice": (TrainConfig(env=RiskChoiceEnvConfig()), ["env:risk-choice"]),
    "gym": (TrainConfig(env=GymEnvConfig()), ["env:gym"]),
}


def train_fields() -> list[tuple[str, str, tuple[str, ...], D.Domain, Any, bool]]:
    out, seen = [], set()
    for env, (cfg, _) in ENV_ARGS.items():
        for flag, path, dom, hint, sup in fields_of(cfg, "--"):
            key = (flag, type(cfg.env).__name__ if path[0] == "env" else "")
            if key in seen:
                continue
            seen.add(key)
            out.append((env, flag, path, dom, hint, sup))
    return out


TRAIN_FIELDS = train_fields()


def _study_configs() -> dict[str, type]:
    from riskloco.studies.registry import STUDIES

    return {name: study.config for name, study in STUDIES.items()}


#: the commands whose own parameters are flags (``riskloco COMMAND``), and the positional
#: arguments each needs to parse
COMMAND_ARGS = {
    "evaluate": ["x.pt"],
    "select": ["x.pt"],
    "sweep": [],
    "reproduce": [],
    "demo": [],
    "export": ["x.pt"],
    "play": [],
    "replay": ["x.csv"],
    "scenarios": [],
}


def command_params() -> list[tuple[list[str], str, D.Domain | None, Any]]:
    """(argv prefix, flag, domain, hint) of every parameter of the commands and studies."""
    import riskloco.commands as cm

    out = []
    for name, pos in COMMAND_ARGS.items():
        fn = getattr(cm, name)
        hints = typing.get_type_hints(fn, include_extras=True)
        for p in inspect.signature(fn).parameters.values():
            if "Positional" in repr(hints[p.name]):
                continue
            out.append(
                (
                    [name, *pos],
                    D.flag_name("--", p.name),
                    D._domain_in(hints[p.name]),
                    hints[p.name],
                )
            )
    for study, cls in _study_configs().items():
        for flag, _, dom, hint, suppressed in fields_of(cls(), "--"):
            if not suppressed:  # a suppressed field is no flag (the pipeline's base config)
                out.append((["study", study], flag, dom, hint))
    return out


COMMAND_PARAMS = command_params()


def test_every_config_field_declares_its_domain():
    """A field that is not a bool, a fixed choice or a nested config says what it allows
    (Annotated[..., Domain]); a field added without one fails here."""
    missing = [
        f"{flag} ({env})"
        for env, flag, _, dom, hint, _ in TRAIN_FIELDS
        if dom is None and not _is_free(hint)
    ]
    for study, cls in _study_configs().items():
        missing += [
            f"study {study} {flag}"
            for flag, _, dom, hint, suppressed in fields_of(cls(), "--")
            if dom is None and not _is_free(hint) and not suppressed  # not a flag: the caller's
        ]
    assert not missing, "fields without a domain: " + ", ".join(missing)
    assert len(TRAIN_FIELDS) > 150  # the walk reaches every block (env, sim, scene, motor, ...)


def test_every_numeric_command_flag_declares_its_domain():
    missing = []
    for argv, flag, dom, hint in COMMAND_PARAMS:
        t = _leaf_type(hint)
        base = typing.get_args(t)[0] if typing.get_origin(t) is tuple else t
        if dom is None and base in (int, float):
            missing.append(f"riskloco {' '.join(argv[:2])} {flag}")
    assert not missing, "numeric flags without a domain: " + ", ".join(missing)


def test_the_walkers_flags_are_the_parsers_flags(capsys, monkeypatch):
    """The flag a message names is one the user can type: every field's flag is in the help
    of its command (one help text per env subcommand and per command)."""
    monkeypatch.setenv("COLUMNS", "200")
    helps = {}
    for env, (_, args) in ENV_ARGS.items():
        assert main(["train", *args, "--help"]) == 0
        helps[env] = capsys.readouterr().out
    for env, flag, _, _, _, sup in TRAIN_FIELDS:
        if not sup:
            assert re.search(re.escape(flag) + r"\b", helps[env]), (env, flag)
    for argv, flag, _, _ in COMMAND_PARAMS:
        cmd = tuple(argv[:2] if argv[0] == "study" else argv[:1])
        if cmd not in helps:
            assert main([*cmd, "--help"]) == 0
            helps[cmd] = capsys.readouterr().out
        assert re.search(re.escape(flag) + r"\b", helps[cmd]), (cmd, flag)


# -- values outside a domain -----------------------------------------------------------------------


def _inside(dom: D.Domain) -> st.SearchStrategy:
    if isinstance(dom, D.Real):
        lo = max(dom.lo, -1e6)
        hi = min(dom.hi, 1e6)
        return st.floats(lo, hi, exclude_min=dom.lo_open, exclude_max=dom.hi_open).filter(dom.ok)
    if isinstance(dom, D.Int):
        return st.integers(dom.lo, dom.hi if dom.hi is not None else dom.lo + 10**6)
    raise NotImplementedError(dom)


def outside(dom: D.Domain, cli: bool = False) -> st.SearchStrategy:
    """Values of the field's type that lie outside ``dom``. ``cli``: only values that the
    command line can carry (no wrong tuple length, no infinities inside a tuple)."""
    if isinstance(dom, D.Maybe):
        return outside(dom.inner, cli)
    if isinstance(dom, D.Real):
        parts = [st.just(math.nan), st.just(math.inf), st.just(-math.inf)]
        if not math.isinf(dom.lo):
            # the span beyond a bound: 1e6, or |bound| when larger (at most 1e12), so it is
            # never empty, also at a bound of 1e12 (``study convergence --window``)
            below = dom.lo - min(max(1e6, abs(dom.lo)), 1e12)
            parts.append(st.floats(below, dom.lo, exclude_max=not dom.lo_open))
        if not math.isinf(dom.hi):
            above = dom.hi + min(max(1e6, abs(dom.hi)), 1e12)
            parts.append(st.floats(dom.hi, above, exclude_min=not dom.hi_open))
        return st.one_of(parts).filter(lambda v: not dom.ok(v))
    if isinstance(dom, D.Int):
        parts = [st.integers(dom.lo - 10**6, dom.lo - 1)]
        if dom.hi is not None:
            parts.append(st.integers(dom.hi + 1, dom.hi + 10**12))
        return st.one_of(parts)
    if isinstance(dom, D.Pair):
        good = _inside(dom.elem)
        reversed_ = st.tuples(good, good).filter(lambda p: p[0] > p[1])
        bad = outside(dom.elem, cli).filter(lambda v: math.isfinite(v) or not cli)
        one_bad = st.tuples(bad, good) | st.tuples(good, bad)
        return st.one_of(reversed_, one_bad).filter(lambda p: not dom.ok(p))
    if isinstance(dom, D.Each):
        n = dom.n if dom.n is not None else max(dom.min_len, 1)
        good = _inside(dom.elem) if not isinstance(dom.elem, D.Text) else st.just("x")
        bad = outside(dom.elem, cli)
        if cli and isinstance(dom.elem, D.Real):
            bad = bad.filter(math.isfinite)
        one_bad = st.tuples(bad, *([good] * (n - 1))).flatmap(
            lambda t: st.permutations(list(t)).map(tuple)
        )
        if cli:
            return one_bad
        wrong_len = st.just(()) if dom.min_len > 0 or dom.n else st.nothing()
        return st.one_of(one_bad, wrong_len).filter(lambda v: not dom.ok(v))
    if isinstance(dom, D.OneOf):
        if all(isinstance(v, int) for v in dom.values):
            return st.integers(-100, 100).filter(lambda v: v not in dom.values)
        return st.sampled_from(["lava", "medium", "x"]).filter(lambda v: v not in dom.values)
    if isinstance(dom, ScenarioName):
        return st.sampled_from(["lava", "push+lava", "push+", "", "Push"])
    if isinstance(dom, D.FolderName):
        return st.sampled_from(["", "   ", "a/b", ".hidden", " lead", "trail ", "..", "a\x01b"])
    if isinstance(dom, D.Text):
        return st.sampled_from(["", "   ", "a\x01b"])
    raise NotImplementedError(dom)


def _set(obj: Any, path: tuple[str, ...], value: Any) -> Any:
    if len(path) == 1:
        return replace(obj, **{path[0]: value})
    return replace(obj, **{path[0]: _set(getattr(obj, path[0]), path[1:], value)})


def _owner_name(cfg: Any, path: tuple[str, ...]) -> str:
    obj = cfg
    for p in path[:-1]:
        obj = getattr(obj, p)
    return f"{type(obj).__name__}.{path[-1]}"


@pytest.mark.parametrize(
    "env, flag, path, dom",
    [(e, f, p, d) for e, f, p, d, _, _ in TRAIN_FIELDS if d is not None],
    ids=[f"{e}:{f}" for e, f, _, d, _, _ in TRAIN_FIELDS if d is not None],
)
@settings(max_examples=6, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_a_library_call_refuses_a_value_outside_the_domain(env, flag, path, dom, data):
    """Building the config fails at once, naming the class and field; under the command
    line's deferral, validate() names the flag instead."""
    cfg = ENV_ARGS[env][0]
    bad = data.draw(outside(dom), label=flag)
    owner = _owner_name(cfg, path)
    with pytest.raises(D.DomainError) as e:
        _set(cfg, path, bad)
    assert str(e.value).startswith(owner + " must be"), str(e.value)
    if path == ("env", "seed"):  # not a flag: set from --seed when the TrainConfig is built
        return
    with D.deferred():
        built = _set(cfg, path, bad)
    with pytest.raises(D.DomainError) as e:
        built.validate()
    msg = str(e.value)
    assert msg.startswith(flag) and " must be " in msg and "\n" not in msg, msg


def _cli_text(v: Any) -> list[str]:
    if isinstance(v, tuple):
        return [_num_text(x) for x in v]
    return [_num_text(v)]


def _num_text(x: Any) -> str:
    if isinstance(x, float) and math.isfinite(x):
        t = repr(x)
        if "e" in t:  # argparse takes '-1e-05' for an option: write it out, exactly (a
            # rounded text such as '-0.0' for a subnormal would land inside the domain)
            from decimal import Decimal

            t = format(Decimal(t), "f")
            t = t if "." in t else t + ".0"
        return t
    return str(x)


def _argv_for(prefix: list[str], flag: str, value: Any) -> list[str] | None:
    """The command line that gives ``flag`` the value ``value``, or None when argparse cannot
    carry it (a negative infinity inside a tuple)."""
    parts = _cli_text(value)
    if len(parts) == 1:
        return [*prefix, f"{flag}={parts[0]}"]
    if any(p.startswith("-") and not re.match(r"^-\d*\.?\d+$", p) for p in parts):
        return None
    return [*prefix, flag, *parts]


def _choice(hint: Any) -> bool:
    """A Literal field: its domain is OneOf its values, which the command line's parser (tyro)
    refuses itself, listing the choices in its own box (the library path is checked above)."""
    return typing.get_origin(_leaf_type(hint)) is Literal


def _cli_cases() -> list[tuple[list[str], str, D.Domain]]:
    cases = []
    for env, flag, _, dom, hint, sup in TRAIN_FIELDS:
        if dom is not None and not sup and flag != "--env.id" and not _choice(hint):
            cases.append((["train", *ENV_ARGS[env][1]], flag, dom))  # a gym id is looked up
    for argv, flag, dom, hint in COMMAND_PARAMS:
        if dom is not None and not _choice(hint):
            cases.append((argv, flag, dom))
    return cases


CLI_CASES = _cli_cases()


@settings(
    max_examples=25,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)
@given(data=st.data())
def test_the_cli_refuses_a_value_outside_the_domain(data, tmp_path_factory, capsys, monkeypatch):
    """Any field or flag, any value outside its domain: exit status 2, one line on stderr that
    names the flag, no traceback, nothing written."""
    prefix, flag, dom = data.draw(st.sampled_from(CLI_CASES), label="flag")
    value = data.draw(outside(dom, cli=True), label="value")
    argv = _argv_for(prefix, flag, value)
    if argv is None:
        return
    if isinstance(value, float) and math.isfinite(value):
        assert not dom.ok(float(_num_text(value)))
    cwd = tmp_path_factory.mktemp("cli")
    monkeypatch.chdir(cwd)
    code = main(argv)
    out = capsys.readouterr()
    lines = [ln for ln in out.err.splitlines() if ln.strip()]
    assert code == 2, (argv, out.err)
    assert len(lines) == 1 and flag in lines[0], (argv, out.err)
    assert "Traceback" not in out.err + out.out
    assert not list(cwd.iterdir()), (argv, list(cwd.rglob("*")))


def test_seeds_do_not_alias():
    """Every seed the validator allows is its own: 2^32 - 1 is the largest, and numpy's
    seeding (mod 2^32 before) sees the seed itself."""
    import numpy as np

    from riskloco.rl.runner import seed_everything

    TrainConfig(seed=2**32 - 1).validate()
    with pytest.raises(D.DomainError, match=r"--seed must be an integer in \[0, 4294967295\]"):
        with D.deferred():
            cfg = TrainConfig(seed=2**32 + 1)
        cfg.validate()
    seed_everything(2**32 - 1)
    a = np.random.random()
    seed_everything(1)
    assert np.random.random() != a
