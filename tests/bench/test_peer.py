"""bench peer's adapter: rsl_rl's PPO steps riskloco's Go2 env and its policy goes through the
walking check (a few worlds, one iteration: wiring, not learning)."""

import pytest
import torch

pytest.importorskip("rsl_rl")


def test_rsl_rl_trains_on_the_go2_env_and_is_checked_like_ours():
    from rsl_rl.runners import OnPolicyRunner

    from riskloco.bench.peer import _rsl_cfg, _RslEnv
    from riskloco.rl.config import Go2EnvConfig, TrainConfig
    from riskloco.rl.runner import make_train_env
    from riskloco.studies.core.walk import walk_metrics

    cfg = TrainConfig(algo="ppo", env=Go2EnvConfig(num_envs=8))
    venv = _RslEnv(make_train_env(cfg), seed=0)
    cfg_rsl = _rsl_cfg(cfg, epochs=2, minibatches=2)
    # riskloco's settings reach rsl_rl's PPO
    alg = cfg_rsl["algorithm"]
    assert alg["gamma"] == cfg.ppo.gamma and alg["lam"] == cfg.ppo.gae_lambda
    assert alg["learning_rate"] == cfg.ppo.learning_rate and alg["desired_kl"] == cfg.ppo.desired_kl
    assert cfg_rsl["actor"]["hidden_dims"] == list(cfg.policy.hidden_dims)
    runner = OnPolicyRunner(venv, cfg_rsl, log_dir=None, device="cpu")
    before = [p.detach().clone() for p in runner.alg.actor.parameters()]
    runner.learn(1)
    assert venv.step_seconds > 0
    assert any(not torch.equal(a, b) for a, b in zip(before, runner.alg.actor.parameters()))

    def policy(obs):
        with torch.inference_mode():
            return runner.alg.actor(venv._pack(obs, obs), stochastic_output=False)

    m = walk_metrics(policy, num_worlds=3, seconds=0.5)
    assert m.episodes == 3 and 0.0 <= m.survival <= 1.0
