"""Evaluate the finished members of a family sweep into the robustness study's per-policy
store (``<out>/robustness/per_policy``) with the settings ``riskloco reproduce`` uses, so the
reproduction's robustness step reuses them (lets evaluation run beside the sweep's training).

    python scripts/robustness_prefetch.py results/reproduce_local/runs/family results/reproduce_local local
"""

import json
import sys
from pathlib import Path

from riskloco.envs.scenarios import parse_scenarios
from riskloco.studies.robustness import run_robustness

if __name__ == "__main__":
    fam, out, protocol = Path(sys.argv[1]), Path(sys.argv[2]), sys.argv[3]

    def finished(run: Path) -> bool:  # the sweep's DONE marker (JSON with the config hash)
        try:
            m = json.loads((run / "DONE").read_text())
        except (OSError, ValueError):
            return False
        return isinstance(m, dict) and "config_hash" in m and m["env_steps"] >= m["total_steps"]

    done = sorted(str(p / "checkpoints" / "last.pt") for p in fam.iterdir() if finished(p))
    print(f"{len(done)} finished members: {', '.join(Path(c).parent.parent.name for c in done)}")
    run_robustness(done, parse_scenarios("all"), out / "robustness", protocol=protocol)
