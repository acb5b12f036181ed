"""The risk MDP (riskloco/RiskChoice-v0): safe pays 1; risky pays 8 w.p. 0.8, else U(-40, 0).
Mean favours risky (2.4 > 1); CVaR_0.1 favours safe (-30 < 1). PPO and CVaR-PPO at alpha = 1
must pick risky; every risk-aware algorithm at alpha = 0.1 must pick safe."""

import pytest
import torch

from riskloco.rl.runner import Runner

from .conftest import small_cfg, tiny_env

CHOICE_OBS = torch.tensor([[1.0, 0.0, 0.0, 0.0]])


def _train(algo: str, alpha: float):
    cfg = small_cfg(algo, env_id="riskloco/RiskChoice-v0", num_envs=64, iters=50, alpha=alpha)
    cfg = cfg.__class__(**{**cfg.__dict__, "policy": cfg.policy.__class__(hidden_dims=(32, 32))})
    r = Runner(tiny_env(cfg), cfg, None)
    r.learn()
    with torch.no_grad():
        mean_action = r.model.act_mean(r.core.obs_norm(CHOICE_OBS)).item()
    risky = sum(h["env/risky_fraction"] for h in r.history[-10:]) / 10
    return mean_action, risky


@pytest.mark.parametrize("algo,alpha", [("ppo", 0.1), ("cvar-ppo", 1.0)])
def test_risk_neutral_learners_pick_risky(algo, alpha):
    mean_action, risky = _train(algo, alpha)
    assert mean_action > 0 and risky > 0.7, (mean_action, risky)


@pytest.mark.parametrize("algo", ["cvar-ppo", "cppo", "capped-ppo", "dppo"])
def test_risk_averse_learners_pick_safe(algo):
    mean_action, risky = _train(algo, 0.1)
    assert mean_action < 0 and risky < 0.35, (mean_action, risky)
