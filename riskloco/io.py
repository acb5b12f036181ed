"""Durable, atomic file writes and up-front checks of input and output paths: the one I/O
module every part of riskloco writes through.

A write goes to a temporary file in the target folder; the file is fsync'd, given the mode a
plain ``open`` would give it (``0o666`` less the process umask; ``mkstemp`` alone would leave it
owner-only), renamed over the target with ``os.replace`` (atomic on POSIX) and the folder is
fsync'd so the rename itself survives a power cut. A reader therefore sees the old file or the
new one, never a half-written one, and a SIGKILL at any moment leaves at most a stray
``.<name>.*`` temporary file beside the target.

The ``check_*`` functions validate paths before any work starts and raise :class:`PathError`
(a ``ValueError``: the CLI turns it into exit status 2) naming the path and what is wrong.
"""

from __future__ import annotations

import json
import os
import tempfile
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

__all__ = [
    "PathError",
    "atomic_path",
    "atomic_write_bytes",
    "atomic_write_text",
    "atomic_write_json",
    "atomic_write_csv",
    "atomic_torch_save",
    "append_text",
    "fsync_dir",
    "file_mode",
    "check_input_file",
    "check_output_dir",
    "check_output_file",
    "is_temporary",
]


class PathError(ValueError):
    """A path given by the user cannot be used (missing, a folder, under a regular file, not
    writable, ...). The message names the path and what is allowed."""


_UMASK_LOCK = threading.Lock()


def _umask() -> int:
    """The process umask, read without changing it where /proc allows (else set and reset
    under a lock)."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    with _UMASK_LOCK:
        old = os.umask(0o022)
        os.umask(old)
    return old


def file_mode() -> int:
    """The mode a new regular file gets from ``open()``: ``0o666 & ~umask``."""
    return 0o666 & ~_umask()


def fsync_dir(path: str | Path) -> None:
    """fsync a folder (makes a rename or a new entry in it durable); a no-op where folders
    cannot be opened (Windows)."""
    try:
        fd = os.open(str(path), os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _fsync_file(path: str | Path) -> None:
    fd = os.open(str(path), os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _make_parent(path: Path) -> None:
    parent = path.parent
    if parent.exists():
        return
    missing = []
    p = parent
    while not p.exists():
        missing.append(p)
        p = p.parent
    parent.mkdir(parents=True, exist_ok=True)
    for m in reversed(missing):  # make the new folder entries durable too
        fsync_dir(m.parent)


def is_temporary(path: str | Path) -> bool:
    """Whether ``path`` is a writer's temporary file (:func:`atomic_path` names them
    ``.<stem>.<random><suffix>``), which a killed writer can leave behind: never a result."""
    return Path(path).name.startswith(".")


@contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside ``path`` with the same suffix (writers that pick the
    format from the suffix keep working). On a clean exit the file is fsync'd, given the
    umask's mode, renamed onto ``path`` and the folder fsync'd; on an error it is removed. The
    parent folder is created."""
    path = Path(path)
    _make_parent(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}.", suffix=path.suffix)
    os.close(fd)
    try:
        yield Path(tmp)
        os.chmod(tmp, file_mode())
        _fsync_file(tmp)
        os.replace(tmp, path)
        fsync_dir(path.parent)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def atomic_write_bytes(path: str | Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically and durably (see the module docstring)."""
    path = Path(path)
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)
    return path


def atomic_write_text(path: str | Path, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically and durably."""
    return atomic_write_bytes(path, text.encode("utf-8"))


def atomic_write_json(path: str | Path, obj: Any, indent: int = 2) -> Path:
    """``json.dumps(obj)`` to ``path`` atomically (non-JSON values are written with str())."""
    return atomic_write_text(path, json.dumps(obj, indent=indent, default=str) + "\n")


def atomic_write_csv(df: Any, path: str | Path) -> Path:
    """A pandas DataFrame as CSV (no index) to ``path`` atomically."""
    return atomic_write_text(path, df.to_csv(index=False))


def atomic_torch_save(obj: Any, path: str | Path) -> Path:
    """``torch.save(obj)`` to ``path`` atomically and durably."""
    import torch

    path = Path(path)
    with atomic_path(path) as tmp:
        torch.save(obj, tmp)
    return path


def append_text(path: str | Path, text: str, sync: bool = True) -> None:
    """Append ``text`` to ``path`` (created with the umask's mode when missing) and fsync it,
    so a line that was appended before a crash is on disk after it."""
    path = Path(path)
    new = not path.exists()
    if new:
        _make_parent(path)
    with open(path, "a", encoding="utf-8") as f:
        f.write(text)
        f.flush()
        if sync:
            os.fsync(f.fileno())
    if new and sync:
        fsync_dir(path.parent)


# -- checks made before any work starts ------------------------------------------------------


def _suffix_ok(p: Path, suffixes: tuple[str, ...]) -> bool:
    """No ``suffixes`` given, or ``p`` ends in one of them (one suffix, or two: ".csv.gz")."""
    if not suffixes:
        return True
    return p.suffix.lower() in suffixes or "".join(p.suffixes[-2:]).lower() in suffixes


def check_input_file(path: str | Path, what: str = "file", suffixes: tuple[str, ...] = ()) -> Path:
    """``path`` must be an existing, readable, non-empty regular file (with one of
    ``suffixes`` when given). Raises :class:`PathError` naming it."""
    p = Path(path)
    if not p.exists():
        raise PathError(f"{what} not found: {p}")
    if p.is_dir():
        hint = f" (expected a {'/'.join(suffixes)} file)" if suffixes else ""
        raise PathError(f"{what} {p} is a folder, not a file{hint}")
    if not p.is_file():
        raise PathError(f"{what} {p} is not a regular file")
    if not os.access(p, os.R_OK):
        raise PathError(f"{what} {p} is not readable (permission denied)")
    if p.stat().st_size == 0:
        raise PathError(f"{what} {p} is empty (0 bytes)")
    if not _suffix_ok(p, suffixes):
        raise PathError(f"{what} {p} must be a {' or '.join(suffixes)} file")
    return p


def _first_existing(p: Path) -> Path:
    q = p
    while not q.exists() and q != q.parent:
        q = q.parent
    return q


def check_output_dir(path: str | Path, what: str = "--out") -> Path:
    """``path`` must be a folder that exists or can be created and written: not a regular
    file, not under one, in a writable place. Creates nothing."""
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise PathError(f"{what} {p} is a file; give a folder")
    base = _first_existing(p.absolute())
    if not base.is_dir():
        raise PathError(f"{what} {p}: {base} is a regular file, so no folder can be made under it")
    if not os.access(base, os.W_OK | os.X_OK):
        raise PathError(f"{what} {p}: {base} is not writable (permission denied)")
    return p


def check_output_file(
    path: str | Path, what: str = "--out", suffixes: tuple[str, ...] = ()
) -> Path:
    """``path`` must be a file that can be (over)written: not a folder, its folder creatable
    and writable, with one of ``suffixes`` when given. Creates nothing."""
    p = Path(path)
    if p.is_dir():
        raise PathError(f"{what} {p} is a folder; give a file name")
    if not _suffix_ok(p, suffixes):
        raise PathError(f"{what} {p} must end in {' or '.join(suffixes)}")
    if p.exists() and not os.access(p, os.W_OK):
        raise PathError(f"{what} {p} is not writable (permission denied)")
    check_output_dir(p.parent if str(p.parent) else Path("."), what=f"{what} {p}: folder")
    return p
