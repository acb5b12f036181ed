"""The risk estimators of issue #21 (docs/risk.md 'Estimators', 'The multiplier') at the Go2
task's reward scale (per-step rewards 0.01-0.1): where the CVaR term's credit goes, that the
folded forms are PPO while lambda = 0, the fixed-target multiplier, and that a policy which can
avoid a fall learns to at alpha = 0.05.

The credit tests build rollouts whose value function is exact (V_old(s_t) is the expected
return-to-go of the process that generated the rewards), so a shortfall has a known cause: the
start state (a hard command), or a stumble at a known step. Each asserts what the paper's
estimator does wrong there, so each fails if the new estimators fall back to it."""

from __future__ import annotations

import pytest
import torch

from riskloco.rl.algorithms import make_algorithm
from riskloco.rl.algorithms.cvar_ppo import (
    expected_shortfall_baseline,
    piece_advantages,
    shortfall_signal,
)
from riskloco.rl.networks import gaussian_log_prob
from riskloco.rl.risk import (
    LagrangianConfig,
    LagrangianState,
    cvar,
    initial_beta,
    lagrangian_step,
)
from riskloco.rl.runner import Runner
from riskloco.rl.storage import segment_returns

from .conftest import params_vector, small_cfg, tiny_env

GAMMA = 0.99
T = 24  # the Go2 rollout length


def _exact_values(mean_reward: torch.Tensor, t_len: int, gamma: float = GAMMA) -> torch.Tensor:
    """V(s_t) [T, N] of a process paying mean_reward[N] per step, bootstrapped after step T-1
    with the same value (an infinite horizon): r / (1 - gamma) at every step."""
    return (mean_reward / (1.0 - gamma)).expand(t_len, -1).clone()


def _fill_rollout(algo, rewards, values, terminated=None):
    """Write a synthetic rollout into the algorithm's storage; the actions are the actor's
    mean (so the rollout's log-probabilities are the policy's own)."""
    ro = algo.storage.data
    Tn, N = rewards.shape
    ro.rewards.copy_(rewards)
    ro.raw_rewards.copy_(rewards)
    ro.values.copy_(values)
    ro.last_values.copy_(values[-1])
    ro.final_values.zero_()
    ro.terminated.copy_(torch.zeros(Tn, N, dtype=torch.bool) if terminated is None else terminated)
    ro.truncated.zero_()
    ro.obs.normal_(generator=torch.Generator().manual_seed(5))
    with torch.no_grad():
        mean = algo.model.act_mean(ro.obs.reshape(Tn * N, -1))
        ro.actions.copy_(mean.reshape(Tn, N, -1))
        lp = gaussian_log_prob(mean, mean, algo.model.log_std)
        ro.log_probs.copy_(lp.reshape(Tn, N))
    return ro


def _algo(estimator: str, num_envs: int, alpha: float = 0.25, lam: float = 0.25):
    lcfg = LagrangianConfig(lam_init=lam, lam_max=max(lam, 1e-9), lam_warmup_iters=0)
    cfg = small_cfg(
        "cvar-ppo",
        alpha=alpha,
        num_steps=T,
        num_envs=num_envs,
        ppo={"gamma": GAMMA},
        risk={"estimator": estimator, "lagrangian": lcfg, "penalty_scale": "none"},
    )
    return make_algorithm(cfg, 4, 5, 2, num_envs)


def test_piece_advantages_worked_example():
    """Pieces cut after a termination; Delta = D~ - V(s_start); piece = past + gamma^k step."""
    r = torch.tensor([[1.0], [2.0], [3.0], [4.0]])
    v = torch.tensor([[0.5], [1.0], [2.0], [6.0]])
    term = torch.tensor([[False], [True], [False], [False]])
    no = torch.zeros_like(term)
    g = segment_returns(r, term, no, torch.tensor([5.0]), torch.zeros(4, 1), 0.5)
    piece, step, since, is_start = piece_advantages(g, v, term)
    # G: piece 1 = [1 + .5 * 2, 2] = [2, 2]; piece 2 = [3 + .5 (4 + .5 * 5), 4 + 2.5]
    assert g[:, 0].tolist() == pytest.approx([2.0, 2.0, 6.25, 6.5])
    assert step[:, 0].tolist() == pytest.approx([1.5, 1.0, 4.25, 0.5])
    assert piece[:, 0].tolist() == pytest.approx([1.5, 1.5, 4.25, 4.25])
    assert since[:, 0].tolist() == [0, 1, 0, 1] and is_start[:, 0].tolist() == [1, 0, 1, 0]
    past = piece - 0.5 ** since.float() * step
    # the TD errors before t: piece 1 at t=1: r0 + .5 V1 - V0 = 1 + .5 - .5 = 1
    assert past[:, 0].tolist() == pytest.approx([0.0, 1.0, 0.0, 3.0 + 0.5 * 6.0 - 2.0])


