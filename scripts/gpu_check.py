"""The GPU check (``make gpu-check``): what the MuJoCo Warp engine does on an NVIDIA GPU.

Usage: python scripts/gpu_check.py [--out benchmarks/gpu_check] [--walk-minutes 3]

On a machine with a CUDA GPU, in this order (about 6-8 minutes with a warm kernel cache,
each part under its own time limit, so one that hangs cannot eat the rest):

1. the parity tests (tests/sim/test_warp.py) on the GPU (RISKLOCO_WARP_DEVICE=cuda);
2. ``bench env`` at N = 4096 and 8192 worlds on the warp engine on the GPU, the decimation
   loop captured as one CUDA graph (``--env.sim.graph``, on by default), and mujoco.batch
   on the machine's CPU cores at N = 4096 for the same table;
3. ``bench contacts`` with the fast (4 iterations) and accurate rows on the warp engine on
   the GPU beside mujoco.batch's accurate variant (64 worlds x 1000 steps, the shipped PPO
   policy), against the README's tolerances;
4. a short ``bench walk`` (PPO, 4096 worlds, engine and learner on the GPU, at most
   ``--walk-minutes`` of training).

It writes every figure, the GPU's name and the versions to OUT.json and OUT.md. Without a
CUDA GPU it writes nothing and exits 3 with a message.

The machine needs, besides an NVIDIA driver: a CUDA build of torch (the lock's 2.13.0 from
PyPI is one) and the wheels mujoco==4.1.0, mujoco-warp==4.1.0 and warp-lang==1.20.1:
``pip install -c requirements.lock -e '.[warp]'`` (``make gpu-check`` does it; a machine
without network access needs the wheels brought along, see docs/warp.md). The first run
compiles MuJoCo Warp's CUDA kernels (cached under ~/.cache/warp).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
NO_GPU = 3


def _run(cmd: list[str], timeout: float, env: dict | None = None) -> dict:
    """Run ``cmd``; its exit code, wall seconds and the tail of its output."""
    t0 = time.perf_counter()
    try:
        res = subprocess.run(
            cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=timeout
        )
        rc, out = res.returncode, res.stdout + res.stderr
    except subprocess.TimeoutExpired as e:
        rc = 124
        out = (e.stdout or b"").decode() if isinstance(e.stdout, bytes) else (e.stdout or "")
        out += f"\n(timed out after {timeout:.0f} s)"
    print(out[-4000:], flush=True)
    return {
        "cmd": " ".join(cmd),
        "rc": rc,
        "seconds": time.perf_counter() - t0,
        "tail": out[-4000:],
    }


def _table(text: str) -> list[dict]:
    """The rows of a ``bench env`` table: N, full env steps/s, physics steps/s, standing."""
    rows = []
    for line in text.splitlines():
        m = re.match(r"\s*(\d+) \|\s*([\d,]+) \|\s*([\d,]+) \|\s*([\d.]+)% \|\s*([\d,]+)", line)
        if m:
            n, full, phys, ratio, stand = m.groups()
            rows.append(
                {
                    "N": int(n),
                    "env_steps_per_s": int(full.replace(",", "")),
                    "physics_steps_per_s": int(phys.replace(",", "")),
                    "physics_share": float(ratio) / 100,
                    "standing_steps_per_s": int(stand.replace(",", "")),
                }
            )
    return rows


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(prog="gpu_check", description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default="benchmarks/gpu_check", help="OUT.json and OUT.md")
    ap.add_argument("--walk-minutes", type=float, default=3.0, help="bench walk's budget")
    a = ap.parse_args(argv)
    import torch

    if not torch.cuda.is_available():
        print(
            "gpu-check: no CUDA GPU here (torch.cuda.is_available() is False; torch "
            f"{torch.__version__}, CUDA build: {torch.version.cuda or 'no'}). Nothing was "
            "measured. Run it on a machine with an NVIDIA GPU, a CUDA build of torch and "
            "pip install -c requirements.lock -e '.[warp]' (mujoco, mujoco-warp, warp-lang).",
            file=sys.stderr,
        )
        return NO_GPU
    try:
        import mujoco_warp  # noqa: F401
        import warp  # noqa: F401
    except ImportError as e:
        print(f"gpu-check: the warp extra is missing ({e}): pip install -c requirements.lock "
              "-e '.[warp]'", file=sys.stderr)  # fmt: skip
        return 2
    from riskloco.doctor import versions
    from riskloco.sim.warp import versions as warp_versions

    py = sys.executable
    riskloco = [py, "-m", "riskloco.cli"]
    gpu = torch.cuda.get_device_name(0)
    report: dict = {
        "gpu": gpu,
        "versions": {**versions(), **warp_versions()},
        "date": time.strftime("%Y-%m-%d %H:%M:%S %Z"),
    }
    print(f"gpu-check on {gpu}", flush=True)
    env = {**os.environ, "RISKLOCO_WARP_DEVICE": "cuda"}
    report["parity_tests"] = _run(
        [py, "-m", "pytest", "-q", "-m", "warp", "tests/sim/test_warp.py"], 240, env
    )
    warp_env = _run(
        [*riskloco, "bench", "env", "--sizes", "4096", "8192", "--seconds", "10",
         "--backend", "warp", "--device", "cuda"], 150,
    )  # fmt: skip
    cpu_env = _run([*riskloco, "bench", "env", "--sizes", "4096", "--seconds", "5"], 90)
    report["bench_env_warp_cuda"] = {**warp_env, "rows": _table(warp_env["tail"])}
    report["bench_env_mujoco_cpu"] = {**cpu_env, "rows": _table(cpu_env["tail"])}
    report["bench_contacts"] = _run(
        [*riskloco, "bench", "contacts", "--iterations", "4", "--backend", "warp",
         "--device", "cuda"], 150,
    )  # fmt: skip
    walk_out = ROOT / "runs" / f"gpu_check_walk_{time.strftime('%Y%m%d_%H%M%S')}"
    walk = _run(
        [*riskloco, "bench", "walk", "--algos", "ppo", "--num-envs", "4096",
         "--max-minutes", str(a.walk_minutes), "--eval-every", "2000000",
         "--backend", "warp", "--device", "cuda", "--learner", "cuda",
         "--out", str(walk_out)], 60 * a.walk_minutes + 120,
    )  # fmt: skip
    report["bench_walk"] = walk
    for result in sorted(walk_out.glob("*/time_to_walk.json")):
        report["bench_walk"]["result"] = json.loads(result.read_text())
    _write(Path(a.out), report)
    parts = ("parity_tests", "bench_env_warp_cuda", "bench_contacts", "bench_walk")
    failed = [k for k in parts if report[k]["rc"]]
    print(
        f"gpu-check: wrote {a.out}.json and {a.out}.md" + (f"; FAILED: {failed}" if failed else "")
    )
    return 1 if failed else 0


def _write(out: Path, report: dict) -> None:
    """OUT.json (everything) and OUT.md (the figures), each written atomically."""
    out.parent.mkdir(parents=True, exist_ok=True)
    lines = [
        f"# GPU check: {report['gpu']}",
        "",
        f"{report['date']}; " + ", ".join(f"{k} {v}" for k, v in report["versions"].items()),
        "",
        f"- parity tests on CUDA: {'passed' if report['parity_tests']['rc'] == 0 else 'FAILED'} "
        f"({report['parity_tests']['seconds']:.0f} s)",
        "",
        "| engine | N | env steps/s | physics steps/s | physics share | standing steps/s |",
        "|---|---|---|---|---|---|",
    ]
    for key, label in (
        ("bench_env_warp_cuda", "warp, CUDA graph"),
        ("bench_env_mujoco_cpu", "mujoco.batch, CPU"),
    ):
        for r in report[key]["rows"]:
            lines.append(
                f"| {label} | {r['N']} | {r['env_steps_per_s']:,} | {r['physics_steps_per_s']:,} "
                f"| {r['physics_share']:.0%} | {r['standing_steps_per_s']:,} |"
            )
    lines += ["", "bench contacts (warp on CUDA vs mujoco.batch accurate):", "", "```"]
    lines += [x for x in report["bench_contacts"]["tail"].splitlines() if "|" in x] + ["```"]
    res = report["bench_walk"].get("result")
    if res:
        walked = f"{res['minutes_to_walk']:.1f} min" if res["walked"] else "did not walk"
        lines += ["", f"- bench walk (PPO, N={res['num_envs']}): {walked}, "
                  f"{res['train_steps_per_s']:,.0f} env steps/s with updates"]  # fmt: skip
    else:
        lines += ["", f"- bench walk: no result (exit {report['bench_walk']['rc']})"]
    for path, text in ((out.with_suffix(".json"), json.dumps(report, indent=1, default=str)),
                       (out.with_suffix(".md"), "\n".join(lines) + "\n")):  # fmt: skip
        tmp = path.with_name(f".{path.name}.tmp")
        tmp.write_text(text)
        os.replace(tmp, path)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
