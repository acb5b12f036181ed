"""The four deploy configs (DeployConfig, EstimatorConfig, BridgeConfig, SafetyConfig) are
checked configs: every field declares its domain (riskloco.domains), the rules between fields
are their cross checks. Every bound is walked here, written out as the hand checks had it
(the numbers, and which ends are open): a value just inside passes, one just outside is
refused, naming ``Class.field``; NaN and the infinities are refused everywhere."""

from __future__ import annotations

import dataclasses
import math
import typing

import pytest

from riskloco.deploy.bridge import SCENES, START_POSES, BridgeConfig
from riskloco.deploy.estimator import EstimatorConfig
from riskloco.deploy.runner import COMMAND_LIMITS, VELOCITY_SOURCES, DeployConfig
from riskloco.deploy.safety import SafetyConfig
from riskloco.deploy.signals import SPORT_VELOCITY_FRAMES
from riskloco.domains import DomainError

INF, NAN = math.inf, math.nan


def below(x: float) -> float:
    return math.nextafter(x, -INF)


def above(x: float) -> float:
    return math.nextafter(x, INF)


def real(lo=-INF, hi=INF, lo_open=False, hi_open=False) -> tuple[list, list]:
    """(values just inside, values just outside) of a number in [lo, hi] (open ends as
    given); non-numbers and non-finite numbers are outside."""
    ok, bad = [], [NAN, INF, -INF, "1.0", None]
    if math.isfinite(lo):
        ok.append(above(lo) if lo_open else lo)
        bad.append(lo if lo_open else below(lo))
    if math.isfinite(hi):
        ok.append(below(hi) if hi_open else hi)
        bad.append(hi if hi_open else above(hi))
    if not ok:
        ok.append(0.0)
    return ok, bad


def maybe(cases: tuple[list, list]) -> tuple[list, list]:
    ok, bad = cases
    return [None, *ok], [b for b in bad if b is not None]


def integer(lo: int, hi: int) -> tuple[list, list]:
    return [lo, hi], [lo - 1, hi + 1, True, float(lo), None]


def choice(values, wrong) -> tuple[list, list]:
    return list(values), [*wrong, "", None]


def _axes(lo_of, limits) -> tuple[list, list]:
    """Three-vectors whose axis i is at its bound (ok) or just past it (bad); the others 0."""

    def at(i: int, v: float) -> tuple[float, float, float]:
        out = [0.0, 0.0, 0.0]
        out[i] = v
        return tuple(out)

    ok, bad = [], []
    for i, m in enumerate(limits):
        lo = lo_of(m)
        ok += [at(i, m), at(i, lo)]
        bad += [at(i, above(m)), at(i, below(lo)), at(i, NAN), at(i, INF)]
    bad += [(), (0.0, 0.0), (0.0, 0.0, 0.0, 0.0), None, "0 0 0"]
    return ok, bad


TEXT = (["lo", "eth0", "enp3s0"], ["", "   ", "eth\x010", None])
PATH = (None, "x.jsonl", "results/deploy/events.jsonl"), ("", "  ", "a\x01b")
SECONDS = real(0.0, lo_open=True)  # a time > 0
HOLD = real(0.0)  # a time >= 0

#: every field of the four configs with a domain: (values just inside, values just outside)
BOUNDS: dict[type, dict[str, tuple[list, list]]] = {
    DeployConfig: {
        "interface": TEXT,
        "domain_id": integer(0, 232),
        "rate_hz": real(10.0, 500.0),
        "duration_s": maybe(SECONDS),
        # |vx| <= 1.5, |vy| <= 1, |yaw| <= 2
        "command": _axes(lambda m: -m, (1.5, 1.0, 2.0)),
        "joystick_max": _axes(lambda m: 0.0, (1.5, 1.0, 2.0)),
        "sport_velocity_frame": choice(("world", "body"), ["World", "base"]),
        "velocity_source": choice(("estimator", "sport", "auto"), ["mocap"]),
        "stand_s": HOLD,
        "connect_timeout_s": SECONDS,
        "damping_hold_s": HOLD,
        "log": (list(PATH[0]), list(PATH[1])),
        "record": ([None, "rec.npz"], ["", "a\x01b.npz"]),
        "rt_priority": integer(0, 99),
        "mode_timeout_s": SECONDS,
        "release_timeout_s": SECONDS,
        "source_timeout_s": SECONDS,
        "status_every_s": SECONDS,
    },
    EstimatorConfig: {
        "contact_force": real(0.0),
        "leg_noise": SECONDS,
        "accel_noise": SECONDS,
        "gate": real(0.0),
        "max_dt": SECONDS,
        "lifted_s": SECONDS,
        "lifted_tau_s": SECONDS,
    },
    BridgeConfig: {
        "scene": choice(("flat", "rough", "incline", "ramp", "grass"), ["plane", "moon"]),
        "variant": choice(("fast", "accurate"), ["slow"]),
        "interface": TEXT,
        "domain_id": integer(0, 232),
        "rate_hz": real(50.0, 2000.0),
        "state_hz": real(50.0, 2000.0),
        "duration_s": maybe(SECONDS),
        "record": ([None, "trajectory.npz"], ["", "a\x01b.npz"]),
        "sport_velocity_frame": choice(("world", "body"), ["World"]),
        "seed": integer(0, 2**32 - 1),
        "rt_priority": integer(0, 99),
        "sport_mode": (
            ["", "normal", "ai", "x" * 32],
            [" normal", "normal ", "x" * 33, "no\x01rmal", None],
        ),
        "release_delay_s": real(0.0, 10.0),
        "start": choice(("lying", "stand"), ["sit"]),
    },
    SafetyConfig: {
        "ramp_s": real(2.0),
        "watchdog_s": real(0.0, 0.5, lo_open=True),
        "max_tilt_rad": real(0.0, math.pi / 2, lo_open=True, hi_open=True),
        "joint_margin": real(0.0, 0.5, hi_open=True),
        "torque_fraction": real(0.0, 1.0, lo_open=True),
        "damping_kd": real(0.0, 20.0, lo_open=True),
    },
}

