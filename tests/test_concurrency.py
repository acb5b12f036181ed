"""Two commands on one output, run as real processes at the same time: the second is refused
(exit 2, naming the output and the holder) or waits its turn, and nothing the first writes is
lost. Two ``evaluate`` into one folder, two sweeps on one root, and a ``train`` beside an
``evaluate`` / ``export`` of the same run (whose checkpoint is rewritten while it is read);
behind the ``slow`` marker (about a minute together; ``make test-slow``), the exit status of
a signal in the default run."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

ROOT = Path(__file__).resolve().parents[1]


def _spawn(args: list[str], cwd: Path, log: Path) -> subprocess.Popen:
    env = {
        **os.environ,
        "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]),
    }
    env.pop("RISKLOCO_DEBUG", None)
    return subprocess.Popen(
        [sys.executable, "-m", "riskloco.cli", *args],
        cwd=cwd,
        env=env,
        stdout=open(log, "w"),  # noqa: SIM115 - closed with the process
        stderr=subprocess.STDOUT,
    )


def _run(args: list[str], cwd: Path, timeout: float = 300) -> tuple[int, str]:
    log = cwd / f"run_{time.monotonic_ns()}.log"
    p = _spawn(args, cwd, log)
    rc = p.wait(timeout=timeout)
    text = log.read_text()
    log.unlink()
    return rc, text


def _wait_for(path: Path, proc: subprocess.Popen, log: Path, timeout: float = 120) -> None:
    t0 = time.time()
    while not path.exists():
        assert proc.poll() is None, log.read_text()
        assert time.time() - t0 < timeout, f"{path} never appeared"
        time.sleep(0.05)


@contextlib.contextmanager
def _paused(proc: subprocess.Popen):
    """``proc`` stopped (SIGSTOP) for the block, holding what it holds: the second command
    surely meets the first mid-work, however fast the first is."""
    proc.send_signal(signal.SIGSTOP)
    try:
        yield
    finally:
        proc.send_signal(signal.SIGCONT)


@pytest.mark.slow
def test_two_evaluates_into_one_folder(tmp_path):
    """The second, started while the first holds the folder, is refused before it writes;
    the first finishes with every one of its episodes."""
    from riskloco.policies import shipped_family

    go2 = next(p for p in shipped_family() if Path(p).stem == "ppo")
    args = ["evaluate", go2, "--protocol", "smoke", "--scenarios", "nominal", "--out", "ev"]
    first = _spawn(args, tmp_path, tmp_path / "first.log")
    try:
        _wait_for(tmp_path / "ev" / ".lock", first, tmp_path / "first.log")
        with _paused(first):
            rc, text = _run(args, tmp_path)
        assert rc == 2, text
        assert "in use by another riskloco evaluate" in text and f"pid {first.pid}" in text, text
        assert first.wait(timeout=300) == 0, (tmp_path / "first.log").read_text()
    finally:
        if first.poll() is None:
            first.kill()
    eps = pd.read_csv(tmp_path / "ev" / "episodes.csv")
    assert len(eps) > 0 and set(eps["scenario"]) == {"nominal"}
    assert not (tmp_path / "ev" / ".lock").exists()


@pytest.mark.slow
def test_two_sweeps_on_one_root(tmp_path):
    """A second sweep on a root a sweep is running is refused (exit 2, naming --root's holder);
    the first one's trials all finish and are recorded."""
    args = ["sweep", "--env", "tiny", "--algos", "ppo", "--seeds", "2", "--steps", "1920"]
    args += ["--num-envs", "8", "--root", "sw"]
    first = _spawn(args, tmp_path, tmp_path / "first.log")
    try:
        _wait_for(tmp_path / "sw" / ".lock", first, tmp_path / "first.log")
        with _paused(first):
            rc, text = _run(args, tmp_path)
        assert rc == 2, text
        assert "in use by another riskloco sweep" in text and "--root" in text, text
        assert first.wait(timeout=300) == 0, (tmp_path / "first.log").read_text()
    finally:
        if first.poll() is None:
            first.kill()
    status = json.loads((tmp_path / "sw" / "sweep.json").read_text())
    assert sorted(status) == ["ppo_a1_s0", "ppo_a1_s1"]
    assert all(s["status"] == "finished" for s in status.values()), status


@pytest.mark.slow
def test_train_beside_an_evaluate_of_the_same_run(tmp_path):
    """While a Go2 training rewrites its last.pt every iteration: an evaluate and an export of
    that checkpoint read a whole one (atomic replace: never a torn file) and finish; an
    evaluate into the run folder itself and a resume of the run are refused (the training
    holds the folder); the training finishes with every iteration recorded once."""
    train = ["train", "--env.num-envs", "4", "--ppo.num-steps", "8", "--steps", str(4 * 8 * 60)]
    train += ["--runner.save-interval", "1", "--runner.log-dir", "runs", "--runner.run-name", "r"]
    train += ["--runner.no-progress", "--runner.no-tensorboard"]
    proc = _spawn(train, tmp_path, tmp_path / "train.log")
    last = tmp_path / "runs" / "r" / "checkpoints" / "last.pt"
    try:
        _wait_for(last, proc, tmp_path / "train.log", timeout=300)
        ev = ["evaluate", str(last), "--protocol", "smoke", "--scenarios", "nominal"]
        rc, text = _run([*ev, "--out", "ev"], tmp_path)
        assert rc == 0, text
        rc, text = _run(["export", str(last), "--out", "p.onnx"], tmp_path)
        assert rc == 0, text
        if proc.poll() is None:  # still training: its folder is its own
            with _paused(proc):
                rc, text = _run([*ev, "--out", "runs/r"], tmp_path)
                assert rc == 2 and "in use by another training" in text, text
                rc, text = _run(["train", "--resume", str(last), "--steps", "100000"], tmp_path)
                assert rc == 2 and "in use by another training" in text, text
        assert proc.wait(timeout=600) == 0, (tmp_path / "train.log").read_text()
    finally:
        if proc.poll() is None:
            proc.kill()
    iters = pd.read_csv(tmp_path / "runs" / "r" / "metrics.csv")["iteration"].tolist()
    assert iters == list(range(1, 61))
    assert len(pd.read_csv(tmp_path / "ev" / "episodes.csv")) > 0


@pytest.mark.parametrize(
    "sig, code",
    [(signal.SIGTERM, 143), pytest.param(signal.SIGINT, 130, marks=pytest.mark.slow)],
    ids=["SIGTERM", "SIGINT"],
)
def test_a_signal_exits_128_plus_its_number(tmp_path, sig, code):
    """A signal to a training: it saves a checkpoint and exits 128 + the signal's number
    (SIGTERM 143, SIGINT 130), the status a shell gives a process the signal killed, so
    scripts tell a stop from a failure (1) and from bad input (2)."""
    run, log = tmp_path / "runs" / "r", tmp_path / "train.log"
    args = ["train", "env:tiny", "--env.num-envs", "8", "--ppo.num-steps", "8"]
    args += ["--steps", "10000000", "--runner.save-interval", "1", "--runner.log-dir"]
    args += ["runs", "--runner.run-name", "r", "--runner.no-progress", "--runner.no-tensorboard"]
    proc = _spawn(args, tmp_path, log)
    try:
        _wait_for(run / "checkpoints" / "ckpt_000002.pt", proc, log)
        proc.send_signal(sig)
        assert proc.wait(timeout=120) == code, log.read_text()
    finally:
        if proc.poll() is None:
            proc.kill()
    assert "interrupted" in log.read_text()
    assert (run / "checkpoints" / "last.pt").exists()
