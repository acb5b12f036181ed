"""riskloco.io: atomic writes honour the umask, fsync file and folder, leave no temporary file
behind on an error; path checks name the bad path before any work."""

from __future__ import annotations

import os
import stat

import pytest

from riskloco import io as rio


@pytest.fixture
def umask():
    def set_mask(m: int) -> None:
        os.umask(m)

    old = os.umask(0o022)
    os.umask(old)
    yield set_mask
    os.umask(old)


@pytest.mark.parametrize("mask", [0o022, 0o077, 0o002])
def test_atomic_writes_honour_the_umask(tmp_path, umask, mask):
    umask(mask)
    for i, write in enumerate(
        (
            lambda p: rio.atomic_write_text(p, "x"),
            lambda p: rio.atomic_write_bytes(p, b"x"),
            lambda p: rio.atomic_write_json(p, {"a": 1}),
            lambda p: rio.atomic_torch_save({"a": 1}, p),
            lambda p: rio.append_text(p, "line\n"),
        )
    ):
        p = tmp_path / f"f{i}"
        write(p)
        assert stat.S_IMODE(p.stat().st_mode) == 0o666 & ~mask, (i, oct(p.stat().st_mode))


def test_atomic_write_replaces_and_cleans_up(tmp_path):
    p = tmp_path / "deep" / "er" / "a.txt"
    rio.atomic_write_text(p, "one")
    rio.atomic_write_text(p, "two")
    assert p.read_text() == "two"
    with pytest.raises(RuntimeError), rio.atomic_path(p) as tmp:
        tmp.write_text("half")
        raise RuntimeError("writer died")
    assert p.read_text() == "two"
    assert sorted(x.name for x in p.parent.iterdir()) == ["a.txt"]


def test_writes_fsync_file_and_folder(tmp_path, monkeypatch):
    synced: list[str] = []
    real = os.fsync

    def spy(fd):
        synced.append(
            os.readlink(f"/proc/self/fd/{fd}") if os.path.exists("/proc/self/fd") else "?"
        )
        return real(fd)

    monkeypatch.setattr(os, "fsync", spy)
    p = tmp_path / "b.json"
    rio.atomic_write_json(p, [1, 2])
    assert any(s.startswith(str(tmp_path / ".b.")) for s in synced), synced  # the file
    assert str(tmp_path) in synced  # its folder, after the rename


def test_path_checks_name_the_path(tmp_path):
    f = tmp_path / "file.txt"
    f.write_text("x")
    with pytest.raises(rio.PathError, match="is a regular file"):
        rio.check_output_dir(f / "sub")
    with pytest.raises(rio.PathError, match="is a regular file; give a folder"):
        rio.check_output_dir(f)
    with pytest.raises(rio.PathError, match="is a folder"):
        rio.check_output_file(tmp_path)
    with pytest.raises(rio.PathError, match=r"must end in \.onnx"):
        rio.check_output_file(tmp_path / "x.txt", suffixes=(".onnx",))
    with pytest.raises(rio.PathError, match="not found"):
        rio.check_input_file(tmp_path / "nope.pt", "checkpoint")
    with pytest.raises(rio.PathError, match="is a folder"):
        rio.check_input_file(tmp_path, "checkpoint")
    (tmp_path / "empty.pt").write_bytes(b"")
    with pytest.raises(rio.PathError, match="empty"):
        rio.check_input_file(tmp_path / "empty.pt", "checkpoint")
    assert rio.check_output_dir(tmp_path / "new" / "folder") == tmp_path / "new" / "folder"
    assert not (tmp_path / "new").exists()  # checks create nothing


def test_check_input_file_takes_a_double_suffix(tmp_path):
    from riskloco.io import PathError, check_input_file

    gz = tmp_path / "episodes.csv.gz"
    gz.write_bytes(b"x")
    assert check_input_file(gz, "CSV", suffixes=(".csv", ".csv.gz")) == gz
    other = tmp_path / "episodes.tar.gz"
    other.write_bytes(b"x")
    with pytest.raises(PathError, match="must be a .csv or .csv.gz file"):
        check_input_file(other, "CSV", suffixes=(".csv", ".csv.gz"))


# -- a full disk and a file-size limit, for every kind of file the project writes ---------------

