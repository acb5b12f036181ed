"""No function in riskloco/deploy is longer than about 80 lines, unless its body opens with
a comment that gives the reason (``# Over 80 lines ...``)."""

from __future__ import annotations

import ast
from pathlib import Path

import riskloco.deploy

LIMIT = 80
DEPLOY = Path(riskloco.deploy.__file__).parent


def _long_functions() -> list[str]:
    out = []
    for path in sorted(DEPLOY.glob("*.py")):
        lines = path.read_text().splitlines()
        for node in ast.walk(ast.parse("\n".join(lines))):
            if not isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                continue
            if node.end_lineno - node.lineno + 1 <= LIMIT:
                continue
            first = node.body[0].lineno - 1  # the comment sits just above the first statement
            head = lines[node.lineno - 1 : first]
            if not any(x.strip().startswith("# Over 80 lines") for x in head):
                out.append(f"{path.name}:{node.lineno} {node.name}")
    return out


def test_deploy_functions_are_short_or_say_why():
    assert _long_functions() == []
