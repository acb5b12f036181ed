"""The update's and the rollout's thread counts: fixed, or measured and kept where faster."""

import torch

import riskloco.rl.runner as runner_mod
from riskloco.rl.runner import ThreadChoice

from .conftest import small_cfg, tiny_env


def test_fixed_count_is_always_used():
    u = ThreadChoice(fixed=3, cores=2)
    for _ in range(5):
        n = u.next()
        assert n == 3
        u.record(n, 1.0)


def test_measured_choice_keeps_the_faster_and_reprobes():
    u = ThreadChoice(fixed=0, cores=2, reprobe=10)
    slow = {1: 1.0, 2: 4.0}  # a busy machine: one thread is faster
    seen = []
    for _ in range(25):
        n = u.next()
        seen.append(n)
        u.record(n, slow[n])
    assert seen[:2] == [1, 2]
    assert u.best == 1
    # after the two probes it stays on 1 but tries 2 again at updates 10 and 20
    assert [i for i, n in enumerate(seen) if n == 2] == [1, 10, 20]
    # the machine goes quiet: every core becomes faster and takes over at the next probe
    fast = {1: 1.0, 2: 0.6}
    for _ in range(12):
        n = u.next()
        u.record(n, fast[n])
    assert u.best == 2 and u.next() == 2


def test_probes_decide_on_the_mean_not_one_noisy_call():
    """The rollout's choice (probes = 3 after one warm-up call): every core is 3% faster on
    average, but its first probe is the slowest call of all; one probe each would keep 1."""
    u = ThreadChoice(fixed=0, cores=2, reprobe=100, probes=3, skip=1)
    times = {1: iter([9.0, 1.00, 1.00, 1.00]), 2: iter([1.05, 0.92, 0.94])}
    seen = []
    for _ in range(7):
        n = u.next()
        seen.append(n)
        u.record(n, next(times[n]))
    assert seen == [1, 1, 2, 1, 2, 1, 2]  # the warm-up call (9 s) is not counted
    assert u.best == 2 and u.next() == 2
    one = ThreadChoice(fixed=0, cores=2)  # the update's: one probe each
    one.record(one.next(), 1.00)
    one.record(one.next(), 1.05)
    assert one.best == 1


def test_one_core_has_nothing_to_measure():
    u = ThreadChoice(fixed=0, cores=1)
    assert {u.next() for _ in range(3)} == {1}


def test_a_forked_child_keeps_the_update_on_one_thread():
    """GNU OpenMP's pool does not survive a fork: a forked trainer must not ask for more
    threads (the child of a process that ran 2-thread updates hung in its first one)."""
    import os

    u = ThreadChoice(fixed=0, cores=2)
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child: report the counts it would use, then leave at once
        os.close(r)
        counts = []
        for _ in range(3):
            counts.append(u.next())
            u.record(counts[-1], 1.0)
        fixed = ThreadChoice(fixed=2, cores=2).next()
        os.write(w, bytes([*counts, fixed]))
        os._exit(0)
    os.close(w)
    got = os.read(r, 16)
    os.waitpid(pid, 0)
    assert list(got) == [1, 1, 1, 1]
    assert u.next() == 1 and (u.record(1, 1.0) or u.next() == 2)  # the parent still probes


# -- the rollout's threads, inside the runner ---------------------------------------------


class _ThreadsSeen:
    """An env that records torch's thread count at every step (the rollout's)."""

    def __init__(self, env):
        self.env, self.seen = env, []

    def __getattr__(self, name):
        return getattr(self.env, name)

    def step(self, a):
        self.seen.append(torch.get_num_threads())
        return self.env.step(a)


def _rollout_threads_seen(runner_kw, ppo=None, iters=4):
    from riskloco.rl.logger import TrainLogger
    from riskloco.rl.runner import make_runner

    cfg = small_cfg(iters=iters, runner=runner_kw, ppo=ppo)
    env = _ThreadsSeen(tiny_env(cfg))
    r = make_runner(env, cfg, None)
    log = TrainLogger(None, False, False, 0, 10**9)
    logged, outside = [], []
    for _ in range(iters):
        row = r.iterate(log)
        logged.append(row.get("perf/rollout_threads"))
        outside.append(torch.get_num_threads())
    T = cfg.ppo.num_steps
    per_rollout = [set(env.seen[i * T : (i + 1) * T]) for i in range(iters)]
    return per_rollout, logged, outside


def test_measured_rollout_runs_on_one_thread_then_every_core(monkeypatch):
    """runner.num_threads = 0 (the default): a warm-up rollout on 1 thread, then three on 1
    and three on every core, alternating; each step of a rollout runs on its count, which the
    row logs; outside the rollout (and the update) torch is back on 1 thread."""
    monkeypatch.setattr(runner_mod.os, "cpu_count", lambda: 2)
    per_rollout, logged, outside = _rollout_threads_seen({"num_threads": 0}, iters=8)
    assert per_rollout[:7] == [{1}, {1}, {2}, {1}, {2}, {1}, {2}]
    assert all(len(s) == 1 for s in per_rollout)
    assert logged == [next(iter(s)) for s in per_rollout]
    assert set(outside) == {1}


def test_fixed_rollout_threads_and_the_overlap_keep_their_count(monkeypatch):
    monkeypatch.setattr(runner_mod.os, "cpu_count", lambda: 2)
    per_rollout, logged, _ = _rollout_threads_seen({"num_threads": 1})
    assert per_rollout == [{1}] * 4 and logged == [1] * 4
    # with ppo.overlap the rollout shares the cores with the update: 0 means 1
    per_rollout, _, _ = _rollout_threads_seen({"num_threads": 0}, ppo={"overlap": True})
    assert all(s == {1} for s in per_rollout)


def test_importing_riskloco_caps_openmp_spin_before_torch_loads():
    """GOMP_SPINCOUNT is set by `import riskloco` in a fresh interpreter (before torch loads
    libgomp), and a user's own setting is kept."""
    import os
    import subprocess
    import sys

    code = "import os, riskloco, torch; print(os.environ.get('GOMP_SPINCOUNT'))"
    env = {k: v for k, v in os.environ.items() if k not in ("GOMP_SPINCOUNT", "OMP_WAIT_POLICY")}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert out.stdout.strip() == "1000", out.stderr
    env["GOMP_SPINCOUNT"] = "5"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert out.stdout.strip() == "5", out.stderr
    env.pop("GOMP_SPINCOUNT")
    env["OMP_WAIT_POLICY"] = "ACTIVE"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert out.stdout.strip() == "None", out.stderr
