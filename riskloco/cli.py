"""The ``riskloco`` command: a thin layer that parses flags (tyro) and calls library functions.

``riskloco COMMAND [FLAGS]``; ``riskloco COMMAND --help`` lists every flag with its help line.
Commands are registered in :data:`COMMANDS` as ``"module:function"`` so only the module of
the command that runs is imported (and a command whose optional dependencies are missing
does not break the others). A function's typed signature is its flags; a function marked
``takes_argv = True`` parses its own argument list (``train``, for ``--resume``; the command
groups ``study`` and ``bench``).

Every flag with a domain (:mod:`riskloco.domains`: a config field's or a command
parameter's ``Annotated[..., Real(0, 1)]``) is checked after parsing and before the command
runs; while tyro parses, the configs' construction checks wait (:func:`riskloco.domains.deferred`)
so that a bad value is reported as one line naming the flag.

Exit status, one meaning everywhere (docs/CLI-ERRORS.md, checked by its test table):

* 0 done;
* 2 input the user can fix: a flag, a file or folder given (missing, a folder, a device, not
  writable, under a file: checked before any work), a checkpoint or data file's content, an
  output another process holds; one message naming the value and what is allowed, no
  traceback;
* 1 a failure of the environment while working: a full disk, a file-size limit, a permission
  or a file that changed under the command, a closed pipe, a lost Ray node or trials that
  failed after their retries, or any other unexpected error (one line naming the path and the
  cause);
* 128 + the signal's number when a signal stopped it, after saving where the command can: 130
  Ctrl-C (SIGINT), 143 SIGTERM (129 SIGHUP, 131 SIGQUIT, 148 SIGTSTP for `deploy`).

``RISKLOCO_DEBUG=1`` prints the traceback too; the exit status stays the same.
"""

from __future__ import annotations

import difflib
import importlib
import os
import sys
import traceback
from collections.abc import Callable, Sequence
from typing import Any

import tyro

from riskloco.domains import command, deferred

__all__ = ["COMMANDS", "main", "resolve", "interrupted_status"]

#: command name -> "module:function" (add a command with one line here)
COMMANDS: dict[str, str] = {
    "train": "riskloco.commands:train",
    "evaluate": "riskloco.commands:evaluate",
    "select": "riskloco.commands:select",
    "study": "riskloco.commands:study",
    "sweep": "riskloco.commands:sweep",
    "reproduce": "riskloco.commands:reproduce",
    "demo": "riskloco.commands:demo",
    "export": "riskloco.commands:export",
    "play": "riskloco.commands:play",
    "replay": "riskloco.commands:replay",
    "scenarios": "riskloco.commands:scenarios",
    "tasks": "riskloco.commands:tasks",
    "bench": "riskloco.commands:bench",
    "deploy": "riskloco.deploy.cli:deploy",
    "sim-bridge": "riskloco.deploy.cli:sim_bridge",
}


def resolve(name: str) -> Callable[..., Any]:
    """The function registered as command ``name``."""
    mod, fn = COMMANDS[name].split(":")
    return getattr(importlib.import_module(mod), fn)


def _summary(fn: Callable[..., Any]) -> str:
    doc = (fn.__doc__ or "").strip().split("\n\n")[0]
    return " ".join(doc.split())


def _usage() -> str:
    lines = [
        "usage: riskloco COMMAND [FLAGS]   (riskloco COMMAND --help for its flags)",
        "",
        "Risk-aware RL for the Unitree Go2 on MuJoCo: CVaR-constrained PPO, perturbation",
        "studies and bandit-based online policy selection.",
        "",
        "commands:",
    ]
    for name in COMMANDS:
        try:
            text = _summary(resolve(name))
        except ImportError as e:  # an optional dependency of that command is missing
            text = f"(unavailable here: {e})"
        lines.append(f"  {name:<10s} {text}")
    return "\n".join(lines)


