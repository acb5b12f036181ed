"""The task registry: every entry resolves, the tables that used to be written by hand are
derived from it, and a task's worlds and training distributions are the ones it names."""

from dataclasses import replace

import pytest
import tyro

from riskloco.envs import make_env
from riskloco.envs.config import TRAINING_PERTURBATIONS, Go2EnvConfig, RobotEnvConfig
from riskloco.envs.tasks import (
    GO1_ENV_ID,
    GO2_ENV_ID,
    TINY_ENV_ID,
    get_task,
    policy_task,
    register_task,
    task_ids,
    task_of,
    tasks,
    train_dist_names,
)
from riskloco.envs.tiny import TinyEnvConfig
from riskloco.rl.config import (
    ENV_CONFIGS,
    ENV_SUBCOMMANDS,
    TrainConfig,
    config_from_dict,
    config_to_dict,
    env_config,
    warmup_iters,
)


def test_every_task_resolves():
    for t in tasks():
        cls = t.config_class
        if cls is None:
            continue
        assert cls.id == t.id and task_of(cls()) is t
        for name in t.world_names():
            assert t.world_config(cls(), name) != cls() or name == "nominal"
        for dist in t.train_dists[1:]:
            assert t.train_config(cls(), dist) != cls()
    assert {GO2_ENV_ID, GO1_ENV_ID, TINY_ENV_ID, "riskloco/RiskChoice-v0"} <= set(task_ids())


def test_the_tables_are_the_registry():
    named = [t for t in tasks() if t.config_class is not None]
    assert ENV_CONFIGS == {t.id: t.config_class for t in named}
    assert [ENV_SUBCOMMANDS[t.config_class] for t in named] == [t.name for t in named]
    assert ENV_CONFIGS[GO2_ENV_ID] is Go2EnvConfig
    assert train_dist_names() == ("nominal", "perturbed", "robust")


def test_robot_tasks_worlds_and_distributions():
    go2 = get_task(GO2_ENV_ID)
    assert len(go2.world_names()) == 8 and go2.robot == "go2"
    assert go2.world_config(Go2EnvConfig(), "push").scenario == "push"
    perturbed = go2.train_config(Go2EnvConfig(), "perturbed")
    assert perturbed.perturbations == TRAINING_PERTURBATIONS
    assert go2.train_config(Go2EnvConfig(), "nominal") == Go2EnvConfig()
    with pytest.raises(ValueError, match="no evaluation world 'moon'.*brownian"):
        go2.world_config(Go2EnvConfig(), "moon")
    with pytest.raises(ValueError, match="no training distribution 'harsh'.*nominal, perturbed"):
        go2.train_config(Go2EnvConfig(), "harsh")
    go1 = get_task(GO1_ENV_ID)
    assert go1.world_names() == go2.world_names() and go1.robot == "go1"


def test_tiny_worlds_scale_their_field():
    tiny = get_task(TINY_ENV_ID)
    base = TinyEnvConfig(step_size=0.2, arena=4.0)
    assert tiny.world_config(base, "weak actuator") == replace(base, step_size=0.1)
    assert tiny.world_config(base, "small arena") == replace(base, arena=3.0)
    assert tiny.train_config(base, "perturbed").step_size == pytest.approx(0.16)


def test_register_task_refuses_a_clash_and_an_incomplete_entry():
    with pytest.raises(ValueError, match="clashes with 'riskloco/Tiny-v0'"):
        register_task("riskloco/Other-v0", env_cfg=None, build=lambda **k: None, name="tiny")
    with pytest.raises(ValueError, match="a builder, or a robot"):
        register_task("riskloco/Nothing-v0", env_cfg=None, build=None, name="nothing")
    with pytest.raises(KeyError, match="no task 'riskloco/Nope-v0'"):
        get_task("riskloco/Nope-v0")


def test_go1_config_is_the_robots():
    cls = get_task(GO1_ENV_ID).config_class
    assert cls.__name__ == "Go1EnvConfig" and issubclass(cls, RobotEnvConfig)
    assert not issubclass(cls, Go2EnvConfig) and cls.robot == "go1"
    from riskloco.robots import get_robot

    assert cls().sim.motor == get_robot("go1").motor != Go2EnvConfig().sim.motor
    # the rest of the MDP is the Go2's
    assert replace(cls().sim, motor=Go2EnvConfig().sim.motor) == Go2EnvConfig().sim
    assert cls().rewards == Go2EnvConfig().rewards