#: run in a child process: ``python -c WRITERS MODE:FOLDER ...``. For each kind of writer it
#: writes a good file, then (MODE "fsize") lowers the file-size limit (RLIMIT_FSIZE, `ulimit
#: -f`) below the new file's size or (MODE "full") fills FOLDER's small file system, writes
#: again through the same writer, and reports what was raised and whether the good file is
#: intact.
WRITERS = r"""
import json, os, resource, sys
from pathlib import Path

LIMIT = 64 * 1024
import numpy as np, pandas as pd, torch
import matplotlib
matplotlib.use("Agg")
import matplotlib.pyplot as plt
from riskloco import io as rio
from riskloco.rl.checkpoint import save_checkpoint
from riskloco.rl.config import PolicyConfig, PPOConfig, RunnerConfig, TinyEnvConfig, TrainConfig
from riskloco.rl.export import export_onnx
from riskloco.rl.runner import Runner
from riskloco.sim.render import write_video
from riskloco.studies.core.common import save_figure

torch.set_num_threads(1)
cfg = TrainConfig(
    algo="ppo", total_steps=2 * 8 * 8, env=TinyEnvConfig(num_envs=8),
    policy=PolicyConfig(hidden_dims=(256, 256)), ppo=PPOConfig(num_steps=8, num_epochs=1, num_minibatches=1),
    runner=RunnerConfig(progress=False, tensorboard=False),
)
r = Runner(cfg.make_env(), cfg, None)
r.learn(1)
ck_a = r.checkpoint_dict()
r.learn(1)
ck_b = r.checkpoint_dict()
import tempfile
src = Path(tempfile.mkdtemp())
save_checkpoint(src / "a.pt", ck_a)
save_checkpoint(src / "b.pt", ck_b)
rng = np.random.default_rng(0)

def fig(big):
    f, ax = plt.subplots(figsize=(8, 8) if big else (1, 1))
    ax.imshow(rng.random((600, 600, 3)) if big else np.zeros((2, 2)))
    return f

KINDS = {
    # kind: (file name, write the good file, write the new one)
    "checkpoint": ("ckpt.pt", lambda p: save_checkpoint(p, ck_a), lambda p: save_checkpoint(p, ck_b)),
    "onnx": ("policy.onnx", lambda p: export_onnx(src / "a.pt", p, verbose=False),
             lambda p: export_onnx(src / "b.pt", p, verbose=False)),
    "csv": ("table.csv", lambda p: rio.atomic_write_csv(pd.DataFrame({"a": [1]}), p),
            lambda p: rio.atomic_write_csv(pd.DataFrame({"a": rng.random(20000)}), p)),
    "json": ("data.json", lambda p: rio.atomic_write_json(p, {"a": 1}),
             lambda p: rio.atomic_write_json(p, {"a": rng.random(20000).tolist()})),
    "report": ("REPORT.md", lambda p: rio.atomic_write_text(p, "# old\n"),
               lambda p: rio.atomic_write_text(p, "# new\n" + "x" * 200_000)),
    "figure": ("fig.png", lambda p: save_figure(fig(False), p.with_suffix("")),
               lambda p: save_figure(fig(True), p.with_suffix(""))),
    "video": ("clip.mp4", lambda p: write_video(np.zeros((4, 32, 32, 3), np.uint8), p, 10),
              lambda p: write_video(rng.integers(0, 255, (30, 256, 256, 3), dtype=np.uint8), p, 10)),
    "metrics": ("metrics.csv", lambda p: rio.append_text(p, "iteration,x\n" + "1,2\n" * 15000),
                lambda p: rio.append_text(p, "3,4\n" * 5000)),
}
def run(mode, root):
  out = {}
  soft, hard = resource.getrlimit(resource.RLIMIT_FSIZE)
  for kind, (name, good, new) in KINDS.items():
      d = root / kind
      d.mkdir()
      p = d / name
      good(p)
      before = p.read_bytes()
      filler = root / "filler"
      if mode == "fsize":
          resource.setrlimit(resource.RLIMIT_FSIZE, (LIMIT, hard))
      else:  # fill the file system to the last byte
          with open(filler, "wb", buffering=0) as f:
              for chunk in (65536, 4096, 1):
                  try:
                      while True:
                          f.write(b"\0" * chunk)
                  except OSError:
                      pass
      try:
          new(p)
          res = {"raised": None}
      except Exception as e:
          res = {"raised": type(e).__name__, "message": str(e)}
      finally:
          resource.setrlimit(resource.RLIMIT_FSIZE, (soft, hard))
          filler.unlink(missing_ok=True)
      res["intact"] = p.read_bytes() == before
      res["path"] = str(p)
      res["left"] = sorted(x.name for x in d.iterdir() if x.name != name and not x.name.endswith(".svg"))
      out[kind] = res
  return out

print("RESULT " + json.dumps({m: run(m, Path(d)) for m, d in (a.split(":", 1) for a in sys.argv[1:])}))
"""

