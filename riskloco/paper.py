"""The paper's published numbers, tables and claims that this project compares against.

The paper is "Risk-Aware Reinforcement Learning with Bandit-Based Adaptation for Quadrupedal
Locomotion" (``seeds/000_cbede798b49f61de.txt``; errata in ``PAPER-NOTES.md``). Every value
here carries a comment naming where in the paper it stands; the studies, the claim checks
and the reports read them from this module only. A bottom-layer module: it imports nothing of
riskloco.
"""

from __future__ import annotations

import pandas as pd

__all__ = [
    "PAPER_ALPHAS",
    "PAPER_SEEDS",
    "PAPER_NUM_ENVS",
    "PAPER_ENV_STEPS",
    "PAPER_HARDWARE_TRIALS",
    "PAPER_BANDIT_TRIALS",
    "PAPER_BLOCK_STEPS",
    "PAPER_BANDIT_STEPS",
    "PAPER_ARMS",
    "PAPER_TABLE",
    "PAPER_HARDWARE",
    "PAPER_STEPS",
    "PAPER_BANDIT",
    "PAPER_BEST_ARM",
    "SMALL_ALPHA",
    "ROBUST_SCENARIOS",
    "TWICE_SCENARIOS",
    "NEARLY_TWICE",
    "SCENARIO_WINNERS",
    "SLOWER_BASELINES",
]

# -- the family and its training ------------------------------------------------------------

#: the family's CVaR levels (section "Robustness Under Disturbances": "five CVaR policies with
#: alpha in {0.05, 0.1, 0.25, 0.5, 0.75} and a PPO baseline")
PAPER_ALPHAS = (0.05, 0.1, 0.25, 0.5, 0.75)
#: seeds per alpha (caption of figure "Performance with different alpha-level": "10 policies
#: using different seeds")
PAPER_SEEDS = 10
#: parallel envs of a training run (section "Simulation Experiments": "2048 agents")
PAPER_NUM_ENVS = 2048
#: env steps per training run: 2048 agents x 30,000 steps read as the authors' trainer
#: timesteps (section "Simulation Experiments"; PAPER-NOTES.md "2048 agents ... 30,000 steps")
PAPER_ENV_STEPS = 61_440_000

# -- the hardware study ---------------------------------------------------------------------

#: trials per policy and scene (section "Sim-to-real Robustness": "15 experiments for each
#: alpha-level in each environment")
PAPER_HARDWARE_TRIALS = 15
#: the three policies deployed on the Go2 and the bandit's arms (section "Sim-to-real
#: Robustness": "alpha=0.05 and alpha=0.25, and the PPO policy"; section "Online Policy
#: Selection and Regret": "selects among alpha=0.05, alpha=0.25, and PPO")
PAPER_ARMS = ("alpha=0.05", "alpha=0.25", "PPO")
#: table "Policy performance across three environments" (tab:alpha-ramp-grass; a real Go2,
#: 15 trials per cell), as printed
PAPER_TABLE = pd.DataFrame(
    [
        ("flat", "alpha=0.05", "18.0 ± 5.0", "100", "1.05 ± 0.20"),
        ("flat", "alpha=0.25", "15.0 ± 7.0", "100", "1.31 ± 0.25"),
        ("flat", "PPO", "12.0 ± 6.0", "100", "1.35 ± 0.30"),
        ("ramp", "alpha=0.05", "19.0 ± 8.0", "55", "0.95 ± 0.35"),
        ("ramp", "alpha=0.25", "12.5 ± 6.4", "70", "1.32 ± 0.32"),
        ("ramp", "PPO", "7.4 ± 6.3", "30", "1.18 ± 0.46"),
        ("grass", "alpha=0.05", "77.0 ± 9.4", "85", "1.01 ± 0.13"),
        ("grass", "alpha=0.25", "59.2 ± 28.1", "60", "1.14 ± 0.32"),
        ("grass", "PPO", "64.2 ± 36.0", "55", "1.09 ± 0.44"),
    ],
    columns=["scene", "policy", "paper time/TTL (s)", "paper succ (%)", "paper reward/s"],
)
#: the hardware findings (section "Sim-to-real Robustness", the paragraph after the table, and
#: the table's bold cells), each among :data:`PAPER_ARMS`: (scene, per-trial column, the
#: policy the paper names, higher is better, the claim's words)
PAPER_HARDWARE = [
    ("flat", "reward_per_s", "PPO", True, "PPO has the largest reward rate"),
    ("flat", "completion_s", "PPO", False, "PPO is the fastest"),
    ("ramp", "success", "alpha=0.25", True, "alpha=0.25 has the highest success rate"),
    ("ramp", "reward_per_s", "alpha=0.25", True, "alpha=0.25 has the highest reward rate"),
    ("ramp", "success", "PPO", False, "PPO has the lowest success rate"),
    ("grass", "success", "alpha=0.05", True, "alpha=0.05 has the best success rate"),
    ("grass", "ttl_s", "alpha=0.05", True, "alpha=0.05 has the longest time-to-live"),
    ("grass", "reward_per_s", "PPO", True, "PPO has the highest reward rate"),
]