def test_train_takes_a_task_id_and_a_checkpoint_reads_it_back():
    from riskloco.commands import task_argv

    argv = task_argv([GO1_ENV_ID, "--env.num-envs", "8"])
    assert argv[0] == "env:go1"
    # a gymnasium id's value is left alone (env:gym refuses a riskloco id itself)
    assert task_argv(["env:gym", "--env.id", TINY_ENV_ID]) == ["env:gym", "--env.id", TINY_ENV_ID]
    cfg = tyro.cli(TrainConfig, args=argv, config=(tyro.conf.CascadeSubcommandArgs,))
    assert cfg.env.id == GO1_ENV_ID and cfg.env.num_envs == 8 and cfg.env.robot == "go1"
    cfg.validate()
    back = config_from_dict(config_to_dict(cfg))
    assert back == cfg and type(back.env) is type(cfg.env)
    assert warmup_iters(cfg) == warmup_iters(TrainConfig())  # a robot task's default
    assert env_config(GO1_ENV_ID, num_envs=4) == get_task(GO1_ENV_ID).config(num_envs=4)


def test_make_env_builds_the_robot_of_the_task():
    env = make_env(GO1_ENV_ID, num_envs=2, seed=1)
    try:
        assert env.sim.robot.name == "go1" and env.spec()["env_id"] == GO1_ENV_ID
        assert policy_task(env.spec()) is get_task(GO1_ENV_ID)
        assert (env.sim.model.body("base").mass[0], env.num_obs, env.num_actions) == (
            pytest.approx(5.204),
            48,
            12,
        )
    finally:
        env.close()
    assert policy_task({"env_id": "Pendulum-v1"}) is None and policy_task(object()) is None


class _StandStill:
    """A hand-built policy of a robot task: zero actions (the home pose)."""

    name, config = "stand", None

    def __init__(self, env_id, algo="ppo", alpha=1.0):
        self.algo, self.alpha = algo, alpha
        self.env_spec = {"env_id": env_id, "num_obs": 48, "num_actions": 12}

    def __call__(self, obs):
        import torch

        return torch.zeros(obs.shape[0], 12)


def test_evaluate_builds_the_worlds_of_the_policys_robot(monkeypatch):
    from riskloco.envs import velocity
    from riskloco.studies.core import evaluate as ev

    built = []
    real = velocity.VelocityEnv

    def spy(cfg, **kw):
        if cfg.num_envs > 1:  # not a size check's one-world env (built once per task)
            built.append((cfg.robot, cfg.scenario))
        return real(cfg, **kw)

    monkeypatch.setattr(velocity, "VelocityEnv", spy)
    proto = ev.EvalProtocol("tiny", 2, 20, 10)
    pols = [_StandStill(GO1_ENV_ID), _StandStill(GO2_ENV_ID, "cvar-ppo", 0.5)]
    eps = ev.evaluate(pols, ["push"], proto, progress=False)
    assert built == [("go1", "push"), ("go2", "push")] and len(eps) == 2 * 2 * 2
    # a policy of another env is checked against the Go2's task, naming both
    with pytest.raises(ValueError, match="trained on riskloco/Tiny-v0.*riskloco/Go2Velocity-v0"):
        ev.load_policies([_StandStill(TINY_ENV_ID)])


@pytest.mark.slow
def test_go1_trains_and_is_evaluated_from_the_command_line(tmp_path, capsys):
    """`riskloco train TASK_ID` on the Go1, then `riskloco evaluate` of its checkpoint: the
    episodes are the Go1's (its policy is checked against its own task, not the Go2's)."""
    import pandas as pd

    from riskloco.cli import main
    from riskloco.rl.checkpoint import load_policy
    from riskloco.studies.core.evaluate import policy_env_config, policy_env_id

    code = main(
        ["train", GO1_ENV_ID, "--env.num-envs", "8", "--steps", "192", "--algo", "ppo",
         "--runner.log-dir", str(tmp_path), "--runner.run-name", "go1", "--runner.no-progress",
         "--runner.update-threads", "1", "--runner.num-threads", "1"]
    )  # fmt: skip
    assert code == 0, capsys.readouterr().err
    ckpt = tmp_path / "go1" / "checkpoints" / "last.pt"
    pol = load_policy(ckpt)
    assert policy_env_id(pol) == GO1_ENV_ID and policy_env_config(pol).robot == "go1"
    out = tmp_path / "eval"
    code = main(
        ["evaluate", str(ckpt), "--scenarios", "nominal,push", "--protocol", "smoke", "--out",
         str(out)]
    )  # fmt: skip
    assert code == 0, capsys.readouterr().err
    eps = pd.read_csv(out / "episodes.csv")
    assert set(eps["scenario"]) == {"nominal", "push"} and len(eps) >= 2 * 32


def test_every_robot_task_is_a_gymnasium_vector_env():
    import gymnasium

    import riskloco  # noqa: F401  (registers the tasks with gymnasium)

    venv = gymnasium.make_vec(GO1_ENV_ID, num_envs=2, scenario="push")
    try:
        assert venv.env.sim.robot.name == "go1" and venv.env.cfg.scenario == "push"
        assert venv.observation_space.shape == (2, 48)
    finally:
        venv.close()
