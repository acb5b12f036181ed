"""riskloco: risk-aware reinforcement learning for legged robots.

CVaR-constrained PPO and baselines for a batched Unitree Go2 velocity-tracking env on MuJoCo,
out-of-distribution scenario studies, and bandit-based online policy selection.
"""

import os as _os
import sys as _sys

__version__ = "0.1.0"

# torch's CPU thread pool (GNU OpenMP) keeps each idle thread spinning for up to 300,000
# iterations after a parallel region. In training that spin takes a core from MuJoCo's
# threads right after every multi-threaded policy inference (measured: the physics 8% slower
# with a 2-thread rollout). Capped, a 2-thread rollout is faster than a 1-thread one. libgomp
# reads this once, when torch loads it: only before torch's import, and never over a user's.
if "torch" not in _sys.modules and "OMP_WAIT_POLICY" not in _os.environ:
    _os.environ.setdefault("GOMP_SPINCOUNT", "1000")


def _register() -> None:
    try:
        from riskloco.envs import register_gymnasium

        register_gymnasium()
    except ImportError:  # gymnasium missing: the rest of the package still imports
        pass


_register()
