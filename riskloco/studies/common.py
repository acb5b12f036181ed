"""Small shared helpers for studies: atomic writes, family ordering, Markdown tables."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import pandas as pd


def atomic_write_text(path: str | Path, text: str) -> Path:
    """Write ``text`` to ``path`` through a temporary file in the same folder and a rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def atomic_write_csv(df: pd.DataFrame, path: str | Path) -> Path:
    return atomic_write_text(path, df.to_csv(index=False))


def save_figure(fig, path_stem: str | Path) -> list[Path]:
    """Save a matplotlib figure as PNG and SVG (atomically); returns the paths."""
    stem = Path(path_stem)
    stem.parent.mkdir(parents=True, exist_ok=True)
    out = []
    for ext in ("png", "svg"):
        final = stem.with_suffix(f".{ext}")
        tmp = final.with_name(f".{final.name}.tmp.{ext}")
        fig.savefig(tmp, dpi=130, bbox_inches="tight")
        os.replace(tmp, final)
        out.append(final)
    return out


def family_order(labels) -> list[str]:
    """Order family members as the paper does: alpha ascending, then PPO, then others."""

    def key(s: str):
        if s.startswith("alpha="):
            return (0, float(s.split("=", 1)[1]), s)
        if s == "PPO":
            return (1, 0.0, s)
        return (2, 0.0, s)

    return sorted(set(labels), key=key)


def markdown_table(df: pd.DataFrame, floatfmt: str = ".3f") -> str:
    cols = list(df.columns)
    lines = ["| " + " | ".join(str(c) for c in cols) + " |", "|" + "---|" * len(cols)]
    for _, row in df.iterrows():
        cells = []
        for c in cols:
            v = row[c]
            cells.append(format(v, floatfmt) if isinstance(v, float) else str(v))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)
