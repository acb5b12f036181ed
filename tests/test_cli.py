"""The command line: subcommands exist, bad input exits non-zero with a clear message."""

from __future__ import annotations

import re

import pytest

from riskloco.cli import main


def run(argv, capsys):
    code = main(argv)
    out = capsys.readouterr()
    return code, out.out + out.err


def test_help_lists_subcommands(capsys):
    assert main(["--help"]) == 0
    text = capsys.readouterr().out
    for cmd in (
        "train",
        "evaluate",
        "select",
        "study",
        "sweep",
        "reproduce",
        "export",
        "play",
        "bench",
        "demo",
    ):
        assert cmd in text


def test_tasks_lists_the_registry(capsys):
    assert main(["tasks"]) == 0
    text = capsys.readouterr().out
    for line in (
        "riskloco/Go2Velocity-v0  (env:go2, robot go2)",
        "riskloco/Go1Velocity-v0  (env:go1, robot go1)",
        "riskloco/Tiny-v0  (env:tiny, robot none)",
        "evaluation worlds: brownian, delay, rough, push, friction, jitter, gain, incline",
        "evaluation worlds: weak actuator, strong actuator, small arena",
    ):
        assert line in text


def test_missing_checkpoint_is_a_clear_error(capsys, tmp_path):
    code, text = run(["evaluate", str(tmp_path / "nope.pt")], capsys)
    assert code == 2 and "checkpoint" in text and "nope.pt: not found" in text


def test_unknown_scenario_names_valid_ones(capsys, tmp_path):
    from riskloco.policies import shipped_family

    f = shipped_family()[0]  # a usable file: the files are checked before the command's body
    code, text = run(["evaluate", str(f), "--scenarios", "lava", "--out", str(tmp_path)], capsys)
    assert code == 2 and "valid scenarios" in text and "brownian" in text


def test_bad_alpha_is_rejected(capsys):
    code, text = run(["train", "--alpha", "1.5", "--steps", "1"], capsys)
    assert code == 2 and "alpha" in text


def test_scenarios_lists_the_paper_eight(capsys):
    code, text = run(["scenarios"], capsys)
    assert code == 0
    for s in ("brownian", "delay", "rough", "push", "friction", "jitter", "gain", "incline"):
        assert s in text


def test_train_tiny_env_and_export(capsys, tmp_path):
    code, _ = run(
        [
            "train",
            "--algo",
            "cvar-ppo",
            "--alpha",
            "0.25",
            "env:tiny",
            "--env.num-envs",
            "8",
            "--policy.hidden-dims",
            "8",
            "--ppo.num-steps",
            "8",
            "--steps",
            "128",
            "--runner.log-dir",
            str(tmp_path),
            "--runner.run-name",
            "t",
            "--runner.no-progress",
            "--runner.no-tensorboard",
        ],
        capsys,
    )
    assert code == 0
    ckpt = tmp_path / "t" / "checkpoints" / "last.pt"
    assert ckpt.is_file()
    code, text = run(["export", str(ckpt), "--out", str(tmp_path / "p.onnx")], capsys)
    assert code == 0 and (tmp_path / "p.onnx").is_file()


def test_offline_replay_on_a_logged_csv(capsys, tmp_path):
    import numpy as np
    import pandas as pd

    rng = np.random.default_rng(0)
    df = pd.DataFrame(
        {
            "policy": ["a"] * 200 + ["b"] * 200,
            "scenario": "push",
            "return": np.concatenate([rng.normal(1.0, 0.1, 200), rng.normal(2.0, 0.1, 200)]),
        }
    )
    f = tmp_path / "ep.csv"
    df.to_csv(f, index=False)
    code, text = run(
        [
            "replay",
            str(f),
            "--scenario",
            "push",
            "--bandits",
            "eb-ucb,ucb1",
            "--trials",
            "20",
            "--blocks",
            "100",
            "--out",
            str(tmp_path / "t.csv"),
        ],
        capsys,
    )
    assert code == 0
    t = pd.read_csv(tmp_path / "t.csv")
    assert set(t["best arm"]) == {"b"} and (t["share on best at H"] > 0.6).all()
    code, text = run(["replay", str(f), "--scenario", "moon"], capsys)
    assert code == 2 and "push" in text


