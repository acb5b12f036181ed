"""Env throughput beside raw physics; same as ``riskloco bench env``."""

from riskloco.benchmarks_env import bench_env

if __name__ == "__main__":
    bench_env()
