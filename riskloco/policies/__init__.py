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


def member_spec(m: dict) -> str:
    """A member's checkpoint as the commands take it: its file, bound at the member's
    ``alpha`` (``FILE@ALPHA``) when the member says ``"conditioned": true`` (the file is one
    alpha-conditioned policy, so several members can be levels of one network)."""
    path = str(DIR / m["file"])
    return f"{path}@{float(m['alpha']):g}" if m.get("conditioned") else path


def shipped_family() -> list[str]:
    """The shipped checkpoints, in family order (alpha ascending, then PPO); an
    alpha-conditioned member as ``FILE@ALPHA`` (:func:`member_spec`)."""
    members = manifest()
    paths = [member_spec(m) for m in members if (DIR / m["file"]).is_file()]
    if not paths:
        raise RuntimeError(
            f"no shipped policies found in {DIR} (MANIFEST.json missing or empty); "
            "pass checkpoints explicitly, or train some with `riskloco train`"
        )
    return paths
