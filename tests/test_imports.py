"""The import graph of the package: no cycles (imports inside functions count: they only hide
a cycle), no import running up the floors of :data:`LAYERS`, no module importing another
module's private names, and every module importable on its own in a fresh interpreter (so no
module works only because another was imported first).
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PKG = ROOT / "riskloco"


def _modules() -> dict[str, Path]:
    out = {}
    for f in sorted(PKG.rglob("*.py")):
        parts = list(f.relative_to(ROOT).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = f
    return out


MODULES = _modules()


def _resolve(name: str) -> str | None:
    while name and name not in MODULES:
        name = name.rpartition(".")[0]
    return name or None


def _type_checking_nodes(tree: ast.AST) -> set[int]:
    skip: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            skip.update(id(n) for n in ast.walk(node))
    return skip


def _imports(mod: str, path: Path) -> list[tuple[str, str | None, int]]:
    """(target module, imported name or None, line) for every riskloco import in ``mod``."""
    tree = ast.parse(path.read_text(), filename=str(path))
    skip = _type_checking_nodes(tree)
    out = []
    for node in ast.walk(tree):
        if id(node) in skip:
            continue
        if isinstance(node, ast.Import):
            for a in node.names:
                if a.name.split(".")[0] == "riskloco" and (t := _resolve(a.name)):
                    out.append((t, None, node.lineno))
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = mod.split(".") if path.name == "__init__.py" else mod.split(".")[:-1]
                parts = parts[: len(parts) - (node.level - 1)]
                base = ".".join(parts + ([base] if base else []))
            if base.split(".")[0] != "riskloco":
                continue
            for a in node.names:
                full = f"{base}.{a.name}"
                if full in MODULES:
                    out.append((full, None, node.lineno))
                elif t := _resolve(base):
                    out.append((t, a.name, node.lineno))
    return out


def _graph() -> dict[str, set[str]]:
    g = {m: set() for m in MODULES}
    for m, p in MODULES.items():
        for t, _, _ in _imports(m, p):
            if t != m:
                g[m].add(t)
    return g


def _cycles(g: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []
    counter = 0
    for start in g:
        if start in index:
            continue
        work = [(start, iter(sorted(g[start])))]
        index[start] = low[start] = counter
        counter += 1
        stack.append(start)
        on.add(start)
        while work:
            v, it = work[-1]
            nxt = next(it, None)
            if nxt is not None:
                if nxt not in index:
                    index[nxt] = low[nxt] = counter
                    counter += 1
                    stack.append(nxt)
                    on.add(nxt)
                    work.append((nxt, iter(sorted(g[nxt]))))
                elif nxt in on:
                    low[v] = min(low[v], index[nxt])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[v])
            if low[v] == index[v]:
                comp = []
                while True:
                    w = stack.pop()
                    on.discard(w)
                    comp.append(w)
                    if w == v:
                        break
                if len(comp) > 1:
                    out.append(sorted(comp))
    return out


def test_cycle_finder_finds_a_cycle():
    g = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}, "e": set()}
    assert _cycles(g) == [["a", "b", "c"]]
    assert _cycles({"a": {"b"}, "b": set()}) == []


#: the floors of the package, bottom first: a module may import its own floor and those below
#: it, never one above (imports inside functions count). Each name is a top-level module or
#: subpackage of riskloco; the package's own ``__init__`` (which registers the envs) is the
#: entry point, above every floor.
LAYERS: list[tuple[str, ...]] = [
    (
        "domains",
        "paths",
        "limits",
        "io",
        "doctor",
        "progress",
        "paper",
    ),  # no riskloco imports but these
    ("robots",),  # the Go2's constants and model
    ("sim",),  # batched MuJoCo
    ("envs",),  # the MDP
    ("rl", "policies"),  # algorithms, runner, checkpoints; the shipped policies
    ("bandit", "play"),  # online selection; a video of a policy
    ("sweep",),  # grids of trainings
    ("deploy",),  # the robot
    ("studies",),  # the paper's studies, reports and the pipeline (floors of their own below)
    ("bench",),  # benchmarks
    ("cli", "commands"),  # the command line
]

#: the floors inside ``riskloco.studies``, bottom first, as :data:`LAYERS`: the machinery
#: never imports a study, a study never imports the pipeline. Each name is a module or
#: subpackage of riskloco.studies.
STUDY_LAYERS: list[tuple[str, ...]] = [
    ("core",),  # configs, evaluation, statistics, effects, the walking check, writers
    (
        "training",
        "robustness",
        "hardware",
        "bandit_study",
        "bandit_setup",
        "bandit_report",
        "bandit_select",
        "dose_response",
        "risk",
        "alpha_stats",
        "alpha_report",
        "alpha_study",
        "alpha_training",
        "convergence",
        "registry",
    ),
    ("pipeline",),  # reproduce, the report, the demo
]


def _floor(mod: str) -> int | None:
    parts = mod.split(".")
    if len(parts) == 1:
        return None  # the package itself: the entry point
    for i, names in enumerate(LAYERS):
        if parts[1] in names:
            return i
    raise AssertionError(f"{mod}: riskloco.{parts[1]} is on no floor of LAYERS; add it")


def _study_floor(mod: str) -> int | None:
    parts = mod.split(".")
    if parts[:2] != ["riskloco", "studies"] or len(parts) == 2:
        return None  # outside riskloco.studies, or its (empty) package module
    for i, names in enumerate(STUDY_LAYERS):
        if parts[2] in names:
            return i
    raise AssertionError(f"{mod}: riskloco.studies.{parts[2]} is on no floor of STUDY_LAYERS")


def test_layer_checker_flags_an_upward_import():
    assert _floor("riskloco.sweep") < _floor("riskloco.studies.progress_like")
    assert _floor("riskloco") is None
    core, study = (
        _study_floor("riskloco.studies.core.stats"),
        _study_floor("riskloco.studies.training"),
    )
    assert core < study < _study_floor("riskloco.studies.pipeline.report")
    assert _study_floor("riskloco.rl.runner") is None


def test_no_import_runs_up_the_study_floors():
    bad = []
    for m, p in MODULES.items():
        fm = _study_floor(m)
        if fm is None:
            continue
        for target, _, line in _imports(m, p):
            ft = _study_floor(target)
            if ft is not None and ft > fm:
                bad.append(
                    f"{p.relative_to(ROOT)}:{line} ({STUDY_LAYERS[fm][0]} floor) imports "
                    f"{target} ({STUDY_LAYERS[ft][0]} floor, above it)"
                )
    assert not bad, "imports that run up the floors of riskloco.studies:\n" + "\n".join(bad)


def test_no_import_runs_up_the_floors():
    bad = []
    for m, p in MODULES.items():
        fm = _floor(m)
        for target, _, line in _imports(m, p):
            ft = _floor(target)
            if fm is not None and ft is not None and ft > fm:
                bad.append(
                    f"{p.relative_to(ROOT)}:{line} ({LAYERS[fm][0]} floor) imports {target} "
                    f"({LAYERS[ft][0]} floor, above it)"
                )
    assert not bad, "imports that run up the floors:\n" + "\n".join(bad)


#: cycles known and being removed (delete the entry with the cycle; never add one)
KNOWN_CYCLES: list[set[str]] = []


def test_no_import_cycles():
    cycles = [c for c in _cycles(_graph()) if set(c) not in KNOWN_CYCLES]
    assert not cycles, "import cycles (function-level imports count): " + "; ".join(
        " <-> ".join(c) for c in cycles
    )


def test_no_private_names_cross_modules():
    bad = []
    for m, p in MODULES.items():
        for target, name, line in _imports(m, p):
            if name and name.startswith("_") and not name.startswith("__") and target != m:
                bad.append(f"{p.relative_to(ROOT)}:{line} imports {target}.{name}")
    assert not bad, "\n".join(bad)


_ISOLATED = r"""
import importlib, json, os, sys, traceback
for lib in ("numpy", "torch", "mujoco", "pandas", "matplotlib", "gymnasium", "tyro", "rich", "scipy"):
    try:
        importlib.import_module(lib)  # third-party libraries once, so each fork is fast
    except ImportError:
        pass
