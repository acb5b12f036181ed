"""No function in the package is longer than about 80 lines, unless it opens with a comment
that gives the reason (``# Over 80 lines ...`` between its signature and its first statement).
"""

from __future__ import annotations

import ast
from pathlib import Path

LIMIT = 80
PKG = Path(__file__).resolve().parents[1] / "riskloco"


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


def test_the_checker_finds_a_long_function(tmp_path):
    body = "\n".join(f"    x{i} = {i}" for i in range(85))
    (tmp_path / "m.py").write_text(f"def long():\n{body}\n\n\ndef short():\n    return 1\n")
    assert long_functions(tmp_path) == [f"{tmp_path.name}/m.py:1 long"]
    (tmp_path / "m.py").write_text(f"def long():\n    # Over 80 lines: a table\n{body}\n")
    assert long_functions(tmp_path) == []


def test_functions_are_short_or_say_why():
    assert long_functions(PKG) == []