KINDS = ("checkpoint", "onnx", "csv", "json", "report", "figure", "video", "metrics")


@pytest.fixture(scope="module")
def writers(tmp_path_factory) -> dict:
    """Every writer against `ulimit -f` (RLIMIT_FSIZE = 64 KiB) and on a small tmpfs filled to
    the last byte, in one child process (a private mount namespace, `unshare -r -m`, where
    user namespaces are allowed: no root needed; elsewhere the full-disk half is skipped)."""
    import json
    import shutil
    import subprocess
    import sys

    fsize, full = tmp_path_factory.mktemp("fsize"), tmp_path_factory.mktemp("full")
    wrap, args = [], [f"fsize:{fsize}"]
    if shutil.which("unshare"):
        probe = ["unshare", "-r", "-m", "sh", "-c", f"mount -t tmpfs -o size=1m tmpfs {full}"]
        if subprocess.run(probe, capture_output=True).returncode == 0:
            mount = 'mount -t tmpfs -o size=8m tmpfs "$0" && exec "$@"'
            wrap, args = (
                ["unshare", "-r", "-m", "sh", "-c", mount, str(full)],
                [*args, f"full:{full}"],
            )
    proc = subprocess.run(
        [*wrap, sys.executable, "-c", WRITERS, *args], capture_output=True, text=True, timeout=300
    )
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT ")]
    if not lines:
        pytest.fail("the writers' child failed:\n" + proc.stdout[-2000:] + proc.stderr[-4000:])
    return json.loads(lines[-1][len("RESULT ") :])


@pytest.mark.parametrize("kind", KINDS)
def test_a_file_size_limit_leaves_the_previous_file_intact(kind, writers):
    res = writers["fsize"][kind]
    assert res["raised"] == "WriteError", res
    assert "file too large" in res["message"] and res["path"] in res["message"], res
    assert res["intact"], f"{kind}: the previous file was damaged"
    assert res["left"] == [], f"{kind}: left {res['left']}"


@pytest.mark.parametrize("kind", KINDS)
def test_a_full_disk_leaves_the_previous_file_intact(kind, writers):
    if "full" not in writers:
        pytest.skip("no user namespaces here: cannot mount a small file system")
    res = writers["full"][kind]
    assert res["raised"] == "WriteError", res
    assert "disk full" in res["message"] and res["path"] in res["message"], res
    assert res["intact"], f"{kind}: the previous file was damaged"
    assert res["left"] == [], f"{kind}: left {res['left']}"