def _error(cmd: str, msg: str) -> None:
    text = " ".join(str(msg).split())  # one line, whatever the message
    print(f"riskloco {cmd}: error: {text}".rstrip(), file=sys.stderr)


def os_error_text(e: OSError) -> str:
    """One line for an OS error: the path(s) it names and the cause ("/x: permission
    denied"); a :class:`riskloco.io.WriteError` says it all itself."""
    from riskloco.io import WriteError

    if isinstance(e, WriteError):
        return str(e)
    cause = (e.strerror or str(e) or type(e).__name__).strip()
    cause = cause[:1].lower() + cause[1:]
    if isinstance(e, BrokenPipeError) and e.filename is None:
        return f"{cause}: the reader of the output closed it (e.g. `| head`)"
    paths = [str(p) for p in (e.filename, e.filename2) if p is not None]
    return f"{' -> '.join(paths)}: {cause}" if paths else cause


def interrupted_status(e: BaseException) -> int:
    """The exit status of a command a signal stopped: 128 + the signal's number (130 for
    Ctrl-C / SIGINT, 143 for SIGTERM), as a shell reports a process the signal killed; 130
    when the interruption does not say which signal (a KeyboardInterrupt)."""
    signum = getattr(e, "signum", None)
    return 128 + int(signum) if isinstance(signum, int) and signum > 0 else 130


def _quiet_stdout() -> None:
    """Point stdout at /dev/null (its reader is gone: flushing it again at exit would fail
    once more)."""
    try:
        fd = os.open(os.devnull, os.O_WRONLY)
        os.dup2(fd, sys.stdout.fileno())
        os.close(fd)
    except (OSError, ValueError, AttributeError):
        pass


def main(argv: Sequence[str] | None = None) -> int:
    """Run one command; returns the exit status (see the module docstring)."""
    args = list(sys.argv[1:] if argv is None else argv)
    if not args or args[0] in ("-h", "--help", "help"):
        print(_usage())
        return 0 if args else 2
    name, rest = args[0], args[1:]
    if name not in COMMANDS:
        close = difflib.get_close_matches(name, list(COMMANDS), n=2)
        hint = f" (did you mean {' or '.join(close)}?)" if close else ""
        _error(name, f"unknown command {name!r}{hint}; commands: {', '.join(COMMANDS)}")
        return 2
    debug = bool(os.environ.get("RISKLOCO_DEBUG"))

    def fail(code: int, msg: str) -> int:
        if debug:
            traceback.print_exc()
        _error(name, msg)
        return code

    hint = "" if debug else " (RISKLOCO_DEBUG=1 shows the traceback)"
    try:
        fn = resolve(name)
        if getattr(fn, "takes_argv", False):  # parses its own arguments (defers the checks)
            fn(rest, f"riskloco {name}")
        else:
            with deferred():
                tyro.cli(command(fn), args=rest, prog=f"riskloco {name}")
        sys.stdout.flush()  # a closed pipe shows here, not as a traceback at exit
    except SystemExit as e:  # tyro: --help (0) or a flag it could not parse (2)
        return e.code if isinstance(e.code, int) else (0 if e.code is None else 2)
    except KeyboardInterrupt as e:
        if debug:
            traceback.print_exc()
        print(f"riskloco {name}: interrupted{': ' + str(e) if str(e) else ''}", file=sys.stderr)
        return interrupted_status(e)
    except ValueError as e:  # bad input: a flag, a file, a checkpoint, a held output
        return fail(2, str(e))
    except OSError as e:  # the disk, the file-size limit, a permission, a closed pipe
        if isinstance(e, BrokenPipeError):
            _quiet_stdout()
        return fail(1, os_error_text(e))
    except (RuntimeError, ImportError) as e:
        return fail(1, f"{e}{hint}")
    except Exception as e:  # noqa: BLE001 - the unexpected still gets one clean line
        return fail(1, f"unexpected {type(e).__name__}: {e}{hint}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
