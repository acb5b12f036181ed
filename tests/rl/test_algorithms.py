import math
from types import SimpleNamespace

import pytest
import torch

from riskloco.rl.algorithms import REGISTRY, Processed, make_algorithm
from riskloco.rl.algorithms.capped_ppo import capped_increments, update_cap
from riskloco.rl.algorithms.cppo import episode_return_estimates
from riskloco.rl.algorithms.dppo import (
    cvar_weights,
    quantile_cvar,
    quantile_huber_loss,
    sr_lambda_targets,
)
from riskloco.rl.config import CappedConfig, RiskConfig, TrainConfig
from riskloco.rl.losses import LagrangianTerm, lagrangian_loss
from riskloco.rl.risk import LagrangianConfig, cvar

from .conftest import small_cfg, tiny_env


def test_registry_names():
    assert sorted(REGISTRY) == sorted(
        ["ppo", "cvar-ppo", "cppo", "capped-ppo", "dppo", "alpha-dppo"]
    )
    with pytest.raises(ValueError, match="unknown algo"):
        make_algorithm(SimpleNamespace(algo="nope"), 4, 4, 2, 2)


@pytest.mark.parametrize("algo", ["cvar-ppo", "cppo", "capped-ppo", "dppo", "ppo"])
@pytest.mark.parametrize("alpha", [0.0, 1.2, -0.5])
def test_alpha_outside_unit_interval_raises(algo, alpha):
    # the config refuses it when built (its domain), before any algorithm sees it
    with pytest.raises(ValueError, match=r"alpha must be (a number )?in \(0, 1\]"):
        make_algorithm(TrainConfig(algo=algo, risk=RiskConfig(alpha=alpha)), 4, 4, 2, 2)


# ----------------------------------------------------------------------------- DPPO


def test_quantile_huber_hand_computed():
    pred = torch.tensor([[0.0, 1.0]])
    target = torch.tensor([[0.5, 3.0]])
    taus = torch.tensor([0.25, 0.75])
    # tau .25: u = .5, 3 -> huber .125, 2.5, weight .25 -> mean .328125
    # tau .75: u = -.5, 2 -> huber .125, 1.5, weights .25, .75 -> mean .578125
    assert quantile_huber_loss(pred, target, taus, 1.0).item() == pytest.approx(0.90625)
    # kappa 2: huber u^2/2 for |u| <= 2, else 2(|u| - 1), divided by kappa
    v = (0.25 * (0.125 + 4.0) / 2 + (0.25 * 0.125 + 0.75 * 2.0) / 2) / 2.0
    assert quantile_huber_loss(pred, target, taus, 2.0).item() == pytest.approx(v)


def test_quantile_huber_gradient_matches_finite_differences():
    g = torch.Generator().manual_seed(0)
    pred = torch.randn(3, 4, generator=g, dtype=torch.float64, requires_grad=True)
    target = torch.randn(3, 5, generator=g, dtype=torch.float64) * 2
    taus = ((2 * torch.arange(4) + 1) / 8).double()
    assert torch.autograd.gradcheck(lambda p: quantile_huber_loss(p, target, taus, 0.7), (pred,))


def test_quantile_loss_recovers_quantiles():
    torch.manual_seed(0)
    K = 8
    taus = (2 * torch.arange(K) + 1) / (2 * K)
    pred = torch.zeros(1, K, requires_grad=True)
    opt = torch.optim.Adam([pred], lr=0.05)
    samples = torch.rand(1, 512) * 4.0  # U(0, 4): quantile tau is 4 tau
    for _ in range(600):
        opt.zero_grad()
        quantile_huber_loss(pred, samples, taus, 0.1).backward()
        opt.step()
    assert torch.allclose(pred.detach()[0], 4 * taus, atol=0.15)