# -- every option of every command has a help line ---------------------------------------------

#: options whose help text is pending in another part of the package (remove as they land)
PENDING_HELP: tuple[str, ...] = ()
PENDING_COMMANDS: tuple[str, ...] = ()

_OPTION = re.compile(r"^  (-\S.*?)(?:\s{2,}(\S.*))?$")


def options_without_help(text: str) -> list[str]:
    """Options in a tyro help text (plain, not a terminal) with no description before their
    ``(default: ...)``."""
    out: list[str] = []
    cur: str | None = None
    desc: list[str] = []
    continued = False

    def flush() -> None:
        body = " ".join(desc).strip()
        if cur is not None and (not body or body.startswith(("(default:", "(required)"))):
            out.append(cur)

    for line in text.splitlines():
        line = line.rstrip()
        m = _OPTION.match(line)
        if m and not set(line.strip()) <= {"-"}:
            if continued:  # an option list wrapped over two lines (", " at the end)
                cur = f"{cur} {m.group(1)}"
            else:
                flush()
                cur, desc = m.group(1), []
            if m.group(2):
                desc.append(m.group(2))
            continued = line.endswith(",")
        elif line.startswith("        ") and cur is not None:
            desc.append(line.strip())
            continued = False
        else:
            flush()
            cur, desc, continued = None, [], False
    flush()
    return [o for o in out if not o.startswith("-h")]


def test_help_parser_spots_a_missing_line():
    text = "\n".join(
        [
            " options",
            " ----------",
            "  -h, --help        show this help",
            "  --a INT           alpha help (default: 1)",
            "  --b INT",
            "        (default: 2)",
            "  --c-long-name FLOAT FLOAT,",
            "  --c-alias FLOAT FLOAT",
            "        the c help. (default: 0.0 0.0)",
            "  --d STR           (default: x)",
        ]
    )
    assert options_without_help(text) == ["--b INT", "--d STR"]


def _help(argv: list[str], capsys) -> str:
    code = main(argv + ["--help"])
    out = capsys.readouterr()
    assert code == 0, out.err
    return out.out


def test_every_option_has_a_help_line(capsys, monkeypatch):
    from riskloco.bench import BENCHMARKS
    from riskloco.cli import COMMANDS
    from riskloco.studies.registry import STUDIES

    monkeypatch.setenv("COLUMNS", "100")
    cases = [[c] for c in COMMANDS if c not in ("train", "study", "bench")]
    cases += [["train", f"env:{e}"] for e in ("go2", "tiny", "risk-choice", "gym")]
    cases += [["study", s] for s in STUDIES]
    cases += [["bench", b] for b in BENCHMARKS if b not in ("sim",)]
    missing = {}
    for argv in cases:
        name = " ".join(argv)
        if name in PENDING_COMMANDS:
            continue
        bad = [
            o for o in options_without_help(_help(argv, capsys)) if not o.startswith(PENDING_HELP)
        ]
        if bad:
            missing[name] = bad
    assert not missing, "options without a help line: " + "; ".join(
        f"riskloco {k}: {', '.join(v)}" for k, v in missing.items()
    )


# -- --resume CKPT alone continues the run as it was configured ------------------------------


