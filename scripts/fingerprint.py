"""Behaviour fingerprint: run a fixed, small set of `riskloco` commands and hash what they write.

Usage: python scripts/fingerprint.py OUT_DIR [--keep]

Run it before and after a change that must not alter behaviour (a refactor), then
`diff A/fingerprint.txt B/fingerprint.txt`: every line is `sha256  path` of one output file
(paths relative to OUT_DIR, which no output records). Timing columns of metrics.csv (wall
time, throughput) and the date in SVG figures are dropped (and SVG ids salted) before hashing, since they differ
between any two runs; everything else (training metrics, episode tables, summaries, claims,
figures) must match byte for byte. One thread, CPU, the shipped policies: about 3 minutes on
a 2-core machine. `--keep` keeps the outputs.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
#: the shipped policies are copied here first, so the paths the episode tables record are the
#: same whichever checkout (or worktree) runs the fingerprint
POL = Path(tempfile.gettempdir()) / "riskloco-fingerprint-policies"
NAMES = ("ppo.pt", "cvar_ppo_a0.05.pt", "cvar_ppo_a0.25.pt")
FAMILY = [str(POL / f) for f in NAMES]
#: metrics.csv columns that measure time, not behaviour
TIMING = ("fps", "time", "wall", "sps", "seconds", "per_s", "rollout_s", "update_s", "perf")


def commands(out: Path) -> list[list[str]]:
    r = "riskloco"
    return [
        [r, "train", "env:tiny", "--env.num-envs", "16", "--steps", "8192", "--algo", "cvar-ppo",
         "--alpha", "0.25", "--runner.log-dir", str(out / "train"), "--runner.run-name", "tiny",
         "--runner.no-progress", "--runner.update-threads", "1"],
        [r, "train", "--env.num-envs", "32", "--steps", "3072", "--algo", "ppo",
         "--runner.log-dir", str(out / "train"), "--runner.run-name", "go2",
         "--runner.no-progress", "--runner.update-threads", "1"],
        [r, "evaluate", *FAMILY, "--scenarios", "nominal,push", "--protocol", "smoke",
         "--out", str(out / "evaluate")],
        [r, "study", "robustness", "--checkpoints", *FAMILY, "--scenarios", "nominal,push,delay",
         "--protocol", "smoke", "--out", str(out / "robustness")],
        [r, "study", "hardware", "--checkpoints", *FAMILY, "--trials", "2",
         "--out", str(out / "hardware")],
        [r, "study", "bandit", "--checkpoints", *FAMILY, "--trials", "2", "--total-steps", "400",
         "--block-steps", "50", "--out", str(out / "bandit")],
    ]  # fmt: skip


def _hash_file(path: Path) -> str:
    if path.name == "metrics.csv":
        import pandas as pd

        df = pd.read_csv(path)
        keep = [c for c in df.columns if not any(t in c.lower() for t in TIMING)]
        data = df[keep].to_csv(index=False).encode()
    elif path.suffix == ".svg":  # matplotlib writes the date it drew the figure
        data = b"\n".join(x for x in path.read_bytes().splitlines() if b"<dc:date>" not in x)
    else:
        data = path.read_bytes()
    return hashlib.sha256(data).hexdigest()


#: files that record when or how long, not what
SKIP_NAMES = {"config.json", "events.jsonl", ".lock"}
SKIP_SUFFIXES = (".log", ".pt", ".tfevents")


def main(argv: list[str]) -> int:
    if not argv or argv[0] in ("-h", "--help"):
        print(__doc__)
        return 0 if argv else 2
    out = Path(argv[0]).resolve()
    if out.exists():
        shutil.rmtree(out)
    out.mkdir(parents=True)
    POL.mkdir(exist_ok=True)
    for f in NAMES:
        for suffix in (".pt", ".json"):
            src = (ROOT / "riskloco" / "policies" / f).with_suffix(suffix)
            dst = (POL / f).with_suffix(suffix)
            shutil.copyfile(src, dst)
            os.utime(dst, ns=(10**18, 10**18))  # a fixed mtime: evaluate's part keys record it
    mpl = out / ".matplotlib"  # a fixed salt: SVG element ids are random otherwise
    mpl.mkdir()
    (mpl / "matplotlibrc").write_text("svg.hashsalt: riskloco-fingerprint\n")
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "MPLCONFIGDIR": str(mpl)}
    bindir = Path(sys.executable).parent
    for cmd in commands(out):
        exe = [str(bindir / cmd[0]), *cmd[1:]]
        print("$", " ".join(cmd), flush=True)
        res = subprocess.run(exe, env=env, cwd=ROOT, capture_output=True, text=True)
        if res.returncode != 0:
            print(res.stdout[-3000:], res.stderr[-3000:], sep="\n")
            print(f"fingerprint: command failed (exit {res.returncode})", file=sys.stderr)
            return 1
    lines = []
    for p in sorted(out.rglob("*")):
        if not p.is_file() or p.name in SKIP_NAMES or p.name.endswith(SKIP_SUFFIXES):
            continue
        if "tfevents" in p.name or p.name == "fingerprint.txt" or ".matplotlib" in p.parts:
            continue
        lines.append(f"{_hash_file(p)}  {p.relative_to(out)}")
    (out / "fingerprint.txt").write_text("\n".join(lines) + "\n")
    print(f"{len(lines)} files hashed -> {out / 'fingerprint.txt'}")
    if "--keep" not in argv:
        for d in out.iterdir():
            if d.is_dir():
                shutil.rmtree(d)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
