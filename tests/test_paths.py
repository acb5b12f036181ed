"""Path domains (riskloco.paths): each kind's problems named, what the CLI checks, and an
output that never replaces anything but a regular file."""

from __future__ import annotations

import os
import stat
import subprocess

import pytest

from riskloco import io as rio
from riskloco import paths as P
from riskloco.domains import DomainError, check_value


@pytest.fixture
def tree(tmp_path):
    (tmp_path / "f.csv").write_text("policy,return\na,1\n")
    (tmp_path / "empty.pt").write_bytes(b"")
    (tmp_path / "d").mkdir()
    os.mkfifo(tmp_path / "fifo")
    (tmp_path / "dangling").symlink_to(tmp_path / "gone")
    (tmp_path / "null.csv").symlink_to("/dev/null")
    return tmp_path


def test_inputs_name_each_problem(tree):
    f = P.InputFile()
    assert f.problem(str(tree / "f.csv")) is None
    assert f.problem(str(tree / "nope")) == "not found"
    assert f.problem(str(tree / "d")) == "is a folder, not a file"
    assert f.problem(str(tree / "fifo")) == "is a FIFO (named pipe), not a regular file"
    assert f.problem("/dev/null") == "is a character device, not a regular file"
    assert "dangling symbolic link" in f.problem(str(tree / "dangling"))
    assert (
        f.problem(str(tree / "f.csv" / "x"))
        == f"{tree / 'f.csv'} is a regular file, so nothing can be under it"
    )
    assert f.problem(str(tree / "empty.pt")) == "is empty (0 bytes)"
    assert P.CsvFile().problem(str(tree / "empty.pt")) == "is empty (0 bytes)"
    assert P.CsvFile().problem(str(tree / "f.csv")) is None
    assert P.InputDir().problem(str(tree / "d")) is None
    assert P.InputDir().problem(str(tree / "fifo")) == "is a FIFO (named pipe), not a folder"


def test_outputs_name_each_problem(tree):
    o, d = P.OutputFile(suffixes=(".csv",)), P.OutputDir()
    assert o.problem(str(tree / "new.csv")) is None
    assert o.problem(str(tree / "f.csv")) is None  # a regular file may be replaced
    assert "is a character device; an output replaces only a regular file" in o.problem(
        str(tree / "null.csv")
    )
    assert "is a FIFO (named pipe); an output replaces only" in o.problem(str(tree / "fifo"))
    assert o.problem(str(tree / "d")) == "is a folder; give a file name"
    assert o.problem(str(tree / "x.txt")) == "must end in .csv"
    assert "dangling symbolic link" in o.problem(str(tree / "dangling"))
    assert d.problem(str(tree / "new" / "deeper")) is None
    assert not (tree / "new").exists()  # a check makes nothing
    assert d.problem(str(tree / "f.csv")) == "is a regular file; give a folder"
    assert d.problem("/dev/null") == "is a character device; give a folder"
    assert "dangling symbolic link" in d.problem(str(tree / "dangling"))
    assert "/proc cannot hold new files" in d.problem("/proc/riskloco-x")
    assert [p.name for p in tree.iterdir() if p.name.startswith(".riskloco-probe")] == []


def test_an_immutable_folder_is_seen_before_any_work(tmp_path):
    imm = tmp_path / "imm"
    imm.mkdir()
    if subprocess.run(["chattr", "+i", str(imm)], capture_output=True).returncode != 0:
        pytest.skip("chattr +i needs root and a file system that has it")
    try:
        assert P.OutputDir().problem(str(imm)) == f"{imm} is not writable (permission denied)"
        assert "not writable" in P.OutputFile().problem(str(imm / "x.csv"))
    finally:
        subprocess.run(["chattr", "-i", str(imm)], check=True)


def test_the_form_is_a_domain_and_the_file_system_a_path_check(tree):
    """Building a config checks the form only ('' and control characters); the file system
    is asked by check_path (the command line), naming the flag."""
    with pytest.raises(DomainError, match="--out must be a path to an output folder"):
        check_value("--out", P.OutputDir(), "")
    check_value("--out", P.OutputDir(), str(tree / "f.csv"))  # the form is fine
    with pytest.raises(rio.PathError, match=r"^--out .*f\.csv: is a regular file; give a folder$"):
        P.OutputDir().check_path("--out", str(tree / "f.csv"))


def test_a_write_never_replaces_a_non_regular_file(tree):
    for target in (tree / "fifo", tree / "d"):
        mode = os.lstat(target).st_mode
        with pytest.raises(rio.PathError, match="an output replaces only a regular file"):
            rio.atomic_write_text(target, "x")
        assert stat.S_IFMT(os.lstat(target).st_mode) == stat.S_IFMT(mode)
    if os.geteuid() == 0:  # a real device node, as the probe found (export --out onto it)
        os.mknod(tree / "dev.onnx", stat.S_IFCHR | 0o666, os.makedev(1, 3))
        with pytest.raises(rio.PathError, match="is a character device"):
            rio.atomic_write_bytes(tree / "dev.onnx", b"x")
        assert stat.S_ISCHR(os.lstat(tree / "dev.onnx").st_mode)
    assert list(p.name for p in tree.iterdir() if p.name.startswith(".")) == []
