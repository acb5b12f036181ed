"""--ppo.overlap: the update of one rollout runs in a worker thread while the next rollout is
collected by a snapshot of the policy from before that update."""

from __future__ import annotations

import copy
import csv
import math

import pytest
import torch

from riskloco.rl.algorithms.base import gaussian_kl_mean
from riskloco.rl.checkpoint import load_checkpoint
from riskloco.rl.config import OVERLAP_ALGORITHMS
from riskloco.rl.logger import TrainLogger
from riskloco.rl.losses import Minibatch
from riskloco.rl.overlap import OverlapRunner
from riskloco.rl.runner import Runner, make_runner
from riskloco.rl.storage import NonFiniteError

from .conftest import SignalAt, assert_learns_tiny_reach, params_vector, small_cfg, tiny_env

ON = {"overlap": True}


@pytest.mark.parametrize("algo", OVERLAP_ALGORITHMS)
def test_every_row_holds_its_own_update_and_the_run_ends_drained(tmp_path, algo):
    cfg = small_cfg(algo, iters=5, ppo=ON, runner={"save_interval": 100})
    r = make_runner(tiny_env(cfg), cfg, tmp_path / "run")
    r.learn()
    assert r.iteration == 5 and r._inflight is None and r._pool is None
    assert [h["perf/steps_per_s"] > 0 for h in r.history] == [True] * 5
    with open(tmp_path / "run" / "metrics.csv") as f:
        rows = list(csv.DictReader(f))
    assert [int(row["iteration"]) for row in rows] == [1, 2, 3, 4, 5]
    for row in rows:  # every row has its update's monitor (the rollout's D~) and timing
        assert math.isfinite(float(row["dtilde_cvar_0.05"])), row
        assert float(row["steps_per_s"]) > 0, row
    for h in r.history:  # and its update's losses
        assert math.isfinite(h["loss/surrogate"]) and math.isfinite(h["policy/kl"]), h
        assert h["perf/update_s"] > 0
    ck = load_checkpoint(tmp_path / "run" / "checkpoints" / "last.pt")
    assert ck["iteration"] == 5
    assert torch.equal(ck["model"]["log_std"], r.model.log_std.detach())


@pytest.mark.parametrize("algo", ["capped-ppo", "cppo"])
def test_algorithms_whose_rollout_and_update_share_state_are_refused(algo):
    cfg = small_cfg(algo, ppo=ON)
    with pytest.raises(ValueError, match=r"--ppo.overlap.*ppo, cvar-ppo, dppo"):
        cfg.validate()


def test_the_rollout_is_collected_by_the_policy_from_before_the_running_update():
    cfg = small_cfg("ppo", iters=10, ppo=ON)
    r = make_runner(tiny_env(cfg), cfg, None)
    log = TrainLogger(None, False, False, 0, 10)
    before = copy.deepcopy(r.model)  # theta_0
    r.iterate(log, drain=False)  # rollout 0 by theta_0; update 0 handed to the worker
    r.iterate(log, drain=False)  # rollout 1 while update 0 runs; then theta_1, update 1 handed
    after_first = copy.deepcopy(r.algo.behaviour)  # theta_1: the snapshot refreshed
    future, _ = r._inflight
    future.result()  # update 1 done: rollout 1's buffer is back in the spare slot
    ro = r.algo._spare.data
    obs = ro.obs.reshape(-1, ro.obs.shape[-1])
    means = ro.means.reshape(obs.shape[0], -1)
    with torch.no_grad():
        assert torch.allclose(means, before.actor(obs), atol=1e-6)
        assert not torch.allclose(means, after_first.actor(obs), atol=1e-3)
    assert not torch.equal(params_vector(before), params_vector(after_first))
    r.finish_update(log)
    assert torch.equal(params_vector(r.algo.behaviour), params_vector(r.model))
    assert len(r.history) == 2