def test_quantile_cvar_weights():
    q = torch.tensor([3.0, -1.0, 2.0, 0.0])  # unsorted
    assert quantile_cvar(q, 0.25).item() == pytest.approx(-1.0)
    assert quantile_cvar(q, 0.375).item() == pytest.approx((-1.0 * 0.25 + 0.0 * 0.125) / 0.375)
    assert quantile_cvar(q, 1.0).item() == pytest.approx(1.0)
    assert quantile_cvar(q, 0.375).item() == pytest.approx(cvar(q, 0.375).item())
    assert cvar_weights(32, 0.1).sum().item() == pytest.approx(1.0)


def _sr_inputs(T=5, N=3, K=4, seed=0):
    g = torch.Generator().manual_seed(seed)
    r = torch.randn(T, N, generator=g)
    q = torch.randn(T, N, K, generator=g)
    fq = torch.randn(T, N, K, generator=g)
    lq = torch.randn(N, K, generator=g)
    z = torch.zeros(T, N, dtype=torch.bool)
    return r, q, fq, lq, z


def test_sr_lambda_zero_is_one_step_target():
    r, q, fq, lq, z = _sr_inputs()
    term, trunc = z.clone(), z.clone()
    term[1, 0] = True
    trunc[2, 1] = True
    Z = sr_lambda_targets(r, term, trunc, q, fq, lq, 0.9, 0.0)
    nxt = torch.cat([q[1:], lq[None]])
    expected = r[..., None] + 0.9 * nxt
    expected[1, 0] = r[1, 0]  # termination
    expected[2, 1] = r[2, 1] + 0.9 * fq[2, 1]  # time-out bootstraps with the final quantiles
    assert torch.allclose(Z, expected)


def test_sr_lambda_one_is_bootstrapped_monte_carlo():
    r, q, fq, lq, z = _sr_inputs()
    T = r.shape[0]
    Z = sr_lambda_targets(r, z, z, q, fq, lq, 0.9, 1.0)
    for t in range(T):
        disc = 0.9 ** torch.arange(T - t, dtype=torch.float32)
        mc = (r[t:] * disc[:, None]).sum(0)
        assert torch.allclose(Z[t], mc[:, None] + 0.9 ** (T - t) * lq, atol=1e-5)


def test_sr_lambda_mixture_elements():
    r, q, fq, lq, z = _sr_inputs(K=64)
    Z = sr_lambda_targets(r, z, z, q, fq, lq, 0.9, 0.5, generator=torch.Generator().manual_seed(1))
    t = 2
    one_step = r[t, :, None] + 0.9 * q[t + 1]
    recursive = r[t, :, None] + 0.9 * Z[t + 1]
    is_one = torch.isclose(Z[t], one_step)
    is_rec = torch.isclose(Z[t], recursive)
    assert bool((is_one | is_rec).all())
    frac = is_rec.float().mean().item()
    assert 0.3 < frac < 0.7


# ----------------------------------------------------------------------------- capped


def test_capped_rewards_sum_to_capped_return():
    rewards = [3.0, 4.0, -2.0, 5.0]
    cap = 6.0
    R = torch.zeros(1)
    out = []
    for r in rewards:
        new, R = capped_increments(R, torch.tensor([r]), cap)
        out.append(new.item())
    # running return 3, 7, 5, 10 -> capped 3, 6, 5, 6 -> increments 3, 3, -1, 1
    assert out == pytest.approx([3.0, 3.0, -1.0, 1.0])
    assert sum(out) == pytest.approx(min(sum(rewards), cap))
    same, _ = capped_increments(torch.zeros(2), torch.tensor([1.0, -2.0]), float("inf"))
    assert same.tolist() == [1.0, -2.0]