def test_baseline_leaves_out_the_env_itself_and_is_the_expected_shortfall():
    eta = 0.0
    past = torch.tensor([[0.0, 0.0, -1.0]])
    disc = torch.ones(1, 3)
    step = torch.tensor([[-2.0, 1.0, 0.5]])
    b = expected_shortfall_baseline(eta, past, disc, step, max_samples=8)
    # env 0: others' futures 1, 0.5 -> (0 - 0 - 1)^+, (0 - .5)^+ = 0, 0
    # env 1: futures -2, 0.5 -> 2, 0 -> 1; env 2: futures -2, 1 -> (1 + 2)^+, (1 - 1)^+ -> 1.5
    assert b[0].tolist() == pytest.approx([0.0, 1.0, 1.5])


@pytest.mark.parametrize("estimator", ["paper", "piece_advantage", "step_baseline"])
def test_a_shortfall_from_the_command_alone_is_not_penalised(estimator):
    """Env 0 tracks a hard command: it earns 0.005 per step where the others earn 0.05 +-
    0.02, and the critic knows it (V_old exact). Its D~ is the batch's lowest, so the paper's
    estimator puts the largest penalty on every one of its steps; its advantage D~ - V_old is 0,
    so the baseline forms leave it unpenalised (their signal there is <= 0)."""
    N = 64
    g = torch.Generator().manual_seed(0)
    mean = torch.full((N,), 0.05)
    mean[0] = 0.005
    rewards = mean.expand(T, -1) + 0.02 * torch.randn(T, N, generator=g)
    rewards[:, 0] = 0.005  # deterministic: the command alone sets its return
    algo = _algo(estimator, N)
    ro = _fill_rollout(algo, rewards, _exact_values(mean, T))
    adv = 0.01 * torch.randn(T, N, generator=g)
    pr = algo.process_rollout(ro, adv, adv)
    if estimator == "paper":
        # the paper's P is the largest on the hard-command env: blamed for its command
        assert pr.penalty is not None and bool((pr.penalty[:, 0] > 0).all())
        assert pr.penalty[0, 0] == pr.penalty[0].max()
        return
    assert pr.penalty is None and pr.lagrangian is None  # folded into the advantage
    assert algo.state.eta < 0.0  # VaR of the pieces' advantages: some pieces fell short
    assert logs_ok(pr.logs)
    folded = pr.advantages[:, 0] - adv[:, 0]  # = -(lam / alpha) S on env 0
    if estimator == "piece_advantage":
        assert torch.equal(pr.advantages[:, 0], adv[:, 0])  # S = 0: no penalty at all
    else:
        assert bool((folded >= 0).all())  # S = -b <= 0: never a penalty
    # the envs that did fall short of their own expectation are the penalised ones
    short = pr.samples < algo.state.eta
    assert bool(short.any()) and not bool(short[0])


def logs_ok(logs: dict) -> bool:
    keys = {"risk/penalty_mean", "risk/piece_adv_var", "risk/piece_adv_cvar"}
    return keys <= set(logs) and logs["risk/grad_norm_ratio"] > 0


def _stumble_rollout(N: int = 128, k: int = 6, seed: int = 1):
    """Go2-scale rewards 0.05 +- 0.003 per step; env 0 stumbles: no reward for steps
    k..k+3, then walks on. V_old exact for the no-stumble process."""
    g = torch.Generator().manual_seed(seed)
    mean = torch.full((N,), 0.05)
    rewards = mean.expand(T, -1) + 0.003 * torch.randn(T, N, generator=g)
    rewards[k : k + 4, 0] = 0.0
    return rewards, _exact_values(mean, T)