def test_a_failed_append_cuts_the_half_line_back(tmp_path, monkeypatch):
    """An append that fails part-way (the disk fills after some bytes) leaves the file as it
    was, not with half a metrics row."""
    import errno

    p = tmp_path / "metrics.csv"
    rio.append_text(p, "iteration,x\n1,2\n")
    real = os.write
    calls = []

    def half_then_full(fd, data):
        calls.append(len(data))
        if len(calls) == 1:
            return real(fd, bytes(data[: len(data) // 2]))
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(os, "write", half_then_full)
    with pytest.raises(rio.WriteError, match=r"disk full.*previous metrics.csv is unchanged"):
        rio.append_text(p, "2,3\n" * 10)
    monkeypatch.undo()
    assert p.read_text() == "iteration,x\n1,2\n"


def test_output_lock_refuses_a_second_writer_and_cleans_up(tmp_path):
    """Another process holding an output's lock: refused with its pid and what it is; the lock
    goes with the holder; a folder the refused command would have created is not left."""
    import subprocess
    import sys

    out = tmp_path / "ev"
    holder = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import fcntl, os, sys, time; p = sys.argv[1]; os.makedirs(p, exist_ok=True);"
            "fd = os.open(p + '/.lock', os.O_RDWR | os.O_CREAT); fcntl.flock(fd, fcntl.LOCK_EX);"
            "os.write(fd, f'{os.getpid()} riskloco evaluate'.encode()); print('held', flush=True);"
            "time.sleep(60)",
            str(out),
        ],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert holder.stdout.readline().strip() == "held"
        with pytest.raises(
            rio.OutputLocked, match=rf"in use by another riskloco evaluate \(pid {holder.pid}\)"
        ):
            with rio.output_lock(out, label="riskloco evaluate"):
                pass
    finally:
        holder.kill()
        holder.wait()
    with rio.output_lock(out, label="x"):  # the holder died: free
        assert (out / ".lock").read_text().startswith(f"{os.getpid()} x")
    assert not (out / ".lock").exists()
    fresh = tmp_path / "a" / "b"
    with rio.output_lock(fresh):
        assert fresh.is_dir()
    assert not (tmp_path / "a").exists()  # nothing written: nothing left
    with rio.output_lock(tmp_path / "f.onnx", folder=False):
        assert (tmp_path / ".f.onnx.lock").exists()
    assert not (tmp_path / ".f.onnx.lock").exists()


def test_an_output_that_is_an_input_is_refused(tmp_path):
    f = tmp_path / "log.csv"
    f.write_text("policy,return\na,1\n")
    (tmp_path / "link.csv").symlink_to(f)
    for out in (f, tmp_path / "link.csv", tmp_path / "." / "log.csv"):
        with pytest.raises(rio.PathError, match="is the input file"):
            rio.check_not_input(out, [f])
    rio.check_not_input(tmp_path / "other.csv", [f])


# -- data files read like checkpoints -----------------------------------------------------------


def test_read_table_names_the_file_the_row_and_the_column(tmp_path):
    import gzip

    from riskloco.domains import Real

    ret = {"return": Real(-1e9, 1e9)}
    good = tmp_path / "ok.csv.gz"
    good.write_bytes(gzip.compress(b"policy,return\na,1.5\nb,-2\n"))
    df = rio.read_table(good, "CSV", columns=("policy",), numeric=ret, text=("policy",))
    assert df["return"].tolist() == [1.5, -2.0] and df["policy"].tolist() == ["a", "b"]
    cases = {
        b"policy,return\na,1\nb,x\n": r"row 2 \(line 3\), column 'return': 'x' is not a number",
        b"policy,return\na,1e308\n": r"row 1 \(line 2\), column 'return': '1e308' is outside",
        b"policy,return\na,nan\n": r"'nan' is not finite",
        b"policy,score\na,1\n": r"missing 'return'",
        b"policy,return\n": r"has a header but no rows",
    }
    for i, (data, msg) in enumerate(cases.items()):
        p = tmp_path / f"c{i}.csv"
        p.write_bytes(data)
        with pytest.raises(rio.PathError, match=rf"^CSV {p}: .*{msg}"):
            rio.read_table(p, "CSV", columns=("policy",), numeric=ret)
    cut = tmp_path / "cut.csv.gz"
    cut.write_bytes(good.read_bytes()[:20])
    with pytest.raises(rio.PathError, match=rf"^CSV {cut}: is a truncated gzip file"):
        rio.read_table(cut, "CSV", numeric=ret)
    bad = tmp_path / "bad.csv.gz"
    bad.write_bytes(b"\x1f\x8b\x08\x00\x00\x00\x00\x00" + bytes(range(256)))
    with pytest.raises(rio.PathError, match=rf"^CSV {bad}: is a corrupt gzip file"):
        rio.read_table(bad, "CSV", numeric=ret)


def test_atomic_torch_save_gives_the_same_bytes_for_the_same_object(tmp_path):
    """torch names a file's archive after the file; the temporary name would make every
    save of one object differ (a committed policy rewritten by a rerun)."""
    import torch

    from riskloco.io import atomic_torch_save

    obj = {"w": torch.arange(6.0).reshape(2, 3), "k": 1}
    a = atomic_torch_save(obj, tmp_path / "a.pt").read_bytes()
    b = atomic_torch_save(obj, tmp_path / "a.pt").read_bytes()
    assert a == b and torch.equal(torch.load(tmp_path / "a.pt")["w"], obj["w"])
