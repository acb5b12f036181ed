"""riskloco: risk-aware reinforcement learning for legged robots.

CVaR-constrained PPO and baselines for a batched Unitree Go2 velocity-tracking env on MuJoCo,
out-of-distribution scenario studies, and bandit-based online policy selection.
"""

__version__ = "0.1.0"


def _register() -> None:
    try:
        from riskloco.envs import register_gymnasium

        register_gymnasium()
    except ImportError:  # gymnasium missing: the rest of the package still imports
        pass


_register()