def test_step_baseline_credits_the_steps_that_could_have_avoided_the_stumble():
    """Env 0's whole shortfall is made at steps 6-9. The paper's and the piece-advantage
    estimators charge every step of the piece alike, the steps after the stumble included;
    the step baseline charges the steps up to the stumble and (nearly) clears the ones after
    it, whose past already holds the shortfall and whose future is ordinary."""
    k = 6
    rewards, values = _stumble_rollout(k=k)
    done = torch.zeros_like(rewards, dtype=torch.bool)
    G = segment_returns(rewards, done, done, values[-1], torch.zeros_like(values), GAMMA)
    piece, step, since, _ = piece_advantages(G, values, done)
    eta = float(torch.quantile(piece[0], 0.05))  # VaR_0.05 of the pieces' advantages
    assert piece[0, 0] < eta  # env 0 is in the tail
    s_piece, p = shortfall_signal(eta, piece, step, since, GAMMA, "piece_advantage")
    s_step, p2 = shortfall_signal(eta, piece, step, since, GAMMA, "step_baseline", 256)
    assert torch.equal(p, p2) and torch.equal(s_piece, p)
    before, after = s_step[: k + 1, 0], s_step[k + 4 :, 0]
    assert bool((s_piece[:, 0] == s_piece[0, 0]).all())  # the same charge on every step
    assert before.min() > 0.8 * p[0, 0]  # the steps that led into it carry the penalty
    # the steps after it are not charged for it: what is left there is their own future's
    # deviation from the other envs' (zero-mean noise, about 0.01)
    assert after.abs().mean() < 0.1 * p[0, 0]
    # and the baseline costs nothing in expectation: over the envs that did not stumble the
    # signal averages about 0 at each step
    assert s_step[:, 1:].mean(1).abs().max() < 0.1 * p[0, 0]


@pytest.mark.parametrize("estimator", ["piece_advantage", "step_baseline"])
def test_folded_estimators_are_ppo_while_lambda_is_zero(estimator):
    """lambda = 0 (a warm-up, or a fixed target that is met): the update is PPO's, bit for
    bit, so a shared PPO warm-up is a warm-up of these estimators too."""
    out = {}
    for algo in ("ppo", "cvar-ppo"):
        risk = {"estimator": estimator, "lagrangian": LagrangianConfig(lam_max=0.0)}
        cfg = small_cfg(algo, iters=3, risk=risk if algo == "cvar-ppo" else None)
        torch.manual_seed(0)
        r = Runner(tiny_env(cfg), cfg, None)
        r.learn()
        out[algo] = params_vector(r.model)
    assert torch.equal(out["ppo"], out["cvar-ppo"])


def test_folded_estimators_refuse_other_algorithms_and_dtilde():
    """Checked once, where the values enter: an unknown name by RiskConfig's domain, the rule
    between fields by TrainConfig.validate() (the algorithm trusts its config)."""
    with pytest.raises(ValueError, match="estimator"):
        small_cfg("cvar-ppo", risk={"estimator": "bogus"}).validate()
    with pytest.raises(ValueError, match="dtilde segment"):
        small_cfg(
            "cvar-ppo", risk={"estimator": "step_baseline", "dtilde": "gae_return"}
        ).validate()
    with pytest.raises(ValueError, match="cvar-ppo"):
        small_cfg("cppo", risk={"estimator": "piece_advantage"}).validate()


# ----------------------------------------------------------------------------- multiplier


def _run_multiplier(cfg: LagrangianConfig, drift_std_per_iter: float, iters: int = 60, lam0=0.0):
    """lambda over iterations on normal D~ (std 0.05, Go2's spread) whose location moves by
    drift_std_per_iter std per iteration."""
    g = torch.Generator().manual_seed(0)
    st = LagrangianState.initial(cfg)
    st = LagrangianState(lam=lam0) if lam0 else st
    lams = []
    for it in range(iters):
        d = 0.05 * torch.randn(4096, generator=g) + 1.0 + 0.05 * drift_std_per_iter * it
        st, _ = lagrangian_step(st, d, 0.25, cfg, it)
        lams.append(st.lam)
    return lams, st