def test_overlap_changes_learning_and_a_resume_equals_the_uninterrupted_run(tmp_path):
    base = small_cfg("cvar-ppo", iters=6, runner={"save_interval": 3, "log_dir": str(tmp_path)})
    cfg = small_cfg(
        "cvar-ppo", iters=6, ppo=ON, runner={"save_interval": 3, "log_dir": str(tmp_path)}
    )
    plain = make_runner(tiny_env(base), base, None)
    plain.learn()
    full = make_runner(tiny_env(cfg), cfg, tmp_path / "full")
    full.learn()
    assert not torch.equal(params_vector(plain.model), params_vector(full.model))
    half = make_runner(tiny_env(cfg), cfg, tmp_path / "split")
    half.learn(3)
    torch.manual_seed(1234)  # garbage the global RNG: resume must restore both streams
    resumed = make_runner(tiny_env(cfg), cfg, tmp_path / "split")
    resumed.load(tmp_path / "split" / "checkpoints" / "ckpt_000003.pt")
    resumed.learn()
    assert resumed.iteration == 6
    assert torch.equal(params_vector(full.model), params_vector(resumed.model))
    assert full.algo.lr == resumed.algo.lr
    assert full.algo.algo_state() == resumed.algo.algo_state()


def test_an_error_in_the_update_thread_reaches_the_caller_and_leaves_no_worker(tmp_path):
    cfg = small_cfg("ppo", iters=10, ppo=ON, runner={"save_interval": 100})
    r = make_runner(tiny_env(cfg), cfg, tmp_path / "run")
    update = r.algo.update
    calls = []

    def failing(iteration, job=None):
        calls.append(iteration)
        if iteration == 2:
            raise NonFiniteError("non-finite loss at iteration 2")
        return update(iteration, job)

    r.algo.update = failing
    with pytest.raises(NonFiniteError, match="last good checkpoint"):
        r.learn()
    assert r._pool is None and r._inflight is None
    assert 2 in calls and len(r.history) == 2  # the rows of updates 0 and 1 were written


def test_ctrl_c_drains_the_update_in_flight_before_saving(tmp_path):
    cfg = small_cfg("ppo", iters=50, ppo=ON, runner={"save_interval": 100})
    r = make_runner(SignalAt(tiny_env(cfg), k=8 + 3), cfg, tmp_path / "run")  # inside iteration 2
    with pytest.raises(KeyboardInterrupt):
        r.learn()
    ck = load_checkpoint(tmp_path / "run" / "checkpoints" / "last.pt")
    assert ck["iteration"] == 2 == r.iteration == len(r.history)
    assert torch.equal(ck["model"]["log_std"], r.model.log_std.detach())
    assert r._pool is None


def test_overlap_ppo_learns_the_tiny_reach():
    cfg = small_cfg("ppo", num_envs=64, iters=60, num_steps=16, ppo=ON)  # the lag: 60, not 40
    assert_learns_tiny_reach(cfg)


def test_the_lr_schedules_kl_is_measured_from_kl_means_where_set():
    z = torch.zeros(4, 2)
    mb = Minibatch(
        obs=z,
        critic_obs=z,
        actions=z,
        old_log_probs=torch.zeros(4),
        old_means=torch.ones(4, 2),
        advantages=torch.zeros(4),
        returns=torch.zeros(4),
        old_value_out=torch.zeros(4, 1),
    )
    log_std = torch.zeros(2)
    assert gaussian_kl_mean(mb, log_std, z, log_std) == pytest.approx(1.0)  # 2 dims x 1/2
    start = Minibatch(**{**mb.__dict__, "kl_means": z})
    assert gaussian_kl_mean(start, log_std, z, log_std) == 0.0


def test_overlap_is_a_subclass_outside_the_main_loop():
    """The plain runner refuses ppo.overlap (naming the runner that runs it); make_runner
    picks the overlapped runner for it and the plain one otherwise."""
    cfg = small_cfg("ppo", iters=1, ppo=ON)
    with pytest.raises(ValueError, match="OverlapRunner.*make_runner"):
        Runner(tiny_env(cfg), cfg, None)
    assert type(make_runner(tiny_env(cfg), cfg, None)) is OverlapRunner
    plain = small_cfg("ppo", iters=1)
    r = make_runner(tiny_env(plain), plain, None)
    assert type(r) is Runner and not r.algo.overlapped
