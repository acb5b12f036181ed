"""The policy family shipped with riskloco, trained by ``riskloco train`` on a 2-core CPU.

Each member is a checkpoint ``<name>.pt`` (the project's one checkpoint format) with
``<name>.json`` beside it: the exact command, the resolved config, the wall time, and the
training curve (env steps vs mean episode return). ``MANIFEST.json`` lists the members in
family order. :func:`shipped_family` returns their paths.
"""

from __future__ import annotations

import json
from pathlib import Path

DIR = Path(__file__).resolve().parent


def manifest() -> list[dict]:
    f = DIR / "MANIFEST.json"
    if not f.is_file():
        return []
    return json.loads(f.read_text())["members"]


def shipped_family() -> list[str]:
    """Paths of the shipped checkpoints, in family order (alpha ascending, then PPO)."""
    members = manifest()
    paths = [str(DIR / m["file"]) for m in members if (DIR / m["file"]).is_file()]
    if not paths:
        raise RuntimeError(
            f"no shipped policies found in {DIR} (MANIFEST.json missing or empty); "
            "pass checkpoints explicitly, or train some with `riskloco train`"
        )
    return paths