def test_capped_algorithm_resets_and_moves_cap():
    cfg = small_cfg("capped-ppo", alpha=0.5)
    algo = make_algorithm(cfg, 4, 4, 2, 2)
    algo.cap = 6.0
    algo.begin_rollout()
    done = torch.tensor([False, True])
    no = torch.zeros(2, dtype=torch.bool)
    r1 = algo.transform_reward(0, torch.tensor([5.0, 8.0]), no, done)  # env 1 ends at 8 -> 6
    assert r1.tolist() == [5.0, 6.0]
    r2 = algo.transform_reward(1, torch.tensor([5.0, 2.0]), no, no)  # env 1 starts afresh
    assert r2.tolist() == [1.0, 2.0]
    algo.after_update(
        0, Processed(torch.zeros(1), torch.zeros(1), samples=torch.cat(algo.completed))
    )
    # completed returns [8]: q_0.5 = 8 -> C = 6 + 0.2 (8 - 6)
    assert algo.cap == pytest.approx(6.4)
    assert update_cap(None, torch.tensor([1.0, 2.0, 3.0, 4.0]), 0.5, 0.2) == 2.0


# ----------------------------------------------------------------------------- CPPO


def test_cppo_penalty_worked_example():
    lcfg = LagrangianConfig(init_from_first_batch=False, eta_init=4.0, lam_init=0.2)
    cfg = small_cfg(
        "cppo",
        alpha=0.5,
        num_steps=4,
        ppo={"gamma": 0.5},
        risk={"lagrangian": lcfg, "penalty_scale": "none"},
    )
    algo = make_algorithm(cfg, 4, 4, 2, 1)
    # an episode that began two steps before this rollout: return so far 1.0, next discount 0.25
    algo.run_ret = torch.tensor([1.0])
    algo.run_disc = torch.tensor([0.25])
    term = torch.tensor([[False], [True], [False], [False]])
    no = torch.zeros(4, 1, dtype=torch.bool)
    algo.begin_rollout()
    for t, r in enumerate([1.0, 2.0, 3.0, 4.0]):
        algo.transform_reward(t, torch.tensor([r]), term[t], no[t])
    ro = SimpleNamespace(
        values=torch.zeros(4, 1),
        terminated=term,
        truncated=no,
        last_values=torch.tensor([8.0]),
        final_values=torch.zeros(4, 1),
    )
    # episode 1 (terminated at t=1): 1 + 0.25*1 + 0.125*2 = 1.5 (Monte Carlo, completed)
    # episode 2 (running at the end): 3 + 0.5*4 + 0.25*V(s_T)=8 -> 7
    per, at_end, done = episode_return_estimates(
        algo.so_far, algo.disc_next, ro.values, term, no, ro.last_values, ro.final_values
    )
    assert per[:, 0].tolist() == pytest.approx([1.5, 1.5, 7.0, 7.0])
    adv = torch.zeros(4, 1)
    pr = algo.process_rollout(ro, adv, adv)
    assert pr.samples.tolist() == pytest.approx([1.5])  # only the completed episode
    assert pr.penalty[:, 0].tolist() == pytest.approx([2.5, 2.5, 0.0, 0.0])
    assert pr.lagrangian.form == "unclipped" and pr.lagrangian.coef == pytest.approx(0.4)
    ratio = torch.tensor([1.5, 0.5, 2.0, 1.0])
    loss = lagrangian_loss(ratio, pr.penalty[:, 0], pr.lagrangian)
    # unclipped: (lam/alpha) mean(P r) = 0.4 * (3.75 + 1.25) / 4
    assert loss.item() == pytest.approx(0.4 * 5.0 / 4)


# ----------------------------------------------------------------------------- CVaR-PPO


def test_cvar_ppo_lagrangian_forms():
    P = torch.tensor([2.0, 0.0, 1.0])
    ratio = torch.tensor([1.5, 0.5, 0.7], requires_grad=True)
    for form, expected in (
        ("pessimistic", (3.0 + 0.0 + 0.8) / 3),
        ("literal", (2.4 + 0.0 + 0.7) / 3),
    ):
        cfg = small_cfg(
            "cvar-ppo", alpha=0.5, risk={"lagrangian_form": form, "lagrangian_clip": 0.2}
        )
        algo = make_algorithm(cfg, 4, 4, 2, 1)
        assert algo.term_form == form and algo.delta == 0.2
        loss = lagrangian_loss(ratio, P, LagrangianTerm(0.25 / 0.5, algo.delta, algo.term_form))
        assert loss.item() == pytest.approx(0.5 * expected)
        g = torch.autograd.grad(loss, ratio)[0]
        if form == "pessimistic":  # r = 0.7 < 1 - delta: clipped, no gradient
            assert g.tolist() == pytest.approx([0.5 * 2.0 / 3, 0.0, 0.0])
        else:  # r = 1.5 > 1 + delta: clipped
            assert g.tolist() == pytest.approx([0.0, 0.0, 0.5 * 1.0 / 3])
    with pytest.raises(ValueError, match="lagrangian_form"):
        make_algorithm(small_cfg("cvar-ppo", risk={"lagrangian_form": "bogus"}), 4, 4, 2, 1)