def test_fixed_target_leaves_lambda_informative():
    """The paper's beta (EMA of VaR) drives lambda to lam_max on a stationary D~ whatever the
    policy does; a fixed target does not: lambda stays at 0 while the tail holds the target,
    rises while the tail falls below it and returns to 0 when the tail recovers."""
    paper, _ = _run_multiplier(LagrangianConfig(), 0.0)
    assert paper[-1] == LagrangianConfig().lam_max
    fixed = LagrangianConfig(beta_mode="fixed")
    lams, st = _run_multiplier(fixed, 0.0)
    # (what remains is the sampling error of the one batch that set the target: about 0.03
    # std at 4096 samples, a creep of lr_lam * 0.03 per iteration)
    assert max(lams) < 0.05, max(lams)
    # the target is the first batch's CVaR, held: beta never moves
    assert st.beta == pytest.approx(1.0 - 0.05 * 1.271, abs=0.01)
    worse, _ = _run_multiplier(fixed, -0.05, iters=40)  # the tail sinks by 0.05 std / iteration
    assert worse[-1] > 0.1 and worse[-1] > worse[20] > worse[5]
    better, _ = _run_multiplier(fixed, 0.05, iters=40, lam0=0.2)  # a tail above the target
    assert better[-1] == 0.0
    # a margin asks for more than the start: lambda rises until the tail gets there
    up, _ = _run_multiplier(LagrangianConfig(beta_mode="fixed", target_margin=0.5), 0.0)
    assert up[-1] > 0.1


def test_initial_beta_and_warmup_under_a_fixed_target():
    x = torch.arange(100.0) / 100.0
    cfg = LagrangianConfig(beta_mode="fixed", target_margin=0.5)
    assert initial_beta(x, 0.25, cfg) == pytest.approx(cvar(x, 0.25).item() + 0.5 * x.std().item())
    assert initial_beta(x, 0.25, LagrangianConfig()) == pytest.approx(0.24)  # VaR
    cfg = LagrangianConfig(beta_mode="fixed", lam_warmup_iters=2)
    st = LagrangianState.initial(cfg)
    for it, shift in enumerate([0.0, 1.0]):
        st, _ = lagrangian_step(st, x + shift, 0.25, cfg, it)
        assert st.beta == pytest.approx(cvar(x + shift, 0.25).item())  # the latest batch's
    st, _ = lagrangian_step(st, x + 5.0, 0.25, cfg, 2)
    assert st.beta == pytest.approx(cvar(x + 1.0, 0.25).item())  # held from here on
    own = LagrangianConfig(beta_mode="fixed", init_from_first_batch=False, beta_init=0.7)
    st, _ = lagrangian_step(LagrangianState.initial(own), x, 0.25, own, 0)
    assert st.beta == 0.7


# ----------------------------------------------------------------------------- learning


def test_a_fall_the_policy_can_avoid_is_avoided_at_alpha_005():
    """riskloco/RiskChoice-v0 at the Go2 reward scale (pay-offs x 0.01): the risky branch
    falls (a loss) one time in five and has the higher mean. With the step baseline at alpha
    0.05, CVaR-PPO learns the safe branch in the budget in which PPO learns the risky one
    (tests/rl/test_risk_mdp.py; measured, risky fraction over the last 10 iterations: 0.15,
    PPO 0.9)."""
    from .test_risk_mdp import GO2_SCALE, _train

    mean_action, risky = _train("cvar-ppo", 0.05, GO2_SCALE, risk={"estimator": "step_baseline"})
    assert mean_action < 0 and risky < 0.35, (mean_action, risky)


def test_the_estimator_registry_and_the_flag_are_one_list():
    import typing

    from riskloco.rl.algorithms.cvar_ppo import ESTIMATORS, FOLDED_ESTIMATORS
    from riskloco.rl.config import RiskConfig

    hint = typing.get_type_hints(RiskConfig)["estimator"]
    assert set(typing.get_args(hint)) == set(ESTIMATORS) == {"paper", *FOLDED_ESTIMATORS}


def test_a_folded_estimator_outside_cvar_ppo_is_refused_by_validate():
    import pytest

    from riskloco.rl.config import RiskConfig, TrainConfig

    with pytest.raises(ValueError, match="is an estimator of --algo cvar-ppo"):
        TrainConfig(algo="cppo", risk=RiskConfig(estimator="step_baseline")).validate()
    with pytest.raises(ValueError, match="--risk.dtilde segment"):
        TrainConfig(risk=RiskConfig(estimator="piece_advantage", dtilde="gae_return")).validate()
    TrainConfig(risk=RiskConfig(estimator="piece_advantage")).validate()
