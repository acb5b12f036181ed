"""Evaluate the finished members of a family sweep into the robustness and hardware studies'
per-policy stores (``<out>/robustness/per_policy``, ``<out>/hardware/per_policy``) with the
settings ``riskloco reproduce --scale local`` uses, so the reproduction's steps reuse them
(lets evaluation run beside the sweep's training).

    python scripts/robustness_prefetch.py results/reproduce_local/runs/family results/reproduce_local [--hardware]
"""

import sys
from pathlib import Path

from riskloco.envs.scenarios import parse_scenarios
from riskloco.studies.hardware import run_hardware
from riskloco.studies.reproduce import SCALES
from riskloco.studies.robustness import run_robustness
from riskloco.sweep import read_marker


def finished(run: Path) -> bool:
    """The sweep's DONE marker (with the config hash) at the configured steps."""
    m = read_marker(run)
    return m is not None and m["env_steps"] >= m["total_steps"]


if __name__ == "__main__":
    fam, out = Path(sys.argv[1]), Path(sys.argv[2])
    sc = SCALES["local"]
    done = sorted(str(p / "checkpoints" / "last.pt") for p in fam.iterdir() if finished(p))
    print(f"{len(done)} finished members: {', '.join(Path(c).parent.parent.name for c in done)}")
    run_robustness(done, parse_scenarios(sc.scenarios), out / "robustness", protocol=sc.protocol)
    if "--hardware" in sys.argv[3:]:
        for variant in ("fast", "accurate"):
            run_hardware(done, out / "hardware", trials=sc.hardware_trials, variant=variant)
