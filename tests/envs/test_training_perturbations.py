"""The training-time perturbations of issue #21 (riskloco.envs.config.TRAINING_PERTURBATIONS):
each strictly milder than the evaluation world of its kind (docs/risk.md, side by side), and
they act in the env (pushes scheduled, commands delayed, friction drawn per world)."""

from __future__ import annotations

from dataclasses import replace

import pytest
import torch

from riskloco.envs.config import TRAINING_PERTURBATIONS, PerturbationConfig, VelocityEnvConfig
from riskloco.envs.scenarios import SCENARIOS

NOMINAL_FOOT_FRICTION = 0.8


def _eval(name: str) -> PerturbationConfig:
    return SCENARIOS[name](VelocityEnvConfig()).perturbations


def test_each_training_perturbation_is_strictly_inside_its_evaluation_world():
    t = TRAINING_PERTURBATIONS
    push, delay, fric = _eval("push"), _eval("delay"), _eval("friction")
    # pushes: at most half the push world's velocity, never in the first second (the spawn)
    assert 0.0 < t.push_velocity <= 0.5 * push.push_velocity and t.push_interval_s > 0
    assert t.push_first_s[0] >= 1.0
    # delay: shorter than the delay world's
    assert 0.0 < t.action_delay_s < delay.action_delay_s
    # friction: its lowest value strictly inside the friction world's range, the nominal
    # coefficient inside the training range
    lo, hi = fric.friction_range
    assert lo < t.friction_range[0] < hi
    assert t.friction_range[0] <= NOMINAL_FOOT_FRICTION <= t.friction_range[1]
    # nothing else is perturbed: the remaining fields are the defaults (all off)
    off = PerturbationConfig()
    for f in ("brownian_drift", "brownian_sigma", "jitter_prob", "kp_range", "kd_range"):
        assert getattr(t, f) == getattr(off, f), f


def test_training_perturbations_act_in_the_env():
    from riskloco.envs.velocity import VelocityEnv

    env = VelocityEnv(replace(VelocityEnvConfig(num_envs=8), perturbations=TRAINING_PERTURBATIONS))
    try:
        assert env.action_delay is not None and env.action_delay.delay == 4  # 0.02 s at 5 ms
        assert env.friction is not None
        mu = env.friction.flatten().tolist()
        assert all(0.5 <= m <= 1.0 for m in mu) and len(set(mu)) > 1  # drawn per world
        assert env.push_steps == pytest.approx(4.0 / env.cfg.control_dt)
    finally:
        env.close()


# -- the 'robust' distribution of issue 31: it holds the nominal world -----------------------


def test_robust_distribution_holds_nominal_and_stays_inside_each_world():
    from riskloco.envs.config import ROBUST_TRAINING_PERTURBATIONS as r

    push, delay, fric = _eval("push"), _eval("delay"), _eval("friction")
    # delay: a range from 0 (the nominal worlds' delay) to below the delay world's
    assert r.action_delay_s == 0.0 and 0.0 < r.action_delay_max_s < delay.action_delay_s
    # pushes: milder than the push world's, at random intervals, never in the first second
    assert 0.0 < r.push_velocity < push.push_velocity
    assert 0.0 < r.push_interval_s < r.push_interval_max_s and r.push_first_s[0] >= 1.0
    lo, hi = fric.friction_range
    assert lo < r.friction_range[0] < hi
    assert r.friction_range[0] <= NOMINAL_FOOT_FRICTION <= r.friction_range[1]
    # the scenario of the same name is this block on top of the config
    cfg = SCENARIOS["robust"](VelocityEnvConfig())
    assert cfg.perturbations == r


def test_robust_delay_is_drawn_per_episode_and_applied_per_world():
    """Each world's delay is a whole number of physics steps in [0, 6] (0.03 s at 5 ms), drawn
    again at each reset, and world i's substep j applies the target of delays[i] substeps
    ago (0 delay: this control step's target at once)."""
    from riskloco.envs.perturbations import ActionDelay

    gen = torch.Generator().manual_seed(0)
    d = ActionDelay(
        num_envs=64, num_joints=1, delay_substeps=0, decimation=4, max_delay_substeps=6, gen=gen
    )
    d.reset(torch.arange(64))
    first = d.delays.clone()
    assert first.min() >= 0 and first.max() <= 6 and len(set(first.tolist())) == 7
    # feed targets 0, 1, 2, ...: the applied substep row is the target index of that time
    outs = [d(torch.full((64, 1), float(k))) for k in range(4)]
    applied = torch.cat(outs, dim=1)[..., 0]  # [64, 16] substeps
    sub = torch.arange(16)
    for i in range(64):
        src = torch.clamp(sub - first[i], min=0) // 4  # the control step whose target is due
        assert torch.equal(applied[i], src.float()), (i, first[i])
    d.reset(torch.arange(32))
    assert not torch.equal(d.delays[:32], first[:32])  # drawn again
    assert torch.equal(d.delays[32:], first[32:])  # the others keep theirs


def test_robust_pushes_come_at_random_intervals_in_the_env():
    from riskloco.envs.config import ROBUST_TRAINING_PERTURBATIONS
    from riskloco.envs.velocity import VelocityEnv

    env = VelocityEnv(
        replace(VelocityEnvConfig(num_envs=16), perturbations=ROBUST_TRAINING_PERTURBATIONS)
    )
    try:
        assert env.action_delay is not None and env.action_delay.delay == 6
        mgr = env.events
        name = "push_by_setting_velocity"
        assert mgr.period[name] == 150 and mgr.period_max[name] == 400  # 3 s and 8 s at 50 Hz
        env.reset()
        timers = []
        for _ in range(3):  # three pushes' worth of intervals, read right after each push
            mgr.timers[name][:] = 1
            env.step(torch.zeros(16, 12))
            timers.append(mgr.timers[name].clone())
        t = torch.cat(timers)
        assert t.min() >= 150 and t.max() <= 400 and len(set(t.tolist())) > 10
    finally:
        env.close()


def test_a_range_below_its_lower_end_is_refused():
    with pytest.raises(ValueError, match="action_delay_max_s must be at least"):
        PerturbationConfig(action_delay_s=0.02, action_delay_max_s=0.01)
    with pytest.raises(ValueError, match="push_interval_max_s needs"):
        PerturbationConfig(push_interval_max_s=3.0)
