"""The installed versions against the lock, and the versions every record carries.

``python -m riskloco.doctor [--lock requirements.lock]`` (``make doctor``, printed first by
``make test``) lists the packages whose installed version differs from the lock, the versions
that shape results (MuJoCo, torch, numpy), the machine, and whether the robot extra (Cyclone
DDS and Unitree's SDK) imports. It exits 1 when a locked package is missing or differs, 0
otherwise. :func:`versions` is the dict that run records, benchmarks and shipped policies
store beside their figures.
"""

from __future__ import annotations

import argparse
import os
import platform
import re
import sys
from importlib import metadata
from pathlib import Path

# the packages whose versions change what a run computes or how fast
KEY_PACKAGES = ("mujoco", "torch", "numpy", "onnxruntime", "gymnasium")


def _installed(name: str) -> str | None:
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return None


def versions() -> dict[str, str | int | None]:
    """What made a result: Python, riskloco, the key packages, the machine.

    Returns a flat, JSON-ready dict, e.g. ``{"python": "3.11.7", "riskloco": "0.1.0",
    "mujoco": "4.1.0", "torch": "2.13.0+cpu", ..., "machine": "x86_64", "cpus": 2}``.
    """
    out: dict[str, str | int | None] = {
        "python": platform.python_version(),
        "riskloco": _installed("riskloco"),
    }
    for name in KEY_PACKAGES:
        out[name] = _installed(name)
    out["machine"] = platform.machine()
    out["cpus"] = os.cpu_count()
    return out


def versions_line() -> str:
    """One line for a benchmark's header: ``mujoco 4.1.0, torch 2.13.0+cpu, 2 cpus (x86_64)``."""
    v = versions()
    return f"mujoco {v['mujoco']}, torch {v['torch']}, {v['cpus']} cpus ({v['machine']})"


_PIN = re.compile(r"^([A-Za-z0-9_.\-]+)==([^\s;#]+)")


def read_lock(path: str | Path) -> dict[str, str]:
    """``name -> version`` of every ``name==version`` line of a lock file (names normalised)."""
    pins: dict[str, str] = {}
    for line in Path(path).read_text().splitlines():
        m = _PIN.match(line.strip())
        if m:
            pins[_norm(m.group(1))] = m.group(2)
    return pins


def _norm(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def _same(installed: str, locked: str) -> bool:
    # the local CPU wheel carries a +cpu label the lock drops (== ignores local labels too)
    return installed == locked or installed.split("+", 1)[0] == locked


def compare(pins: dict[str, str]) -> tuple[list[str], list[tuple[str, str, str]]]:
    """(locked packages not installed, [(name, installed, locked)] that differ)."""
    installed = {_norm(d.metadata["Name"]): d.version for d in metadata.distributions()}
    missing: list[str] = []
    differ: list[tuple[str, str, str]] = []
    for name, want in sorted(pins.items()):
        got = installed.get(name)
        if got is None:
            missing.append(name)
        elif not _same(got, want):
            differ.append((name, got, want))
    return missing, differ


def robot_extra_state() -> str:
    """``installed``, or why the robot extra does not import."""
    try:
        import cyclonedds.domain  # noqa: F401
        import unitree_sdk2py.idl.unitree_go.msg.dds_  # noqa: F401
    except Exception as e:  # any import failure of a compiled binding is the answer here
        return f"NOT INSTALLED ({type(e).__name__}: {e}); run `make robot-deps`"
    return f"installed (cyclonedds {_installed('cyclonedds')}, unitree-sdk2py {_installed('unitree-sdk2py-dimos')})"


def warp_extra_state() -> str:
    """The warp extra's pair (mujoco-warp, warp-lang) and whether mujoco-warp's release line
    matches the installed MuJoCo (mujoco-warp's releases track MuJoCo's: 4.1.x with 4.1.x)."""
    mjw, wpl, mj = _installed("mujoco-warp"), _installed("warp-lang"), _installed("mujoco")
    if mjw is None or wpl is None:
        return "not installed (--env.sim.backend warp needs it: pip install 'riskloco[warp]')"
    line = ".".join(mjw.split(".")[:2])
    ok = mj is not None and ".".join(mj.split(".")[:2]) == line
    head = f"mujoco-warp {mjw}, warp-lang {wpl}"
    if ok:
        return f"{head} (release line {line}, matches mujoco {mj})"
    return f"{head}: DOES NOT MATCH mujoco {mj} (install the mujoco-warp release of that version)"


# the robot extra's packages, installed only by `make robot-deps`, and the warp extra's
# (`make test-warp`): their absence is reported by their own lines, not listed as missing
OPTIONAL = {
    "cyclonedds",
    "unitree-sdk2py-dimos",
    "rich-click",
    "mujoco-warp",
    "warp-lang",
    "etils",
    "zipp",
}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="riskloco-doctor", description=__doc__.split("\n\n")[0])
    ap.add_argument("--lock", default="requirements.lock", help="the lock file to compare with")
    a = ap.parse_args(argv)
    v = versions()
    print(f"riskloco doctor: python {v['python']} on {v['machine']}, {v['cpus']} cpus")
    print("  " + ", ".join(f"{k} {v[k]}" for k in ("riskloco", *KEY_PACKAGES)))
    lock = Path(a.lock)
    status = 0
    if not lock.is_file():
        print(f"  lock: {lock} not found (an installed copy has no lock; nothing to compare)")
    else:
        pins = read_lock(lock)
        missing, differ = compare(pins)
        missing_required = [m for m in missing if m not in OPTIONAL]
        held = len(pins) - len(missing) - len(differ)
        print(f"  lock: {held} of {len(pins)} pins of {lock} installed as locked")
        for name, got, want in differ:
            print(f"  DIFFERS: {name} {got} installed, {want} locked")
        if missing_required:
            print(f"  not installed: {', '.join(missing_required)}")
        if differ:
            status = 1
    print(f"  robot extra: {robot_extra_state()}")
    print(f"  warp extra: {warp_extra_state()}")
    return status


if __name__ == "__main__":
    sys.exit(main())