def test_cvar_ppo_dtilde_per_piece():
    lcfg = LagrangianConfig(init_from_first_batch=False, eta_init=2.0, lam_init=0.1)
    cfg = small_cfg(
        "cvar-ppo",
        alpha=0.5,
        ppo={"gamma": 0.5},
        risk={"lagrangian": lcfg, "penalty_scale": "none"},
    )
    algo = make_algorithm(cfg, 4, 4, 2, 1)
    term = torch.tensor([[False], [True], [False], [False]])
    no = torch.zeros(4, 1, dtype=torch.bool)
    ro = SimpleNamespace(
        rewards=torch.ones(4, 1),
        terminated=term,
        truncated=no,
        last_values=torch.tensor([5.0]),
        final_values=torch.zeros(4, 1),
    )
    adv = torch.zeros(4, 1)
    pr = algo.process_rollout(ro, adv, adv)
    # pieces: steps 0-1 (terminated): 1 + .5 = 1.5; steps 2-3: 1 + .5 (1 + .5 * 5) = 2.75
    assert pr.samples.tolist() == pytest.approx([1.5, 2.75])
    assert pr.penalty[:, 0].tolist() == pytest.approx([0.5, 0.5, 0.0, 0.0])
    assert pr.lagrangian.coef == pytest.approx(0.1 / 0.5)
    logs = {**pr.logs, **algo.after_update(0, pr)}
    assert {"risk/eta", "risk/lambda", "risk/beta", "risk/dtilde_var", "risk/dtilde_cvar"} <= set(
        logs
    )
    # GAE-return option: one sample per step
    cfg2 = small_cfg(
        "cvar-ppo",
        alpha=0.5,
        ppo={"gamma": 0.5},
        risk={"lagrangian": lcfg, "dtilde": "gae_return", "penalty_scale": "none"},
    )
    algo2 = make_algorithm(cfg2, 4, 4, 2, 1)
    ret = torch.arange(4.0).unsqueeze(-1)
    pr2 = algo2.process_rollout(ro, adv, ret)
    assert pr2.penalty[:, 0].tolist() == pytest.approx([2.0, 1.0, 0.0, 0.0])
    assert pr2.samples.numel() == 4


@pytest.mark.parametrize("algo", ["ppo", "cvar-ppo", "cppo", "capped-ppo", "dppo"])
def test_every_algorithm_runs_on_the_go2_env(algo, tmp_path):
    from riskloco.rl.config import Go2EnvConfig, PolicyConfig, PPOConfig, RunnerConfig, TrainConfig
    from riskloco.rl.runner import train

    cfg = TrainConfig(
        algo=algo,
        total_steps=3 * 8 * 16,
        env=Go2EnvConfig(num_envs=16),
        policy=PolicyConfig(hidden_dims=(16, 16)),
        ppo=PPOConfig(num_steps=8, num_epochs=1, num_minibatches=2),
        runner=RunnerConfig(
            log_dir=str(tmp_path),
            run_name=algo,
            tensorboard=False,
            progress=False,
        ),
    )
    run = train(cfg)
    assert (run / "checkpoints" / "last.pt").is_file()


# ----------------------------------------------------------------------------- baselines (#11 item 4)


