"""The commands that build their own env follow the policy's robot: a Go1 checkpoint is
selected, walked through the hardware scenes, measured against nominal and played on the
Go1, and arms of two robots in one bandit are refused by name."""

from __future__ import annotations

import pytest

import riskloco.envs.velocity as velocity
from riskloco.rl.checkpoint import load_policy
from riskloco.studies.core.policies import policy_env_config, shared_env_config


@pytest.fixture
def robots_built(monkeypatch):
    """The robot of every VelocityEnv built while the test runs."""
    seen: list[str] = []
    real = velocity.VelocityEnv

    class Recording(real):
        def __init__(self, cfg=None, **kw):
            super().__init__(cfg, **kw)
            seen.append(self.cfg.robot)

    monkeypatch.setattr(velocity, "VelocityEnv", Recording)
    return seen


def test_shared_env_config_is_the_arms_task_and_refuses_two_robots(go1_pair, family):
    go1 = [load_policy(p) for p in go1_pair]
    assert shared_env_config(go1).robot == "go1"
    assert shared_env_config([load_policy(family["ppo"])]).robot == "go2"
    with pytest.raises(ValueError, match=r"different robot tasks .*Go1Velocity.*Go2Velocity"):
        shared_env_config([*go1, load_policy(family["ppo"])])


def test_select_runs_go1_arms_on_the_go1(go1_pair, tmp_path, robots_built):
    from riskloco.studies.bandit_select import run_select

    res = run_select(
        go1_pair, "flat", block_steps=5, total_steps=10, worlds=2, calibration_steps=5,
        out=tmp_path, progress=False,
    )  # fmt: skip
    assert res["path"].is_file()
    assert robots_built and set(robots_built) == {"go1"}


def test_hardware_scene_effect_and_play_follow_the_policy(go1_pair, robots_built):
    from riskloco.play import play_trajectory
    from riskloco.studies.core.effect import scenario_effects
    from riskloco.studies.hardware import TASKS, run_task

    pol = load_policy(go1_pair[0])
    assert policy_env_config(pol).robot == "go1"
    run_task(pol, TASKS["flat"], trials=2, variant="fast", seed=0)
    scenario_effects(pol, ["push"], num_envs=2, num_steps=4, episode_steps=2, progress=False)
    _, qpos = play_trajectory(str(go1_pair[0]), seconds=0.1)
    assert qpos.shape[1] == 19
    assert robots_built and set(robots_built) == {"go1"}