# -- the bandit study -----------------------------------------------------------------------

#: trials per scene (section "Online Policy Selection and Regret": "seven trials per
#: environment")
PAPER_BANDIT_TRIALS = 7
#: control steps per bandit decision (section "Online Policy Selection and Regret": "an
#: episode length of T=10"; PAPER-NOTES.md: read as control steps)
PAPER_BLOCK_STEPS = 10
#: control steps per trial (section "Online Policy Selection and Regret": "within 5000
#: timesteps (about 2 minutes)")
PAPER_BANDIT_STEPS = 5000
#: the control steps of table "Selection probability by timestep for three policies"
#: (tab:bandit-selection-prob), its columns
PAPER_STEPS = (1250, 2500, 3750, 5000)
#: table "Selection probability by timestep for three policies" (tab:bandit-selection-prob;
#: a real Go2, EB-UCB, T = 10, 7 trials), as printed
PAPER_BANDIT = pd.DataFrame(
    [
        ("flat", "alpha=0.05", 0.10, 0.11, 0.10, 0.00),
        ("flat", "alpha=0.25", 0.20, 0.19, 0.10, 0.00),
        ("flat", "PPO", 0.70, 0.70, 0.80, 1.00),
        ("ramp", "alpha=0.05", 0.07, 0.05, 0.05, 0.00),
        ("ramp", "alpha=0.25", 0.38, 0.75, 0.77, 1.00),
        ("ramp", "PPO", 0.54, 0.20, 0.17, 0.00),
        ("grass", "alpha=0.05", 0.15, 0.10, 0.00, 0.00),
        ("grass", "alpha=0.25", 0.50, 0.53, 0.75, 0.53),
        ("grass", "PPO", 0.34, 0.37, 0.25, 0.47),
    ],
    columns=["scene", "policy", *(str(s) for s in PAPER_STEPS)],
)
#: the arm the paper's bandit settles on per scene (table "Selection probability by timestep",
#: the largest share at step 5000, and the text below it: flat and ramp converge; on grass it
#: splits between alpha=0.25 and PPO, ahead at 5000: alpha=0.25)
PAPER_BEST_ARM = {"flat": "PPO", "ramp": "alpha=0.25", "grass": "alpha=0.25"}

# -- the robustness study -------------------------------------------------------------------

#: the smallest alpha, the policy the robustness findings name (section "Robustness Under
#: Disturbances": "the alpha=0.05 policy")
SMALL_ALPHA = "alpha=0.05"
#: scenarios where smaller alpha gives higher mean and tail return (section "Robustness Under
#: Disturbances": "across the first four settings (Brownian, Delay, Rough, Push)")
ROBUST_SCENARIOS = ("brownian", "delay", "rough", "push")
#: scenarios where alpha=0.05 has "nearly twice the mean and CVaR of PPO" (section
#: "Robustness Under Disturbances": "in Brownian and Delay"; also the abstract)
TWICE_SCENARIOS = ("brownian", "delay")
#: the ratio "nearly twice" must reach: this project's reading of the paper's words (section
#: "Robustness Under Disturbances"), not a number the paper prints
NEARLY_TWICE = 1.7
#: the best policy per remaining scenario (section "Robustness Under Disturbances":
#: "alpha=0.25 performs best on Friction and Jitter, while PPO leads on Gain and Incline")
SCENARIO_WINNERS = (
    ("friction", "alpha=0.25"),
    ("jitter", "alpha=0.25"),
    ("gain", "PPO"),
    ("incline", "PPO"),
)

# -- the training comparison ----------------------------------------------------------------

#: the baselines that learn more slowly than PPO (section "Algorithm Performance": "CPPO is
#: unstable and slower to converge"; capped PPO and DPPO "tend to learn less from successes")
SLOWER_BASELINES = ("cppo", "capped-ppo", "dppo")
