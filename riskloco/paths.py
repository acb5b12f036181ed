"""Path domains: what a file or folder flag (or config field) may name, declared on the field
like a number's domain and checked before any work.

A field says its kind in its type, as numbers do (:mod:`riskloco.domains`)::

    out: Annotated[str, OutputDir()] = "results/eval"
    checkpoints: Annotated[list[str], Each(Checkpoint())]

Two checks follow from the declaration:

* the **form** (:meth:`PathDomain.ok`, as for every domain): a string, not empty or blank, no
  control characters; checked when a config is built and by ``validate()``;
* the **file system** (:meth:`PathDomain.problem`): checked where the value enters, by the
  command line (:func:`riskloco.domains.check_params` after every value's domain, and
  :func:`riskloco.domains.check_tree_paths` for ``train``'s config) before any env is built
  or any file is written. A library call that builds a config with a path that does not exist
  yet is not refused (the path may be made later); the command line is.

The kinds:

==================  ==========================================================================
:class:`InputFile`  an existing, readable, non-empty regular file (optional suffixes)
:class:`Checkpoint` an :class:`InputFile` that holds a checkpoint (its content is checked by
                    :func:`riskloco.rl.checkpoint.load_checkpoint`)
:class:`CsvFile`    an :class:`InputFile` ending in ``.csv`` or ``.csv.gz``
:class:`InputDir`   an existing, readable folder
:class:`OutputFile` a file that can be written: a new name, or an existing *regular* file;
                    never a folder, a FIFO, a device or a socket; its folder creatable
:class:`OutputDir`  a folder that exists (and is writable) or can be made
==================  ==========================================================================

Every problem has one message, which names the flag and the path (:func:`problem_text`):
``--out /dev/null: is a character device; an output replaces only a regular file``. The
messages are raised as :class:`PathError` (a ``ValueError``: exit status 2, the
user can name another path).
"""

from __future__ import annotations

import dataclasses
import errno
import os
import stat
import tempfile
from pathlib import Path

from riskloco.domains import Text

__all__ = [
    "PathError",
    "PathDomain",
    "InputFile",
    "Checkpoint",
    "CsvFile",
    "InputDir",
    "OutputFile",
    "OutputDir",
    "kind_of",
    "input_file_problem",
    "input_dir_problem",
    "output_file_problem",
    "output_dir_problem",
    "problem_text",
]


class PathError(ValueError):
    """A path given by the user cannot be used (missing, a folder, under a regular file, not
    writable, ...). The message names the path and what is allowed. (Also
    :class:`riskloco.io.PathError`.)"""


def kind_of(mode: int) -> str:
    """What a file of ``st_mode`` is, in words ("a folder", "a FIFO (named pipe)", ...)."""
    if stat.S_ISREG(mode):
        return "a regular file"
    if stat.S_ISDIR(mode):
        return "a folder"
    if stat.S_ISFIFO(mode):
        return "a FIFO (named pipe)"
    if stat.S_ISCHR(mode):
        return "a character device"
    if stat.S_ISBLK(mode):
        return "a block device"
    if stat.S_ISSOCK(mode):
        return "a socket"
    return "not a regular file"  # pragma: no cover - no other kinds on POSIX


def problem_text(label: str, path: str | Path, problem: str) -> str:
    """The one message shape: ``"{label} {path}: {problem}"``."""
    return f"{label} {path}: {problem}"


def _lstat(p: Path) -> os.stat_result | None:
    try:
        return os.lstat(p)
    except (FileNotFoundError, NotADirectoryError):
        return None


def _missing(p: Path) -> str:
    """Why ``p`` (which does not exist) is missing: a dangling link, a regular file above it,
    or simply not there."""
    st = _lstat(p)
    if st is not None and stat.S_ISLNK(st.st_mode):
        return f"is a dangling symbolic link (to {os.readlink(p)}, which does not exist)"
    above = _blocking_ancestor(p)
    if above is not None:
        return above
    return "not found"


def _blocking_ancestor(p: Path) -> str | None:
    """A folder above ``p`` that is not a folder (a regular file, a device, a dangling link):
    the text saying so, or None."""
    q = p.absolute().parent
    chain = []
    while q != q.parent:
        chain.append(q)
        q = q.parent
    for a in reversed(chain):  # from the root down
        st = _lstat(a)
        if st is None:
            return None
        if stat.S_ISLNK(st.st_mode):
            try:
                st = os.stat(a)
            except OSError:
                return f"{a} is a dangling symbolic link, so nothing can be under it"
        if not stat.S_ISDIR(st.st_mode):
            return f"{a} is {kind_of(st.st_mode)}, so nothing can be under it"
    return None