#: the fields whose type is their whole domain: flags and the nested configs
FREE = {
    DeployConfig: {
        "joystick",
        "estimator",
        "safety",
        "yes",
        "keyboard",
        "mode_check",
        "release_sport_mode",
        "dry_run",
    },
    EstimatorConfig: {"rolling_contact"},
    BridgeConfig: {"sport_state"},
    SafetyConfig: set(),
}


def _cases(good: bool) -> list:
    out = []
    for cls, fields in BOUNDS.items():
        for name, (ok, bad) in fields.items():
            for v in ok if good else bad:
                out.append(pytest.param(cls, name, v, id=f"{cls.__name__}.{name}={v!r}"))
    return out


def test_every_field_is_walked():
    """A field added to one of the four configs needs its bounds here (or is a flag)."""
    for cls in BOUNDS:
        names = {f.name for f in dataclasses.fields(cls)}
        assert names == set(BOUNDS[cls]) | FREE[cls], cls.__name__
        hints = typing.get_type_hints(cls)
        for name in FREE[cls]:
            t = hints[name]
            assert t is bool or dataclasses.is_dataclass(t), (cls.__name__, name)


@pytest.mark.parametrize("cls, name, value", _cases(True))
def test_a_value_just_inside_passes(cls, name, value):
    assert getattr(cls(**{name: value}), name) == value


@pytest.mark.parametrize("cls, name, value", _cases(False))
def test_a_value_just_outside_is_refused(cls, name, value):
    with pytest.raises(DomainError) as e:
        cls(**{name: value})
    assert str(e.value).startswith(f"{cls.__name__}.{name} must be "), str(e.value)


def test_the_defaults_are_inside():
    for cls in BOUNDS:
        cls()
    assert DeployConfig().command == (0.0, 0.0, 0.0)
    assert DeployConfig().joystick_max == (1.0, 0.5, 1.0)
    assert SafetyConfig().ramp_s == 2.0 and BridgeConfig().start == "lying"


def test_the_choices_are_the_modules_constants():
    assert VELOCITY_SOURCES == ("estimator", "sport", "auto")
    assert SPORT_VELOCITY_FRAMES == ("world", "body")
    assert tuple(SCENES) == ("flat", "rough", "incline", "ramp", "grass")
    assert START_POSES == ("lying", "stand")
    assert COMMAND_LIMITS == (1.5, 1.0, 2.0)


def test_the_command_bounds_name_the_field_and_the_limits():
    with pytest.raises(DomainError, match=r"DeployConfig.command must be \(vx, vy, yaw rate\) "):
        DeployConfig(command=(0.0, -1.0000001, 0.0))
    msg = r"\|vx\| <= 1.5, \|vy\| <= 1, \|yaw rate\| <= 2, got \(0.0, 0.0, 3.0\)"
    with pytest.raises(DomainError, match=r"DeployConfig.joystick_max must be .*" + msg):
        DeployConfig(joystick_max=(0.0, 0.0, 3.0))


def test_releasing_the_sport_mode_needs_the_mode_check():
    """The rule between two fields: release_sport_mode only with mode_check."""
    with pytest.raises(
        ValueError,
        match=r"DeployConfig.release_sport_mode needs DeployConfig.mode_check True .*"
        r"drop --skip-mode-check",
    ):
        DeployConfig(release_sport_mode=True, mode_check=False)
    assert DeployConfig(release_sport_mode=True, mode_check=True).release_sport_mode
    assert not DeployConfig(release_sport_mode=False, mode_check=False).mode_check


