"""Time to walk from scratch on flat ground, PPO and CVaR-PPO (alpha 0.25).

python benchmarks/time_to_walk.py            # both algorithms, 30 min budget each
riskloco bench walk                          # the same
"""

from riskloco.benchmarks_walk import time_to_walk


def main() -> None:
    for algo in ("ppo", "cvar-ppo"):
        time_to_walk(algo=algo, alpha=0.25)


if __name__ == "__main__":
    main()