def _stat_or_problem(p: Path) -> tuple[os.stat_result | None, str | None]:
    try:
        return os.stat(p), None
    except (FileNotFoundError, NotADirectoryError):
        return None, _missing(p)
    except PermissionError:
        return None, "cannot be reached (permission denied on a folder above it)"
    except OSError as e:
        if e.errno == errno.ELOOP:
            return None, "is a loop of symbolic links"
        return None, (e.strerror or str(e)).lower()


def _suffix_ok(p: Path, suffixes: tuple[str, ...]) -> bool:
    """No ``suffixes`` given, or ``p`` ends in one of them (one suffix, or two: ".csv.gz")."""
    if not suffixes:
        return True
    return p.suffix.lower() in suffixes or "".join(p.suffixes[-2:]).lower() in suffixes


def input_file_problem(path: str | Path, suffixes: tuple[str, ...] = ()) -> str | None:
    """Why ``path`` cannot be read as an input file (None: it can): missing, a dangling link,
    under a file, a folder, a FIFO or device, unreadable, empty, or the wrong suffix."""
    p = Path(path)
    st, bad = _stat_or_problem(p)
    if bad is not None:
        return bad
    assert st is not None
    if stat.S_ISDIR(st.st_mode):
        hint = f" (expected a {'/'.join(suffixes)} file)" if suffixes else ""
        return f"is a folder, not a file{hint}"
    if not stat.S_ISREG(st.st_mode):
        return f"is {kind_of(st.st_mode)}, not a regular file"
    if not os.access(p, os.R_OK):
        return "is not readable (permission denied)"
    if st.st_size == 0:
        return "is empty (0 bytes)"
    if not _suffix_ok(p, suffixes):
        return f"must be a {' or '.join(suffixes)} file"
    return None


def input_dir_problem(path: str | Path) -> str | None:
    """Why ``path`` cannot be read as a folder (None: it can)."""
    p = Path(path)
    st, bad = _stat_or_problem(p)
    if bad is not None:
        return bad
    assert st is not None
    if not stat.S_ISDIR(st.st_mode):
        return f"is {kind_of(st.st_mode)}, not a folder"
    if not os.access(p, os.R_OK | os.X_OK):
        return "is not readable (permission denied)"
    return None


def _create_problem(folder: Path) -> str | None:
    """Whether a file can be created in the existing folder ``folder``: a real probe (an
    empty hidden file made and removed), which also sees an immutable folder, a read-only
    file system and virtual ones such as /proc and /sys, where permissions say yes."""
    if not os.access(folder, os.W_OK | os.X_OK):
        return f"{folder} is not writable (permission denied)"
    try:
        fd, tmp = tempfile.mkstemp(dir=folder, prefix=".riskloco-probe-")
    except OSError as e:
        if e.errno == errno.EROFS:
            return f"{folder} is on a read-only file system"
        if e.errno in (errno.EPERM, errno.EACCES):
            return f"{folder} is not writable (permission denied)"
        if e.errno in (errno.ENOENT, errno.EINVAL, errno.EOPNOTSUPP):
            return f"{folder} cannot hold new files (a virtual file system such as /proc or /sys)"
        return f"{folder}: no file can be made there ({(e.strerror or str(e)).lower()})"
    os.close(fd)
    try:
        os.unlink(tmp)
    except OSError:
        pass
    return None


def _first_existing(p: Path) -> Path:
    q = p.absolute()
    while _lstat(q) is None and q != q.parent:
        q = q.parent
    return q


def output_dir_problem(path: str | Path) -> str | None:
    """Why ``path`` cannot be an output folder (None: it can): a regular file or another
    non-folder, a dangling link, under a file, not writable, or where no file can be made."""
    p = Path(path)
    st = _lstat(p)
    if st is not None:
        if stat.S_ISLNK(st.st_mode):
            try:
                st = os.stat(p)
            except OSError:
                return f"is a dangling symbolic link (to {os.readlink(p)}); give a folder"
        if stat.S_ISREG(st.st_mode):
            return "is a regular file; give a folder"
        if not stat.S_ISDIR(st.st_mode):
            return f"is {kind_of(st.st_mode)}; give a folder"
        return _create_problem(p)
    above = _blocking_ancestor(p)
    if above is not None:
        return above
    base = _first_existing(p)
    if not base.is_dir():  # pragma: no cover - _blocking_ancestor saw it
        return f"{base} is not a folder"
    return _create_problem(base)


