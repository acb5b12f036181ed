"""Durable, atomic file writes and up-front checks of input and output paths: the one I/O
module every part of riskloco writes through.

A write goes to a temporary file in the target folder; the file is fsync'd, given the mode a
plain ``open`` would give it (``0o666`` less the process umask; ``mkstemp`` alone would leave it
owner-only), renamed over the target with ``os.replace`` (atomic on POSIX) and the folder is
fsync'd so the rename itself survives a power cut. A reader therefore sees the old file or the
new one, never a half-written one, and a SIGKILL at any moment leaves at most a stray
``.<name>.*`` temporary file beside the target.

A write that fails (a full disk, the process's file-size limit, a read-only folder, ...)
raises :class:`WriteError`, an ``OSError`` whose message names the target file and the cause
("disk full", "file too large", ...); the temporary file is removed and the previous file is
left as it was. A writer that reports success although its file reached the file-size limit
or filled the disk (ffmpeg through imageio does: it leaves a cut-off video) is refused the
same way. :func:`append_text` (metrics rows) cuts a half-written line back off.

:func:`output_lock` is the one lock of an output (a run folder, an evaluation folder, an ONNX
file): an advisory ``flock`` on a hidden lock file, so a second writer is refused with the
holder's pid instead of racing the first.

The ``check_*`` functions validate paths before any work starts and raise :class:`PathError`
(a ``ValueError``: the CLI turns it into exit status 2) naming the path and what is wrong.
:func:`read_table` reads a data file (CSV, plain or gzipped) the way a checkpoint is read: a
corrupt or truncated file names the file, a bad value its file, row and column, and a value
outside its column's domain is refused.
"""

from __future__ import annotations

import errno
import fcntl
import gzip
import json
import os
import tempfile
import threading
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from riskloco.paths import (
    PathError,
    input_dir_problem,
    input_file_problem,
    kind_of,
    output_dir_problem,
    output_file_problem,
    problem_text,
)

__all__ = [
    "PathError",
    "WriteError",
    "OutputLocked",
    "output_lock",
    "check_not_input",
    "atomic_savefig",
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
    "check_input_dir",
    "check_output_dir",
    "check_output_file",
    "is_temporary",
    "read_table",
]


class WriteError(OSError):
    """A file could not be written: ``path`` the file, ``cause`` what went wrong ("disk full
    (no space left on device)", "file too large (...)", "permission denied", ...). The previous
    file at ``path`` is unchanged (atomic writes) or cut back to its old length (appends)."""

    def __init__(self, path: str | Path, cause: str, code: int = 0, existed: bool = True):
        super().__init__(code, cause, str(path))
        self.path, self.cause = Path(path), cause
        self.existed = existed

    def __str__(self) -> str:
        keep = f"the previous {self.path.name} is unchanged" if self.existed else "nothing written"
        return f"cannot write {self.path}: {self.cause}; {keep}"


class OutputLocked(ValueError):
    """Another process is writing this output (a run folder, an output folder or file)."""


def _fsize_limit() -> int | None:
    """The process's file-size limit in bytes (``ulimit -f``), None when unlimited."""
    try:
        import resource

        soft = resource.getrlimit(resource.RLIMIT_FSIZE)[0]
    except (ImportError, OSError, ValueError):
        return None
    return None if soft == resource.RLIM_INFINITY else int(soft)


