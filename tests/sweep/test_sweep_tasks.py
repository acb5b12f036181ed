"""``riskloco sweep --env`` takes any task with an env config, by short name or id."""

from __future__ import annotations

import riskloco.sweep as sweep_mod
from riskloco.commands import sweep


def test_sweep_builds_the_named_tasks_config(tmp_path, monkeypatch):
    seen = {}

    def fake_run_sweep(base, trials, root, **kw):
        seen["base"], seen["trials"] = base, trials
        return {str(i): {"status": "done"} for i, _ in enumerate(trials)}

    monkeypatch.setattr(sweep_mod, "run_sweep", fake_run_sweep)
    for env, robot, threads in (("go1", "go1", 0), ("riskloco/Tiny-v0", None, 1)):
        sweep(algos="ppo", seeds=1, steps=1000, num_envs=8, root=str(tmp_path / env[-5:]), env=env)
        cfg = seen["base"].env
        assert getattr(type(cfg), "robot", None) == robot and cfg.num_envs == 8
        assert seen["base"].runner.num_threads == threads