@pytest.mark.parametrize("env", ["tiny", "go2"])
def test_resume_alone_continues_the_run_as_configured(env, tmp_path, capsys, monkeypatch):
    import pandas as pd

    from riskloco.rl.checkpoint import load_checkpoint
    from riskloco.rl.config import config_from_dict

    monkeypatch.chdir(tmp_path)
    extra = ["--env.scenario", "push"] if env == "go2" else ["--env.max-steps", "12"]
    first = [
        "train",
        f"env:{env}",
        "--algo",
        "cvar-ppo",
        "--alpha",
        "0.05",
        "--seed",
        "3",
        "--env.num-envs",
        "4",
        "--ppo.num-steps",
        "4",
        "--ppo.num-minibatches",
        "2",
        "--policy.hidden-dims",
        "8",
        "--steps",
        "32",
        "--runner.log-dir",
        "runs",
        "--runner.run-name",
        "r",
        "--runner.save-interval",
        "1",
        "--runner.no-progress",
        "--runner.no-tensorboard",
        *extra,
    ]
    assert main(first) == 0
    last = tmp_path / "runs" / "r" / "checkpoints" / "last.pt"
    saved = config_from_dict(load_checkpoint(last)["config"])
    # the resume names nothing but the checkpoint and a longer budget
    assert main(["train", "--resume", str(last), "--steps", "64"]) == 0
    ck = load_checkpoint(last)
    cfg = config_from_dict(ck["config"])
    assert ck["iteration"] == 4 and ck["env_steps"] == 64
    assert cfg.algo == "cvar-ppo" and cfg.risk.alpha == 0.05 and cfg.seed == 3
    assert type(cfg.env) is type(saved.env) and cfg.env == saved.env
    assert cfg.env.num_envs == 4 and cfg.policy.hidden_dims == (8,)
    assert cfg.ppo == saved.ppo and cfg.runner.save_interval == 1
    if env == "go2":
        assert cfg.env.scenario == "push"
    else:
        assert cfg.env.max_steps == 12
    m = pd.read_csv(tmp_path / "runs" / "r" / "metrics.csv")
    assert list(m["iteration"]) == [1, 2, 3, 4]
    assert sorted(p.name for p in (tmp_path / "runs").iterdir()) == ["r"]  # no new run folder
    # a flag given with --resume overrides that setting only
    assert main(["train", "--resume", str(last), "--steps", "96", "--alpha", "0.1"]) == 0
    cfg2 = config_from_dict(load_checkpoint(last)["config"])
    assert cfg2.risk.alpha == 0.1 and cfg2.env == saved.env and cfg2.total_steps == 96
    capsys.readouterr()


def test_default_run_names_never_collide(tmp_path, monkeypatch):
    from riskloco.rl.config import TrainConfig
    from riskloco.rl.runner import default_run_name

    names = {default_run_name(TrainConfig()) for _ in range(2000)}
    assert len(names) == 2000


def test_a_folder_holding_a_runs_records_is_refused_to_a_new_run(tmp_path, capsys):
    """A run folder with any run's records (here the metrics rows and event file of a start
    killed before its first checkpoint) is refused to a new run, which would mix its rows and
    events with the old ones: exit 2, the records named, nothing changed. A folder with only a
    killed writer's temporary file holds no record: the run starts there (and removes it). A
    folder with a checkpoint is refused pointing at --resume."""
    runs = tmp_path / "runs"
    argv = [
        "train",
        "env:tiny",
        "--env.num-envs",
        "8",
        "--steps",
        "640",
        "--runner.log-dir",
        str(runs),
        "--runner.run-name",
        "r",
        "--runner.no-progress",
        "--runner.no-tensorboard",
    ]
    old = runs / "old"
    old.mkdir(parents=True)
    rows = "iteration,env_steps\n" + "".join(f"{i},{64 * i}\n" for i in range(1, 12))
    (old / "metrics.csv").write_text(rows)
    (old / "events.out.tfevents.1.host").write_bytes(b"events")
    code = main(argv[:-4] + ["--runner.run-name", "old", "--runner.no-progress"])
    err = capsys.readouterr().err
    assert code == 2, err
    assert "saved no checkpoint" in err and "metrics.csv with 11 rows" in err
    assert "--runner.run-name" in err
    assert (old / "metrics.csv").read_text() == rows
    assert sorted(p.name for p in old.iterdir()) == ["events.out.tfevents.1.host", "metrics.csv"]
    run = runs / "r"
    (run / "checkpoints").mkdir(parents=True)
    # killed while writing its first last.pt: only the writer's temporary file is there
    (run / "checkpoints" / ".last.k1l2d.pt").write_bytes(b"half a checkpoint")
    assert main(argv) == 0
    assert not (run / "checkpoints" / ".last.k1l2d.pt").exists()
    assert (run / "checkpoints" / "last.pt").is_file()
    assert main(argv) == 2
    assert "already holds a run" in capsys.readouterr().err
    # last.pt removed by hand: the advice names a checkpoint that exists
    ck = run / "checkpoints"
    (ck / "last.pt").rename(ck / "ckpt_000009.pt")
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert f"--resume {ck / 'ckpt_000009.pt'}" in err
    assert "last.pt" not in err