def _failure_cause(e: BaseException, folder: Path, written: int) -> tuple[int, str] | None:
    """Why a write to ``folder`` failed after ``written`` bytes: (errno, text), or None when
    ``e`` is no I/O failure (a writer's own error, re-raised as it is). A writer that reports
    the failure in its own words (ffmpeg killed by SIGXFSZ, a library that wraps the OSError)
    is recognised by the limit it ran into."""
    code = e.errno if isinstance(e, OSError) else None
    limit = _fsize_limit()
    if code == errno.EFBIG or (limit is not None and written >= limit):
        what = f"the file-size limit (ulimit -f) is {limit} bytes" if limit else "over the limit"
        return errno.EFBIG, f"file too large ({what})"
    if code in (errno.ENOSPC, errno.EDQUOT):
        return code, (
            "disk full (no space left on device)" if code == errno.ENOSPC else "disk quota exceeded"
        )
    try:
        st = os.statvfs(folder)
        if st.f_bavail * st.f_frsize < 65536:
            return errno.ENOSPC, "disk full (no space left on device)"
    except OSError:
        pass
    if isinstance(e, OSError):
        return code or 0, (e.strerror or str(e) or type(e).__name__).lower()
    return None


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
    umask's mode, renamed onto ``path`` and the folder fsync'd; on an error it is removed and
    ``path`` is left as it was. The parent folder is created. A failed write (a full disk, the
    file-size limit, permissions) raises :class:`WriteError` naming ``path`` and the cause."""
    path = Path(path)
    _refuse_special(path)
    existed = path.exists()
    try:
        _make_parent(path)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}.", suffix=path.suffix)
        os.close(fd)
    except OSError as e:
        cause = _failure_cause(e, _first_existing(path.parent.absolute()), 0)
        raise WriteError(path, cause[1], cause[0], existed) from e  # type: ignore[index]
    try:
        yield Path(tmp)
        _check_complete(Path(tmp))
        os.chmod(tmp, file_mode())
        _fsync_file(tmp)
        _refuse_special(path)  # made since the start? still never replaced
        os.replace(tmp, path)
        fsync_dir(path.parent)
    except BaseException as e:
        written = os.path.getsize(tmp) if os.path.exists(tmp) else 0
        if os.path.exists(tmp):
            os.unlink(tmp)
        cause = _failure_cause(e, path.parent, written) if isinstance(e, Exception) else None
        if cause is None or isinstance(e, WriteError):
            raise
        raise WriteError(path, cause[1], cause[0], existed) from e


def _refuse_special(path: Path) -> None:
    """An output replaces only a regular file (or a link, itself replaced): a folder, a FIFO,
    a device or a socket at ``path`` raises :class:`PathError` and nothing is written."""
    import stat

    try:
        st = os.lstat(path)
    except OSError:
        return
    if stat.S_ISREG(st.st_mode) or stat.S_ISLNK(st.st_mode):
        return
    raise PathError(
        f"{path} is {kind_of(st.st_mode)}; an output replaces only a regular file, nothing written"
    )


def _check_complete(tmp: Path) -> None:
    """Raise OSError when a writer that reported success may have been cut short: its file
    reaches the file-size limit (writes past it fail, and some writers, ffmpeg through
    imageio among them, do not say so) or the file system has no free block left."""
    size = os.path.getsize(tmp)
    limit = _fsize_limit()
    if limit is not None and size >= limit:
        raise OSError(errno.EFBIG, "File too large", str(tmp))
    try:
        st = os.statvfs(tmp.parent)
    except OSError:
        return
    free = st.f_bfree if os.geteuid() == 0 else st.f_bavail  # root may use the reserve
    if free == 0 and st.f_blocks > 0:
        raise OSError(errno.ENOSPC, "No space left on device", str(tmp))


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
    """A pandas DataFrame as CSV (no index) to ``path`` atomically (gzipped for ``.gz``)."""
    data = df.to_csv(index=False).encode("utf-8")
    if str(path).lower().endswith(".gz"):
        data = gzip.compress(data, mtime=0)
    return atomic_write_bytes(path, data)


def atomic_savefig(fig: Any, path: str | Path, **kwargs: Any) -> Path:
    """``fig.savefig(path, **kwargs)`` (matplotlib) atomically; the format comes from the
    suffix of ``path`` unless ``format`` is given."""
    path = Path(path)
    kwargs.setdefault("format", path.suffix.lstrip(".").lower() or None)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, **kwargs)
    return path


def atomic_torch_save(obj: Any, path: str | Path) -> Path:
    """``torch.save(obj)`` to ``path`` atomically and durably. Serialised in memory first:
    torch names a file's archive after the file, which would be the random temporary name, so
    the same object now always gives the same bytes."""
    import io

    import torch

    buf = io.BytesIO()
    torch.save(obj, buf)
    return atomic_write_bytes(Path(path), buf.getvalue())


def append_text(path: str | Path, text: str, sync: bool = True) -> None:
    """Append ``text`` to ``path`` (created with the umask's mode when missing) and fsync it,
    so a line that was appended before a crash is on disk after it. A failed append (a full
    disk, the file-size limit) cuts the file back to its old length, so no half line is left,
    and raises :class:`WriteError`."""
    path = Path(path)
    new = not path.exists()
    data = text.encode("utf-8")
    try:
        if new:
            _make_parent(path)
        fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, file_mode())
    except OSError as e:
        cause = _failure_cause(e, _first_existing(path.parent.absolute()), 0)
        raise WriteError(path, cause[1], cause[0], not new) from e  # type: ignore[index]
    start = os.fstat(fd).st_size
    try:
        view = memoryview(data)
        while view:
            n = os.write(fd, view)
            view = view[n:]
        if sync:
            os.fsync(fd)
    except OSError as e:
        written = os.fstat(fd).st_size
        try:
            os.ftruncate(fd, start)
        except OSError:
            pass
        os.close(fd)
        if new and start == 0:
            path.unlink(missing_ok=True)
        cause = _failure_cause(e, path.parent, written)
        raise WriteError(path, cause[1], cause[0], not new) from e  # type: ignore[index]
    os.close(fd)
    if new and sync:
        fsync_dir(path.parent)


# -- one writer per output: a lock -----------------------------------------------------------


def _lock_file(target: Path, folder: bool) -> Path:
    return target / ".lock" if folder else target.parent / f".{target.name}.lock"


@contextmanager
def output_lock(
    target: str | Path,
    what: str = "--out",
    *,
    folder: bool = True,
    label: str = "riskloco",
    hint: str = "give another --out",
) -> Iterator[Path]:
    """Hold the one writer's lock of the output ``target`` (a folder: ``target/.lock``; a file:
    ``.<name>.lock`` beside it) for the block; the lock goes with the process (a killed holder
    frees it). A second holder gets :class:`OutputLocked` (a ValueError, exit status 2) naming
    ``target``, the holder's pid and ``label``, before it writes anything; a second holder in
    the same process too (two writers of one output are refused wherever they run). Creates
    ``target`` (a folder) or its parent (a file), and removes what it created when the block
    wrote nothing into it; the lock file is removed on release. ``label`` says who holds it
    ("training", "riskloco evaluate")."""
    target = Path(target)
    made = _missing_folders(target if folder else target.parent)
    if folder:
        target.mkdir(parents=True, exist_ok=True)
    else:
        _make_parent(target)
    lock = _lock_file(target, folder)
    try:
        fd = _acquire(lock, target, what, hint)
    except BaseException:
        _remove_empty(made)
        raise
    os.ftruncate(fd, 0)
    os.pwrite(fd, f"{os.getpid()} {label}".encode(), 0)
    try:
        yield target
    finally:
        try:
            if os.fstat(fd).st_ino == os.stat(lock).st_ino:
                os.unlink(lock)
        except OSError:
            pass
        os.close(fd)  # closing the descriptor releases the flock
        _remove_empty(made)  # a command that wrote nothing leaves no folder behind


def _missing_folders(folder: Path) -> list[Path]:
    """The folders that do not exist yet on the way to ``folder``, deepest first."""
    out = []
    p = folder.absolute()
    while not p.exists() and p != p.parent:
        out.append(p)
        p = p.parent
    return out


def _remove_empty(folders: list[Path]) -> None:
    for f in folders:  # deepest first; stops at the first one something was written into
        try:
            f.rmdir()
        except OSError:
            return


def _acquire(lock: Path, target: Path, what: str, hint: str) -> int:
    """An exclusive flock on ``lock`` (its file created when missing); OutputLocked naming
    the holder when another process has it."""
    while True:
        fd = os.open(lock, os.O_RDWR | os.O_CREAT, file_mode())
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            text = os.pread(fd, 200, 0).decode(errors="replace").strip()
            os.close(fd)
            pid, _, who = text.partition(" ")
            raise OutputLocked(
                f"{what} {target} is in use by another {who or 'riskloco process'} "
                f"(pid {pid or '?'}); wait for it to finish or {hint}"
            ) from None
        try:  # the file may have been removed by its last holder between open and flock
            same = os.fstat(fd).st_ino == os.stat(lock).st_ino
        except FileNotFoundError:
            same = False
        if same:
            return fd
        os.close(fd)


# -- checks made before any work starts ------------------------------------------------------


def check_input_file(path: str | Path, what: str = "file", suffixes: tuple[str, ...] = ()) -> Path:
    """``path`` must be an existing, readable, non-empty regular file (with one of
    ``suffixes`` when given). Raises :class:`PathError` naming ``what`` and the path, with one
    message per problem (:func:`riskloco.paths.input_file_problem`)."""
    bad = input_file_problem(path, suffixes)
    if bad is not None:
        raise PathError(problem_text(what, path, bad))
    return Path(path)


def check_input_dir(path: str | Path, what: str = "folder") -> Path:
    """``path`` must be an existing, readable folder; :class:`PathError` naming it otherwise."""
    bad = input_dir_problem(path)
    if bad is not None:
        raise PathError(problem_text(what, path, bad))
    return Path(path)


def _first_existing(p: Path) -> Path:
    q = p
    while not q.exists() and q != q.parent:
        q = q.parent
    return q


def check_output_dir(path: str | Path, what: str = "--out") -> Path:
    """``path`` must be a folder that exists or can be created and written: not a regular
    file, a device or a dangling link, not under a file, in a place where files can be made.
    Creates nothing (a probe file is made and removed)."""
    bad = output_dir_problem(path)
    if bad is not None:
        raise PathError(problem_text(what, path, bad))
    return Path(path)


def check_output_file(
    path: str | Path, what: str = "--out", suffixes: tuple[str, ...] = ()
) -> Path:
    """``path`` must be a file that can be (over)written: a new name or an existing regular
    file (never a folder, a FIFO, a device), its folder creatable and writable, with one of
    ``suffixes`` when given. Creates nothing."""
    bad = output_file_problem(path, suffixes)
    if bad is not None:
        raise PathError(problem_text(what, path, bad))
    return Path(path)


def check_not_input(out: str | Path, inputs: Iterable[str | Path], what: str = "--out") -> None:
    """Refuse an output path that is one of the ``inputs`` (the same file, through a link or
    another spelling too): writing it would destroy the input. Raises :class:`PathError`."""
    o = Path(out)
    for i in inputs:
        p = Path(i)
        try:
            same = o.exists() and p.exists() and os.path.samefile(o, p)
        except OSError:
            same = False
        if same or os.path.realpath(o) == os.path.realpath(p):
            raise PathError(
                f"{what} {o} is the input file {p}: writing it would overwrite the input; "
                f"give another {what}"
            )


# -- data files read like checkpoints ----------------------------------------------------------


def _read_text(path: Path, label: str) -> str:
    """The text of a CSV file (gunzipped for ``.gz``): :class:`PathError` naming the file when
    it is corrupt, truncated or not text."""
    import zlib

    raw = path.read_bytes()
    if path.suffix.lower() == ".gz":
        try:
            raw = gzip.decompress(raw)
        except (OSError, EOFError, zlib.error) as e:
            what = "truncated" if isinstance(e, EOFError) else "corrupt"
            raise PathError(
                f"{label} {path}: is a {what} gzip file ({str(e) or type(e).__name__}); "
                "nothing was read from it"
            ) from None
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as e:
        raise PathError(
            f"{label} {path}: is not a text CSV (byte {e.start} is not UTF-8); nothing was "
            "read from it"
        ) from None


def read_table(
    path: str | Path,
    label: str = "CSV",
    *,
    columns: Iterable[str] = (),
    numeric: dict[str, Any] | None = None,
    text: Iterable[str] = (),
) -> Any:
    """A CSV (``.csv`` or ``.csv.gz``) as a pandas DataFrame, checked like a checkpoint.

    Args:
        path: the file; label: what it is in messages (a flag, ``CSV``).
        columns: columns that must be present.
        numeric: column -> :class:`riskloco.domains.Domain` (e.g. ``Real(-1e9, 1e9)``): every
            cell must be a number inside it (an empty cell, ``abc``, ``inf``, ``1e308`` for a
            return are refused).
        text: columns read as strings.

    Raises:
        PathError (a ValueError) naming the file: corrupt or truncated gzip, not text, not a
        parsable CSV, no rows, a missing column; for a bad cell the file, the row (1-based,
        the header is line 1, so row r is line r + 1) and the column, the value and what the
        column allows.
    """
    import io as _stdio

    import pandas as pd

    p = Path(path)
    check_input_file(p, label, suffixes=(".csv", ".csv.gz"))
    body = _read_text(p, label)
    try:
        df = pd.read_csv(_stdio.StringIO(body), dtype=str, keep_default_na=False)
    except pd.errors.EmptyDataError:
        raise PathError(f"{label} {p}: has no header and no rows") from None
    except (ValueError, pd.errors.ParserError) as e:
        first = str(e).strip().splitlines()[-1][:200] if str(e).strip() else type(e).__name__
        raise PathError(f"{label} {p}: is not a readable CSV ({first})") from None
    need = (
        list(columns)
        + [c for c in (numeric or {}) if c not in columns]
        + [c for c in text if c not in columns]
    )
    missing = [c for c in need if c not in df.columns]
    if missing:
        raise PathError(
            f"{label} {p}: needs the column(s) {', '.join(map(repr, need))}; missing "
            f"{', '.join(map(repr, missing))} (found {', '.join(map(repr, df.columns))})"
        )
    if df.empty:
        raise PathError(f"{label} {p}: has a header but no rows")
    for col, dom in (numeric or {}).items():
        df[col] = _numeric_column(df[col], dom, p, label, col)
    for col in text:
        df[col] = df[col].astype(str)
    return df


def _numeric_column(cells: Any, dom: Any, path: Path, label: str, col: str) -> Any:
    """``cells`` (strings) as floats, each inside ``dom``; PathError naming the first bad
    cell's row and column."""
    import numpy as np
    import pandas as pd

    values = pd.to_numeric(cells.str.strip(), errors="coerce").astype(float)
    arr = values.to_numpy()
    ok = np.isfinite(arr)
    lo, hi = getattr(dom, "lo", -np.inf), getattr(dom, "hi", np.inf)
    with np.errstate(invalid="ignore"):
        ok &= (arr >= lo) & (arr <= hi)
    if not ok.all():
        i = int(np.flatnonzero(~ok)[0])
        cell = cells.iloc[i]
        why = (
            "is not a number"
            if not np.isfinite(arr[i]) and _not_number(cell)
            else (
                f"is outside the column's range ({dom.describe()})"
                if np.isfinite(arr[i])
                else f"is not finite (the column allows {dom.describe()})"
            )
        )
        raise PathError(
            f"{label} {path}: row {i + 1} (line {i + 2}), column {col!r}: {cell!r} {why}; "
            f"{int((~ok).sum())} bad cell(s) in the column"
        )
    return values


def _not_number(cell: str) -> bool:
    try:
        float(cell)
    except ValueError:
        return True
    return False
