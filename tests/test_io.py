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
    with pytest.raises(rio.PathError, match="is a file; give a folder"):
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