def test_replace_is_checked_too():
    with pytest.raises(
        DomainError, match=r"SafetyConfig.watchdog_s must be a number in \(0, 0.5\]"
    ):
        dataclasses.replace(SafetyConfig(), watchdog_s=0.6)
    with pytest.raises(DomainError, match="EstimatorConfig.gate"):
        dataclasses.replace(EstimatorConfig(), gate=-1e-9)


def _cli(argv: list[str], tmp_path, monkeypatch, capsys) -> tuple[int, list[str]]:
    from riskloco.cli import main

    monkeypatch.chdir(tmp_path)
    code = main(argv)
    err = capsys.readouterr().err
    return code, [ln for ln in err.splitlines() if ln.strip()]


@pytest.mark.parametrize(
    "argv, says",
    [
        (["--vx", "1.6"], "DeployConfig.command must be (vx, vy, yaw rate) with |vx| <= 1.5"),
        (["--yaw-rate", "2.5"], "|yaw rate| <= 2, got (0.0, 0.0, 2.5)"),
        (["--stand-s=-1"], "DeployConfig.stand_s must be a finite number >= 0, got -1.0"),
        (["--ramp-s", "1.5"], "SafetyConfig.ramp_s must be a finite number >= 2, got 1.5"),
        (["--watchdog-ms", "600"], "--watchdog-ms must be a number in (0, 500], got 600.0"),
        (["--rt-priority", "100"], "DeployConfig.rt_priority must be an integer in [0, 99]"),
        (["--release-sport-mode", "--skip-mode-check"], "needs DeployConfig.mode_check True"),
        (["--contact-force=-1"], "EstimatorConfig.contact_force must be a finite number >= 0"),
    ],
)
def test_deploy_refuses_a_bad_flag_before_anything_runs(argv, says, tmp_path, monkeypatch, capsys):
    """Exit 2 and one line that says what is allowed; nothing written (the policy is not
    even loaded)."""
    (tmp_path / "p.pt").write_bytes(b"not a checkpoint")
    code, lines = _cli(
        ["deploy", "p.pt", "--interface", "lo", *argv], tmp_path, monkeypatch, capsys
    )
    assert code == 2 and len(lines) == 1 and says in lines[0], lines
    assert [p.name for p in tmp_path.iterdir()] == ["p.pt"]


@pytest.mark.parametrize(
    "argv, says",
    [
        (["--rate-hz", "49.9"], "BridgeConfig.rate_hz must be a number in [50, 2000], got 49.9"),
        (["--state-hz", "2001"], "BridgeConfig.state_hz must be a number in [50, 2000]"),
        (["--sport-mode", " normal"], "BridgeConfig.sport_mode must be a mode name"),
        (["--duration", "0"], "BridgeConfig.duration_s must be None or a finite number > 0"),
        (["--seed=-1"], "BridgeConfig.seed must be an integer in [0, 4294967295]"),
    ],
)
def test_sim_bridge_refuses_a_bad_flag_before_anything_runs(
    argv, says, tmp_path, monkeypatch, capsys
):
    code, lines = _cli(["sim-bridge", *argv], tmp_path, monkeypatch, capsys)
    assert code == 2 and len(lines) == 1 and says in lines[0], lines
    assert not list(tmp_path.iterdir())


def test_deploy_takes_a_policy_at_its_level_through_the_path_check(tmp_path, monkeypatch, capsys):
    """``FILE@ALPHA`` names the file FILE: the path check passes it (the level is the
    loader's), so the next bad flag is what the one line names."""
    (tmp_path / "p.pt").write_bytes(b"not a checkpoint")
    code, lines = _cli(
        ["deploy", "p.pt@0.25", "--interface", "lo", "--vx", "1.6"], tmp_path, monkeypatch, capsys
    )
    assert code == 2 and len(lines) == 1 and "|vx| <= 1.5" in lines[0], lines
    code, lines = _cli(["deploy", "q.pt@0.25", "--interface", "lo"], tmp_path, monkeypatch, capsys)
    assert code == 2 and len(lines) == 1 and "q.pt" in lines[0] and "not found" in lines[0], lines


def test_deploy_levels_are_one_for_a_policy_and_a_family_for_select(tmp_path, monkeypatch, capsys):
    from riskloco.deploy.cli import _policy_paths

    (tmp_path / "c.pt").write_bytes(b"x")
    c = str(tmp_path / "c.pt")
    fam = _policy_paths(None, "lo", (f"{c}@0.05,1", "p.pt"), "eb-ucb")
    assert fam == [f"{c}@0.05", f"{c}@1", "p.pt"]
    with pytest.raises(ValueError, match="one policy runs at one level"):
        _policy_paths(f"{c}@0.05,1", "lo", (), None)
    with pytest.raises(ValueError, match="needs --select"):
        _policy_paths(None, "lo", (f"{c}@0.05,1",), None)