def test_capped_ppo_puts_the_remaining_budget_in_actor_and_critic_obs():
    """Mead et al.: the capped reward depends on the return so far, so (C - R_0:t-1) * scale is
    an observation of the actor and the critic; it restarts at C with each episode and the
    time-out bootstrap sees the budget at the state the episode ended in (C - R)."""
    cfg = small_cfg(
        "capped-ppo",
        num_envs=2,
        num_steps=3,
        ppo={"normalize_obs": False},
        capped=CappedConfig(cap_init=2.0, obs_scale=0.5),
    )
    algo = make_algorithm(cfg, 4, 4, 2, 2)
    assert algo.obs_extra == 1 and algo.model.num_obs == 5 and algo.model.num_critic_obs == 5
    obs = torch.zeros(2, 4)
    rewards = [torch.tensor([1.5, 0.5]), torch.tensor([1.0, 0.5]), torch.tensor([0.5, 0.5])]
    done = [torch.tensor([False, True]), torch.tensor([False, False]), torch.tensor([False, False])]
    no = torch.zeros(2, dtype=torch.bool)
    info = {"final_critic_obs": torch.zeros(2, 4)}
    for t in range(3):
        algo.act(obs, obs)
        algo.process_env_step(rewards[t], no, done[t], info)
    ro = algo.storage.data
    # env 0: R = 0, 1.5, 2.5 before steps 0-2 -> budget (2 - R) * 0.5 = 1, 0.25, -0.25
    assert ro.obs[:, 0, -1].tolist() == pytest.approx([1.0, 0.25, -0.25])
    assert torch.equal(ro.obs[..., -1], ro.critic_obs[..., -1])
    # env 1 ends at step 0 (a time-out) and restarts with the whole budget
    assert ro.obs[:, 1, -1].tolist() == pytest.approx([1.0, 1.0, 0.75])
    # capped rewards: env 0 1.5, then min(2.5, 2) - 1.5 = 0.5, then 0
    assert ro.rewards[:, 0].tolist() == pytest.approx([1.5, 0.5, 0.0])
    # the time-out's final state: budget (2 - 0.5) * 0.5 = 0.75 fed to the critic
    fc = torch.cat([torch.zeros(1, 4), torch.tensor([[0.75]])], -1)
    with torch.no_grad():
        assert ro.final_values[0, 1].item() == pytest.approx(algo.critic_units(fc)[0, 0].item())


def test_capped_ppo_initial_and_minimum_cap():
    cfg = small_cfg("capped-ppo", alpha=0.5, capped=CappedConfig(cap_init=1.0, cap_min=3.0))
    algo = make_algorithm(cfg, 4, 4, 2, 2)
    assert algo.cap == 3.0  # the initial cap respects the floor
    algo.begin_rollout()
    no = torch.zeros(2, dtype=torch.bool)
    algo.transform_reward(0, torch.tensor([-5.0, -4.0]), no, torch.tensor([True, True]))
    algo.after_update(
        0, Processed(torch.zeros(1), torch.zeros(1), samples=torch.cat(algo.completed))
    )
    assert algo.cap == 3.0  # C + 0.2 (q - C) = 1.4 < cap_min
    assert update_cap(10.0, torch.tensor([0.0, 1.0]), 0.5, 0.2, cap_min=9.5) == 9.5
    assert update_cap(10.0, torch.tensor([0.0, 1.0]), 0.5, 0.2) == pytest.approx(8.0)
    free = make_algorithm(small_cfg("capped-ppo"), 4, 4, 2, 2)  # no cap_init: no cap yet
    assert (
        free.cap == float("inf")
        and free.augment_obs(None, torch.zeros(2, 4))[1][:, -1].abs().sum() == 0
    )
    off = make_algorithm(
        small_cfg("capped-ppo", capped=CappedConfig(augment_obs=False)), 4, 4, 2, 2
    )
    assert off.obs_extra == 0 and off.model.num_obs == 4


