"""Small shared helpers for studies: atomic writes, family ordering and labels, Markdown
tables.

Every file a study writes goes through :func:`atomic_path` (:mod:`riskloco.io`: a temporary
file in the target folder, fsync'd, renamed, the folder fsync'd), so a reader never sees a
half-written CSV, figure or video.
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable, Sequence
from numbers import Integral, Real
from pathlib import Path
from typing import Any

import pandas as pd

from riskloco import io as _io

__all__ = [
    "check_out_dir",
    "atomic_path",
    "atomic_write_text",
    "atomic_write_csv",
    "save_figure",
    "family_order",
    "unique_labels",
    "markdown_table",
    "pm_cell",
    "load_part",
    "store_part",
]


# the writers and the output check live in riskloco.io (one I/O module); these names stay
# for the studies' callers
atomic_path = _io.atomic_path
atomic_write_text = _io.atomic_write_text
atomic_write_csv = _io.atomic_write_csv
check_out_dir = _io.check_output_dir


def save_figure(
    fig, path_stem: str | Path, dpi: int = 130, exts: tuple[str, ...] = ("png", "svg")
) -> list[Path]:
    """Save a matplotlib figure as ``<stem>.png`` and ``<stem>.svg`` (each atomically; ``exts``
    picks which); returns the paths in the order of ``exts``."""
    bad = [e for e in exts if e not in ("png", "svg")]
    if bad or not exts:
        raise ValueError(f"save_figure: exts must be some of ('png', 'svg'), got {exts!r}")
    stem = Path(path_stem)
    if stem.suffix.lower() in (".png", ".svg"):
        stem = stem.with_suffix("")
    out = []
    for ext in exts:
        final = stem.with_name(f"{stem.name}.{ext}")
        with atomic_path(final) as tmp:
            fig.savefig(tmp, dpi=dpi, bbox_inches="tight", format=ext)
        out.append(final)
    return out


def pm_cell(value: float, ci: float, fmt: str = ".3f") -> str:
    """A table cell 'value ± ci' ('value' when the interval is NaN, 'n/a' when the value is)."""
    if math.isnan(value):
        return "n/a"
    return f"{value:{fmt}}" + ("" if math.isnan(ci) else f" ± {ci:{fmt}}")


_ALPHA = re.compile(r"^alpha=([0-9.eE+-]+)")


def family_order(labels: Iterable[str]) -> list[str]:
    """Order family members as the paper does: alpha ascending, then PPO, then others
    (distinct labels only; ``"alpha=0.05 (seed 1)"`` sorts with ``alpha=0.05``)."""

    def key(s: str):
        m = _ALPHA.match(s)
        if m:
            try:
                return (0, float(m.group(1)), s)
            except ValueError:
                pass
        if s == "PPO" or s.startswith("PPO "):
            return (1, 0.0, s)
        return (2, 0.0, s)

    return sorted({str(s) for s in labels}, key=key)


def unique_labels(labels: Sequence[str], seeds: Sequence[int] | None = None) -> list[str]:
    """Make repeated labels distinct: a label that occurs more than once gets
    ``" (seed S)"`` appended when the seeds tell the copies apart, else ``" #i"``."""
    labels = [str(s) for s in labels]
    out = list(labels)
    for lab in set(labels):
        idx = [i for i, s in enumerate(labels) if s == lab]
        if len(idx) < 2:
            continue
        seed_vals = [seeds[i] for i in idx] if seeds is not None else None
        distinct = seed_vals is not None and len(set(seed_vals)) == len(idx)
        for j, i in enumerate(idx):
            out[i] = f"{lab} (seed {seed_vals[j]})" if distinct else f"{lab} #{j + 1}"
    return out


def _cell(v, floatfmt: str) -> str:
    if isinstance(v, bool):
        return str(v)
    if isinstance(v, Integral):
        return str(int(v))
    if isinstance(v, Real):
        v = float(v)
        return "n/a" if math.isnan(v) else format(v, floatfmt)
    return str(v)


def markdown_table(df: pd.DataFrame, floatfmt: str = ".3f") -> str:
    """A GitHub Markdown table of ``df``'s columns (the index is not written)."""
    cols = list(df.columns)
    lines = ["| " + " | ".join(str(c) for c in cols) + " |", "|" + "---|" * len(cols)]
    for row in df.itertuples(index=False, name=None):
        lines.append("| " + " | ".join(_cell(v, floatfmt) for v in row) + " |")
    return "\n".join(lines)


#: where a study keeps each checkpoint's rows for reuse (a folder under its output)
STORE_DIR = "per_policy"


def store_key(ckpt: Any, settings: Any) -> str | None:
    """SHA-256 (16 hex digits) of a checkpoint file's bytes (and its risk level, for an
    alpha-conditioned one given as ``CKPT@ALPHA``) and a study's settings (any
    JSON-able value; dataclasses as tuples), or None for a policy object. Studies keep each
    checkpoint's rows under this key (:data:`STORE_DIR`) and reuse them when a later run has
    the same key: every policy meets worlds rebuilt from the study's seed, so its rows do not
    depend on the other policies evaluated with it."""
    import dataclasses
    import hashlib
    import json

    if not isinstance(ckpt, str | Path):
        return None

    def plain(x: Any) -> Any:
        if dataclasses.is_dataclass(x) and not isinstance(x, type):
            return dataclasses.astuple(x)
        if isinstance(x, list | tuple):
            return [plain(v) for v in x]
        return x

    from riskloco.rl.checkpoint import split_alpha_spec

    path, alpha = split_alpha_spec(ckpt)  # CKPT@ALPHA: the file's bytes and the level
    h = hashlib.sha256(Path(path).read_bytes())
    if alpha is not None:  # a plain checkpoint's key is unchanged (its stored rows stay valid)
        h.update(f"@alpha={alpha!r}".encode())
    h.update(json.dumps(plain(settings), default=str).encode())
    return h.hexdigest()[:16]


def _plain_json(x: Any) -> Any:
    import json

    return json.loads(json.dumps(x, default=repr))


def load_part(
    csv: Path, key_file: Path, key: dict[str, Any], text_columns: Sequence[str] = ()
) -> pd.DataFrame | None:
    """A stored part of an evaluation (one policy's episodes): ``csv`` when ``key_file``
    holds ``key`` (compared as JSON: tuples and lists alike), with ``text_columns`` read as
    str; None when either file is missing, the key differs or a file cannot be read."""
    import json

    if not (csv.is_file() and key_file.is_file()):
        return None
    try:
        if json.loads(key_file.read_text()) != _plain_json(key):
            return None
        df = pd.read_csv(csv)
    except (OSError, ValueError):
        return None
    for col in text_columns:
        df[col] = df[col].astype(str)
    return df


def store_part(csv: Path, key_file: Path, key: dict[str, Any], frame: pd.DataFrame) -> None:
    """Write a part and what it depends on (each atomically; the key last, so a kill between
    the two leaves a part that :func:`load_part` does not reuse)."""
    import json

    atomic_write_csv(frame, csv)
    atomic_write_text(key_file, json.dumps(_plain_json(key), indent=2))