def output_file_problem(path: str | Path, suffixes: tuple[str, ...] = ()) -> str | None:
    """Why ``path`` cannot be an output file (None: it can). An existing path must be a
    regular file (or a link to one): a folder, a FIFO, a device or a socket is never
    replaced. Its folder must exist or be makeable, and be writable."""
    p = Path(path)
    st = _lstat(p)
    if st is not None:
        if stat.S_ISLNK(st.st_mode):
            try:
                st = os.stat(p)
            except OSError:
                return f"is a dangling symbolic link (to {os.readlink(p)}); give a new file name"
        if stat.S_ISDIR(st.st_mode):
            return "is a folder; give a file name"
        if not stat.S_ISREG(st.st_mode):
            return (
                f"is {kind_of(st.st_mode)}; an output replaces only a regular file, give a "
                "new file name"
            )
        if not os.access(p, os.W_OK):
            return "is not writable (permission denied)"
    if not _suffix_ok(p, suffixes):
        return f"must end in {' or '.join(suffixes)}"
    folder = p.parent if str(p.parent) else Path(".")
    try:
        fst = os.stat(folder)
    except OSError:
        fst = None
    if fst is not None and not stat.S_ISDIR(fst.st_mode):
        return f"{folder} is {kind_of(fst.st_mode)}, so nothing can be under it"
    return output_dir_problem(folder)


@dataclasses.dataclass(frozen=True, repr=False)
class PathDomain(Text):
    """A path of some kind: its form is a :class:`riskloco.domains.Text` (not empty, no control
    characters); :meth:`problem` says what is wrong with it on the file system."""

    #: what it is, for the message of a positional argument ("checkpoint", "CSV")
    what: str = "path"

    def describe(self) -> str:
        return f"a path to {self.noun()} (not empty or blank, no control characters)"

    def noun(self) -> str:  # pragma: no cover - each kind says
        return "a file"

    def problem(self, path: str) -> str | None:  # pragma: no cover - each kind says
        raise NotImplementedError

    def check_path(self, label: str, value: str) -> None:
        """Raise :class:`PathError` naming ``label`` and ``value`` when the file
        system refuses it."""
        bad = self.problem(value)
        if bad is not None:
            raise PathError(problem_text(label, value, bad))


@dataclasses.dataclass(frozen=True, repr=False)
class InputFile(PathDomain):
    """An existing, readable, non-empty regular file, ending in one of ``suffixes`` if given."""

    suffixes: tuple[str, ...] = ()
    what: str = "file"

    def noun(self) -> str:
        ends = f" ({' or '.join(self.suffixes)})" if self.suffixes else ""
        return f"a readable file{ends}"

    def problem(self, path: str) -> str | None:
        return input_file_problem(path, self.suffixes)


@dataclasses.dataclass(frozen=True, repr=False)
class Checkpoint(InputFile):
    """A checkpoint file (its content: :func:`riskloco.rl.checkpoint.load_checkpoint`); an
    alpha-conditioned one may carry its risk levels, ``CKPT@0.25`` or ``CKPT@0.05,0.25,1``
    (the file is checked here, the levels by the loader)."""

    what: str = "checkpoint"

    def noun(self) -> str:
        ends = f" ({' or '.join(self.suffixes)})" if self.suffixes else ""
        return f"a {self.what} file{ends}"

    def problem(self, path: str) -> str | None:
        return input_file_problem(checkpoint_file(path), self.suffixes)


def checkpoint_file(spec: str) -> str:
    """The file of a checkpoint spec: ``CKPT@ALPHA[,ALPHA...]`` -> ``CKPT`` when the spec
    itself is not an existing path and the text after the last '@' is a list of numbers;
    any other spec unchanged."""
    text = str(spec)
    head, sep, tail = text.rpartition("@")
    if not sep or os.path.lexists(text):
        return text
    try:
        [float(a) for a in tail.split(",")]
    except ValueError:
        return text
    return head


@dataclasses.dataclass(frozen=True, repr=False)
class CsvFile(InputFile):
    """A CSV file, plain or gzipped (its content: :func:`riskloco.io.read_table`)."""

    suffixes: tuple[str, ...] = (".csv", ".csv.gz")
    what: str = "CSV"


@dataclasses.dataclass(frozen=True, repr=False)
class InputDir(PathDomain):
    """An existing, readable folder."""

    what: str = "folder"

    def noun(self) -> str:
        return "a readable folder"

    def problem(self, path: str) -> str | None:
        return input_dir_problem(path)


@dataclasses.dataclass(frozen=True, repr=False)
class OutputFile(PathDomain):
    """A file to write: a new name or an existing regular file, ending in ``suffixes``."""

    suffixes: tuple[str, ...] = ()
    what: str = "output file"

    def noun(self) -> str:
        ends = f" ending in {' or '.join(self.suffixes)}" if self.suffixes else ""
        return f"an output file{ends}"

    def problem(self, path: str) -> str | None:
        return output_file_problem(path, self.suffixes)


@dataclasses.dataclass(frozen=True, repr=False)
class OutputDir(PathDomain):
    """A folder to write into: existing and writable, or makeable."""

    what: str = "output folder"

    def noun(self) -> str:
        return "an output folder"

    def problem(self, path: str) -> str | None:
        return output_dir_problem(path)