def test_capped_checkpoint_policy_sees_the_budget(tmp_path):
    from riskloco.rl.checkpoint import load_policy
    from riskloco.rl.runner import train

    cfg = small_cfg(
        "capped-ppo",
        iters=2,
        runner={"log_dir": str(tmp_path), "run_name": "c"},
        capped=CappedConfig(cap_init=-5.0),
    )
    run = train(cfg, env_factory=tiny_env)
    pol = load_policy(run / "checkpoints" / "last.pt")
    ck = torch.load(run / "checkpoints" / "last.pt", weights_only=False)
    assert pol.extra_obs.tolist() == pytest.approx([ck["algo_state"]["cap"]])
    assert pol(torch.zeros(3, 4)).shape == (3, 2)


def test_cppo_variants_paper_and_ying():
    from riskloco.rl.runner import Runner

    from .conftest import params_vector

    out = {}
    for variant in ("paper", "ying"):
        lcfg = LagrangianConfig(lam_init=0.3)
        cfg = small_cfg(
            "cppo",
            iters=8,
            risk={"cppo_variant": variant, "lagrangian": lcfg},
            env_id="riskloco/RiskChoice-v0",
        )
        algo = make_algorithm(cfg, 4, 4, 2, 16)
        assert algo.term_form == {"paper": "unclipped", "ying": "advantage"}[variant]
        r = Runner(tiny_env(cfg), cfg, None)
        r.learn()
        out[variant] = params_vector(r.model)
        assert "risk/lambda" in r.history[-1]
    assert not torch.equal(out["paper"], out["ying"])
    with pytest.raises(ValueError, match="cppo_variant"):
        make_algorithm(small_cfg("cppo", risk={"cppo_variant": "bogus"}), 4, 4, 2, 1)


def test_capped_policy_fed_rewards_sees_the_remaining_budget(tmp_path):
    """Fed each step's rewards, a capped-PPO policy's budget input is (C - R) * scale with R
    the world's running return (0 again after an episode ends), as in training; on a subset
    of worlds it uses those worlds' R; the evaluation loop feeds it."""
    from riskloco.rl.checkpoint import load_policy
    from riskloco.rl.runner import train
    from riskloco.studies.core.evaluate import rollout_returns

    cfg = small_cfg(
        "capped-ppo",
        iters=2,
        runner={"log_dir": str(tmp_path), "run_name": "c"},
        capped=CappedConfig(cap_init=3.0),
    )
    run = train(cfg, env_factory=tiny_env)
    pol = load_policy(run / "checkpoints" / "last.pt")
    cap, scale = pol.budget
    assert pol.needs_rewards and math.isfinite(cap)

    def expected(obs, run_ret):
        x = torch.cat([obs, ((cap - run_ret) * scale).unsqueeze(-1)], -1)
        return pol.actor(pol.obs_norm(x))

    env = tiny_env(cfg)
    obs, _, _ = env.reset()
    run_ret = torch.zeros(env.num_envs)
    ended = 0
    carried = False  # a step acted on a nonzero running return
    for _ in range(40):
        act = pol(obs)
        torch.testing.assert_close(act, expected(obs, run_ret))
        carried |= bool(run_ret.abs().sum() > 0)
        obs, _, rew, term, trunc, _ = env.step(act)
        done = torch.as_tensor(term | trunc)
        ended += int(done.sum())
        pol.observe(rew, done)
        run_ret = torch.where(done, torch.zeros_like(run_ret), run_ret + rew)
    assert ended > 0 and carried  # both branches were exercised
    obs, _, rew, _, _, _ = env.step(pol(obs))
    pol.observe(rew, torch.zeros(env.num_envs, dtype=torch.bool))
    run_ret = run_ret + rew
    rows = torch.tensor([3, 0])
    torch.testing.assert_close(pol(obs[rows], rows=rows), expected(obs[rows], run_ret[rows]))
    with pytest.raises(ValueError, match="reset_rewards"):
        pol(obs[:2])
    pol.reset_rewards()
    start = pol(obs)
    torch.testing.assert_close(start, expected(obs, torch.zeros(env.num_envs)))
    rollout_returns(pol, tiny_env(cfg), 10)
    assert pol._run_ret is not None  # the evaluation loop fed it
