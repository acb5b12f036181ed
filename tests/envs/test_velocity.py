"""The Go2 velocity-tracking MDP on its own terms: shapes, rewards at known states,
randomisation ranges, time-outs vs terminations, determinism, bad input."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
import torch

from riskloco.envs.config import VelocityEnvConfig
from riskloco.envs.mdp import rewards as R
from riskloco.envs.mdp.observations import OBS_DIM, obs_slices
from riskloco.envs.velocity import VelocityEnv


def make(n=8, **kw) -> VelocityEnv:
    return VelocityEnv(VelocityEnvConfig(num_envs=n, **kw))


def test_shapes_and_dtypes():
    env = make(4)
    obs, critic, info = env.reset()
    assert obs.shape == (4, 48) and critic.shape == (4, 48) and OBS_DIM == 48
    obs, critic, rew, term, trunc, info = env.step(torch.zeros(4, 12))
    assert obs.dtype == torch.float32 and rew.shape == (4,)
    assert term.dtype == torch.bool and trunc.dtype == torch.bool
    assert info["final_critic_obs"].shape == (4, 48)
    assert isinstance(info["log"], dict)


def test_noise_only_on_actor_obs_and_within_table_ranges():
    env = make(64)
    obs, critic, _ = env.reset()
    d = (obs - critic).abs()
    sl = obs_slices()
    assert d[:, sl["base_lin_vel"]].max() <= 0.1 + 1e-6
    assert d[:, sl["base_ang_vel"]].max() <= 0.2 + 1e-6
    assert d[:, sl["projected_gravity"]].max() <= 0.05 + 1e-6
    assert d[:, sl["joint_pos"]].max() <= 0.01 + 1e-6
    assert d[:, sl["joint_vel"]].max() <= 1.5 + 1e-6
    assert d[:, sl["joint_vel"]].max() > 0.5  # noise is really there
    assert d[:, sl["velocity_command"]].max() == 0.0


def test_standing_robot_zero_command_tracks_perfectly():
    env = make(2)
    env.reset()
    # a robot at rest and a zero command: tracking terms at their maximum (1)
    env.commands_mgr.commands.zero_()
    env.frame.base_lin_vel_b.zero_()
    env.frame.base_ang_vel_b.zero_()
    assert torch.allclose(R.track_lin_vel_xy(env, sigma=0.25), torch.ones(2))
    assert torch.allclose(R.track_ang_vel_z(env, sigma=0.25), torch.ones(2))
    # a 0.5 m/s error on x: exp(-0.25 / 0.25) = e^-1
    env.frame.base_lin_vel_b[:, 0] = 0.5
    assert torch.allclose(R.track_lin_vel_xy(env, sigma=0.25), torch.full((2,), math.exp(-1.0)))


def test_action_rate_is_a_difference():
    env = make(2)
    env.reset()
    env.actions = torch.ones(2, 12)
    env.last_actions = torch.ones(2, 12)
    assert torch.all(R.action_rate_l2(env) == 0)
    env.last_actions = torch.zeros(2, 12)
    assert torch.allclose(R.action_rate_l2(env), torch.full((2,), 12.0))


def test_feet_air_time_paid_on_first_contact_only_when_moving():
    env = make(2)
    env.reset()
    env.feet_last_air_time = torch.tensor([[0.7, 0.0, 0.0, 0.0], [0.7, 0.0, 0.0, 0.0]])
    env.feet_first_contact = torch.tensor([[1.0, 0, 0, 0], [1.0, 0, 0, 0]])
    env.commands_mgr.commands[:] = torch.tensor([[1.0, 0, 0], [0.0, 0, 0]])
    v = R.feet_air_time(env, threshold=0.5, min_command=0.1)
    assert torch.allclose(v, torch.tensor([0.2, 0.0]))


def test_flipped_robot_terminates():
    env = make(2)
    env.reset()
    ids = torch.tensor([0])
    qpos = torch.zeros(1, 19)
    qpos[0, 2] = 0.3
    qpos[0, 3:7] = torch.tensor([0.0, 1.0, 0.0, 0.0])  # upside down
    qpos[0, 7:] = env.default_joint_pos
    env.sim.reset_worlds(ids, qpos, torch.zeros(1, 18))
    _, _, _, term, trunc, info = env.step(torch.zeros(2, 12))
    assert bool(term[0]) and not bool(trunc[0])
    assert "episode" in info and bool(info["episode"]["terminated"][0])


def test_timeout_is_truncation_not_termination():
    cfg = VelocityEnvConfig(num_envs=4, episode_length_s=0.1)  # 5 control steps
    env = VelocityEnv(cfg)
    env.reset()
    for _k in range(5):
        _, _, _, term, trunc, info = env.step(torch.zeros(4, 12))
    assert trunc.all() and not term.any()
    assert torch.all(info["episode"]["length"] == 5)
    # after the auto-reset the counters restart
    assert torch.all(env.episode_step == 0)


def test_randomised_gains_in_range_and_differ_between_worlds():
    env = make(64)
    env.reset()
    kp, kd = env.kp[:, 0], env.kd[:, 0]
    assert kp.min() >= 22.0 and kp.max() <= 27.0 and kp.std() > 0.5
    assert kd.min() >= 0.3 and kd.max() <= 0.7 and kd.std() > 0.05


def test_same_seed_same_trajectory_different_seed_differs():
    def run(seed):
        env = VelocityEnv(VelocityEnvConfig(num_envs=4, seed=seed))
        env.reset()
        g = torch.Generator().manual_seed(123)
        out = []
        for _ in range(10):
            obs, _, rew, *_ = env.step(torch.randn(4, 12, generator=g) * 0.5)
            out.append(torch.cat([obs, rew[:, None]], 1))
        return torch.stack(out)

    a, b, c = run(1), run(1), run(2)
    assert torch.equal(a, b)
    assert not torch.allclose(a, c)


def test_commands_resample_and_curriculum_level():
    env = make(256)
    env.reset()
    lvl = env.commands_mgr.level
    assert lvl == pytest.approx(0.3)
    c = env.commands
    assert c.abs().max() <= lvl + 1e-6
    env.commands_mgr.update_curriculum(0.9)
    assert env.commands_mgr.level == pytest.approx(0.4)
    env.commands_mgr.update_curriculum(0.1)
    assert env.commands_mgr.level == pytest.approx(0.4)


@pytest.mark.parametrize(
    "kw, match",
    [
        ({"num_envs": 0}, "num_envs"),
        ({"scenario": "lava"}, "valid scenarios"),
        ({"episode_length_s": -1.0}, "episode_length_s"),
    ],
)
def test_bad_config_raises(kw, match):
    with pytest.raises(ValueError, match=match):
        VelocityEnv(VelocityEnvConfig(**kw))


def test_bad_gain_range_raises():
    """By construction: the config refuses the range before any env is built."""
    cfg = VelocityEnvConfig(num_envs=2)
    with pytest.raises(ValueError, match="kp_range"):
        replace(cfg, randomization=replace(cfg.randomization, kp_range=(-5.0, 10.0)))


def test_diverged_world_is_reset_and_counted():
    env = make(3)
    env.reset()
    # blow one world up: absurd velocity
    f = env.sim.frame()
    qpos = torch.cat([f.base_pos_w[1:2], f.base_quat_w[1:2], f.joint_pos[1:2]], 1)
    qvel = torch.zeros(1, 18)
    qvel[0, :3] = 1e6
    env.sim.reset_worlds(torch.tensor([1]), qpos, qvel)
    _, _, rew, term, _, info = env.step(torch.zeros(3, 12))
    assert bool(term[1])
    assert info["log"]["env/diverged_total"] >= 1
    assert torch.isfinite(rew).all()


def test_gymnasium_adapter():
    import gymnasium

    import riskloco  # noqa: F401  (registers the id)

    venv = gymnasium.make_vec("riskloco/Go2Velocity-v0", num_envs=3)
    obs, info = venv.reset(seed=0)
    assert obs.shape == (3, 48) and obs.dtype == np.float32
    assert venv.single_action_space.shape == (12,)
    obs, rew, term, trunc, info = venv.step(np.zeros((3, 12), np.float32))
    assert rew.shape == (3,) and term.dtype == bool
    venv.close()


def test_curriculum_rises_only_on_good_tracking():
    cfg = VelocityEnvConfig(num_envs=16, episode_length_s=0.2)
    env = VelocityEnv(cfg)
    env.reset()
    # a robot standing still under 0.3 m/s commands tracks badly: the level stays
    for _ in range(120):
        env.step(torch.zeros(16, 12))
    assert env.commands_mgr.level == pytest.approx(0.3)
    # zero commands are tracked (almost) perfectly by standing still: the level rises
    env = VelocityEnv(cfg)
    env.commands_mgr.low = env.commands_mgr.low * 0
    env.commands_mgr.high = env.commands_mgr.high * 0
    env.reset()
    for _ in range(120):
        env.step(torch.zeros(16, 12))
    assert env.commands_mgr.level == pytest.approx(0.4)


def test_reward_scores_the_command_the_policy_saw():
    """A command resampled in a step must not be scored by that step's reward: with a
    resample every step, the tracking reward of step t uses the command of obs t."""
    from riskloco.envs.config import CommandsConfig

    env = make(16, commands=CommandsConfig(resample_s=0.02, curriculum=False))
    obs, _, _ = env.reset()
    sl = obs_slices()["velocity_command"]
    w = env.cfg.rewards.track_lin_vel_xy * env.control_dt
    prev = torch.zeros(16)
    for _ in range(3):
        seen = obs[:, sl].clone()  # commands carry no noise
        obs, _, _, term, trunc, _ = env.step(torch.zeros(16, 12))
        assert not torch.equal(obs[:, sl], seen)  # it did resample
        live = ~(term | trunc)
        v = env.frame.base_lin_vel_b[:, :2]
        expect = w * torch.exp(-torch.sum((seen[:, :2] - v) ** 2, dim=1) / 0.25)
        got = env.episode_sums["track_lin_vel_xy"].clone()
        assert torch.allclose((got - prev)[live], expect[live], atol=1e-6)
        prev = got


def test_final_obs_is_the_actors_observation():
    """info['final_obs'] (and gymnasium's final_obs) is the noisy actor observation of the
    state an episode ended in; final_critic_obs is the noise-free one of the same state."""
    from riskloco.envs.gym_vec import Go2VectorEnv

    cfg = VelocityEnvConfig(num_envs=4, episode_length_s=0.06)  # 3 control steps
    venv = Go2VectorEnv(num_envs=4, cfg=cfg)
    venv.reset(seed=0)
    for _ in range(3):
        obs, _, term, trunc, infos = venv.step(np.zeros((4, 12), np.float32))
    assert trunc.all() and infos["_final_obs"].all()
    fin, fin_c = infos["final_obs"], infos["final_critic_obs"]
    d = np.abs(fin - fin_c)
    sl = obs_slices()
    assert d[:, sl["joint_vel"]].max() > 0.1  # the actor's noise is there
    assert d[:, sl["joint_vel"]].max() <= 1.5 + 1e-5
    # the state is the ended one, not the new episode's: the joint velocities differ
    assert not np.allclose(fin_c[:, sl["joint_vel"]], infos["critic_obs"][:, sl["joint_vel"]])


def test_state_dict_resumes_the_random_stream_and_curriculum():
    """A fresh env loaded with another's state_dict continues exactly as that env does after
    a reset: same initial states, commands, noise; same curriculum level and tally."""
    a = make(8)
    a.reset()
    g = torch.Generator().manual_seed(0)
    for _ in range(30):
        a.step(torch.randn(8, 12, generator=g) * 0.3)
    a.commands_mgr.level = 0.7
    a.curriculum_state = {"sum": 3.5, "n": 5}
    state = a.state_dict()
    b = make(8)
    b.load_state_dict(state)
    assert b.commands_mgr.level == 0.7 and b.curriculum_state == {"sum": 3.5, "n": 5}
    assert b.total_steps == a.total_steps
    oa, _, _ = a.reset()
    ob, _, _ = b.reset()
    assert torch.equal(oa, ob)
    for _ in range(5):
        act = torch.randn(8, 12, generator=g) * 0.3
        ra = a.step(act)
        rb = b.step(act)
        assert torch.equal(ra[0], rb[0]) and torch.equal(ra[2], rb[2])
    # a fresh env without the state draws a different stream
    c = make(8)
    oc, _, _ = c.reset()
    assert not torch.equal(oc, oa)


def test_reward_terms_are_declared_once():
    """Every term is a RewardsConfig field declared with reward(); its function is found by
    that name, every public function of the rewards module is a declared term, and a new
    weight reaches the step reward."""
    import inspect
    from dataclasses import fields

    from riskloco.envs.config import REWARD_TERM_NAMES, RewardsConfig
    from riskloco.envs.mdp.terms import reward_terms

    declared = [f.name for f in fields(RewardsConfig) if f.metadata.get("reward")]
    assert tuple(declared) == REWARD_TERM_NAMES and len(declared) == 9
    funcs = {n for n, f in inspect.getmembers(R, inspect.isfunction) if f.__module__ == R.__name__}
    assert funcs == set(declared)
    terms = {t.name: t for t in reward_terms(RewardsConfig(tracking_sigma=0.5))}
    assert terms["track_lin_vel_xy"].params == {"sigma": 0.5}
    assert terms["feet_air_time"].params == {"threshold": 0.5, "min_command": 0.1}
    # only the weight changes between two envs: the tracking share of the reward doubles
    env = make(4, rewards=RewardsConfig(clip_negative_total=False))
    env.reset()
    env.step(torch.zeros(4, 12))
    env2 = make(4, rewards=RewardsConfig(clip_negative_total=False, track_lin_vel_xy=3.0))
    env2.reset()
    env2.step(torch.zeros(4, 12))
    a, b = env.episode_sums["track_lin_vel_xy"], env2.episode_sums["track_lin_vel_xy"]
    assert torch.allclose(b, 2 * a)


def test_terminations_are_declared_terms_with_a_time_out_flag():
    from riskloco.envs.mdp import terminations as T

    env = make(2)
    terms = {t.name: t for t in env.terminations.terms}
    assert set(terms) == {"base_contact", "bad_orientation", "base_too_low", "diverged", "time_out"}
    assert [n for n, t in terms.items() if t.time_out] == ["time_out"]
    assert terms["bad_orientation"].params == {"max_tilt_rad": 1.0}
    # base_contact off in the config: the term is declared but not evaluated
    off = VelocityEnv(
        VelocityEnvConfig(
            num_envs=2, terminations=replace(env.cfg.terminations, base_contact=False)
        )
    )
    assert "base_contact" not in {t.name for t in off.terminations.terms}
    assert T.time_out(env, max_steps=0).all()


def test_events_are_declared_with_modes():
    from riskloco.envs.mdp import events as E

    env = VelocityEnv(VelocityEnvConfig(num_envs=2, scenario="push+friction+mass"))
    modes = {t.name: t.mode for t in env.events.terms}
    assert modes == {
        "randomize_friction": "startup",
        "add_trunk_mass": "startup",
        "reset_robot_state": "reset",
        "randomize_pd_gains": "reset",
        "push_by_setting_velocity": "interval",
    }
    assert env.events.period["push_by_setting_velocity"] == 250
    nominal = {t.name for t in make(2).events.terms}
    assert nominal == {"reset_robot_state", "randomize_pd_gains"}
    with pytest.raises(ValueError, match="interval_s"):
        from riskloco.envs.mdp.terms import EventTerm

        EventTerm(E.push_by_setting_velocity, "interval")


def test_info_walk_is_the_steps_speed_and_tracking_error():
    """``info["walk"]`` [N, 2]: the planar speed the step ended at and its distance to the
    command the step was scored against (a command resampled by the step applies later)."""
    env = make(8)
    env.reset()
    for _ in range(5):
        cmd = env.commands[:, :2].clone()
        *_, info = env.step(torch.zeros(8, 12))
        v = env.frame.base_lin_vel_b[:, :2]
        walk = info["walk"]
        assert walk.shape == (8, 2)
        assert torch.allclose(walk[:, 0], torch.norm(v, dim=1))
        assert torch.allclose(walk[:, 1], torch.norm(cmd - v, dim=1), atol=1e-6)