assert not any(m == "riskloco" or m.startswith("riskloco.") for m in sys.modules)
results = {}
for mod in json.loads(sys.argv[1]):
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:  # a fresh child: no riskloco module imported before this one
        os.close(r)
        try:
            importlib.import_module(mod)
            msg = ""
        except BaseException as e:
            msg = f"{type(e).__name__}: {e}\n" + traceback.format_exc()[-2000:]
        os.write(w, msg.encode())
        os._exit(0)
    os.close(w)
    chunks = []
    while data := os.read(r, 65536):
        chunks.append(data)
    os.close(r)
    os.waitpid(pid, 0)
    results[mod] = b"".join(chunks).decode()
print(json.dumps(results))
"""


def _optional(mod: str) -> bool:
    """Modules that need an optional extra (the robot SDK) may fail with ImportError only."""
    return mod.startswith("riskloco.deploy")


def test_every_module_imports_alone():
    """Each module imported first in a fresh process (a fork of one that loaded only the
    third-party libraries): none relies on another riskloco module having been imported."""
    import json

    r = subprocess.run(
        [sys.executable, "-c", _ISOLATED, json.dumps(sorted(MODULES))],
        capture_output=True,
        text=True,
        timeout=600,
        cwd=ROOT,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    results = json.loads(r.stdout.strip().splitlines()[-1])
    assert set(results) == set(MODULES)
    bad = {
        m: err
        for m, err in results.items()
        if err and not (_optional(m) and err.startswith(("ImportError", "ModuleNotFoundError")))
    }
    assert not bad, "modules that fail to import alone:\n" + "\n".join(
        f"{m}: {e}" for m, e in bad.items()
    )
