"""No function in the package is longer than about 80 lines, unless it opens with a comment
that gives the reason (``# Over 80 lines ...`` between its signature and its first statement);
no module is longer than 800 lines and no class longer than 400, but for the listed
exceptions, each with its reason and a ceiling it may not grow past.
"""

from __future__ import annotations

import ast
from pathlib import Path

LIMIT = 80
MODULE_LIMIT = 800
CLASS_LIMIT = 400
PKG = Path(__file__).resolve().parents[1] / "riskloco"

#: modules over MODULE_LIMIT lines today: path (from the repository root) -> (the ceiling,
#: their size when listed: they may shrink, not grow; the reason). Remove an entry when its
#: module is cut along its seams (issue 32, item 4).
MODULE_EXCEPTIONS: dict[str, tuple[int, str]] = {}
#: classes over CLASS_LIMIT lines today, as ``path:Class`` -> (ceiling, reason)
CLASS_EXCEPTIONS: dict[str, tuple[int, str]] = {
    "riskloco/rl/algorithms/base.py:PPO": (523, "PPO, the algorithms' base, not yet cut"),
    "riskloco/sim/warp.py:WarpSim": (
        429,
        "the MuJoCo Warp engine (with the robot spec), not yet cut",
    ),
}


def long_functions(root: Path, limit: int = LIMIT) -> list[str]:
    """``file:line name`` of every function in ``root`` longer than ``limit`` lines without
    the reason comment."""
    out = []
    for path in sorted(root.rglob("*.py")):
        lines = path.read_text().splitlines()
        for node in ast.walk(ast.parse("\n".join(lines))):
            if not isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                continue
            if node.end_lineno - node.lineno + 1 <= limit:
                continue
            first = node.body[0].lineno - 1  # the comment sits just above the first statement
            head = lines[node.lineno - 1 : first]
            if not any(x.strip().startswith("# Over 80 lines") for x in head):
                out.append(f"{path.relative_to(root.parent)}:{node.lineno} {node.name}")
    return out


def long_modules_and_classes(
    root: Path,
    module_limit: int = MODULE_LIMIT,
    class_limit: int = CLASS_LIMIT,
    module_exceptions: dict[str, tuple[int, str]] | None = None,
    class_exceptions: dict[str, tuple[int, str]] | None = None,
) -> list[str]:
    """``path: N lines`` of every module in ``root`` over ``module_limit`` lines and
    ``path:Class: N lines`` of every class over ``class_limit``, beyond its exception's
    ceiling where it has one (paths relative to ``root``'s parent)."""
    mods = MODULE_EXCEPTIONS if module_exceptions is None else module_exceptions
    classes = CLASS_EXCEPTIONS if class_exceptions is None else class_exceptions
    out = []
    for path in sorted(root.rglob("*.py")):
        rel = path.relative_to(root.parent).as_posix()
        text = path.read_text()
        n = len(text.splitlines())
        if n > mods.get(rel, (module_limit, ""))[0]:
            out.append(f"{rel}: {n} lines")
        for node in ast.walk(ast.parse(text)):
            if isinstance(node, ast.ClassDef):
                k = node.end_lineno - node.lineno + 1
                if k > classes.get(f"{rel}:{node.name}", (class_limit, ""))[0]:
                    out.append(f"{rel}:{node.name}: {k} lines")
    return out


def test_the_checker_finds_a_long_function(tmp_path):
    body = "\n".join(f"    x{i} = {i}" for i in range(85))
    (tmp_path / "m.py").write_text(f"def long():\n{body}\n\n\ndef short():\n    return 1\n")
    assert long_functions(tmp_path) == [f"{tmp_path.name}/m.py:1 long"]
    (tmp_path / "m.py").write_text(f"def long():\n    # Over 80 lines: a table\n{body}\n")
    assert long_functions(tmp_path) == []


def test_functions_are_short_or_say_why():
    assert long_functions(PKG) == []


def test_the_checker_finds_a_long_module_and_a_long_class(tmp_path):
    pkg = tmp_path / "pkg"
    pkg.mkdir()
    body = "\n".join(f"    x{i} = {i}" for i in range(12))
    (pkg / "m.py").write_text(f"class Big:\n{body}\n\n\nclass Small:\n    y = 1\n")
    assert long_modules_and_classes(pkg, 10, 8, {}, {}) == [
        "pkg/m.py: 17 lines",
        "pkg/m.py:Big: 13 lines",
    ]
    # an exception is a ceiling: the listed size passes, a line more does not
    assert (
        long_modules_and_classes(pkg, 10, 8, {"pkg/m.py": (17, "")}, {"pkg/m.py:Big": (13, "")})
        == []
    )
    assert long_modules_and_classes(
        pkg, 10, 8, {"pkg/m.py": (16, "")}, {"pkg/m.py:Big": (12, "")}
    ) == [
        "pkg/m.py: 17 lines",
        "pkg/m.py:Big: 13 lines",
    ]


def test_modules_and_classes_are_short_or_listed():
    assert long_modules_and_classes(PKG) == []
    for name, (ceiling, why) in {**MODULE_EXCEPTIONS, **CLASS_EXCEPTIONS}.items():
        assert why.strip(), f"{name}: an exception gives its reason"
        assert ceiling > (CLASS_LIMIT if ":" in name else MODULE_LIMIT), name
