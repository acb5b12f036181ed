"""The local reproduction's training comparison on its own (what `riskloco reproduce --scale
local` runs as its second step, same configs and folders, so the reproduction then finds the
runs finished and only collects them). Lets the comparison train beside the family sweep.

    python scripts/training_comparison_local.py
"""

from pathlib import Path

from riskloco.studies.reproduce import SCALES, training_setup
from riskloco.studies.training import run_training_study

if __name__ == "__main__":
    study, base = training_setup(SCALES["local"], Path("results/reproduce_local"))
    print(run_training_study(study, base_cfg=base))
