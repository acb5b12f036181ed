"""alpha-DPPO (riskloco.rl.algorithms.alpha_dppo): one policy and one quantile critic for
every alpha, at the Go2's reward scale (per-step rewards of a few hundredths).

* the pure pieces: per-env CVaR weights, VaR, the sort-based quantile L1 loss against the
  pairwise definition, the binned advantage normalisation;
* the critic sees the tail: on a chain with a 1% termination hazard and 0.03 reward per step
  (closed-form return quantiles), the quantile L1 loss puts the quantiles and CVaR_{0.05,
  0.25, 1} within 5%; quantile-Huber with kappa = 1 in normalised units does not;
* one training run on a safe-versus-risky choice picks risky at alpha = 1 and safe at small
  alpha (the premium advantage; DPPO's CVaR-in-GAE at lambda 0.95 does not);
* on a deterministic choice the policy does not depend on alpha;
* with alpha fixed for every env it is DPPO, parameter for parameter;
* alpha is bound where the policy is used: CKPT@ALPHA, and the errors for a plain checkpoint
  given one or a conditioned one given none.
"""

from __future__ import annotations

from dataclasses import replace

import pytest
import torch

from riskloco.rl.algorithms.alpha_dppo import (
    alpha_bin_edges,
    alpha_bins_of,
    binned_normalize,
    cvar_weights_batch,
    draw_alphas,
    quantile_var,
)
from riskloco.rl.algorithms.dppo import cvar_weights
from riskloco.rl.config import (
    AlphaDPPOConfig,
    DPPOConfig,
    PolicyConfig,
    RiskChoiceEnvConfig,
)
from riskloco.rl.losses import quantile_huber_loss, quantile_l1_loss
from riskloco.rl.networks import alpha_feature, quantile_taus
from riskloco.rl.runner import Runner

from .conftest import params_vector, small_cfg, tiny_env

# -- pure pieces ------------------------------------------------------------------------------


def test_per_env_cvar_weights_match_the_scalar_ones():
    alphas = torch.tensor([0.05, 0.1, 0.2, 0.25, 0.3, 0.5, 0.7, 0.77, 1.0])
    for K in (7, 32, 200):
        w = cvar_weights_batch(K, alphas)
        for i, a in enumerate(alphas.tolist()):
            assert torch.allclose(w[i], cvar_weights(K, a), atol=1e-7), (K, a)
        assert torch.allclose(w.sum(-1), torch.ones(len(alphas)), atol=1e-6)


def test_quantile_var_is_the_ceil_alpha_k_th_smallest():
    q = torch.tensor([[5.0, 1.0, 3.0, 2.0, 4.0]]).expand(3, 5)
    v = quantile_var(q, torch.tensor([0.2, 0.5, 1.0]))
    assert v.tolist() == [1.0, 3.0, 5.0]


def _pairwise_l1(pred, target, taus):
    u = target.unsqueeze(1) - pred.unsqueeze(2)  # [B, K, M]
    rho = u * (taus.view(1, -1, 1) - (u < 0).float())
    return rho.mean(2).sum(1).mean()


def test_sorted_quantile_l1_loss_equals_the_pairwise_definition_value_and_gradient():
    g = torch.Generator().manual_seed(0)
    pred = torch.randn(6, 9, generator=g)
    target = torch.randn(6, 13, generator=g)
    target[0, :4] = pred[0, 2]  # ties: 1{u < 0} is 0 at u = 0
    taus = quantile_taus(9)
    p1 = pred.clone().requires_grad_(True)
    p2 = pred.clone().requires_grad_(True)
    a = quantile_l1_loss(p1, target, taus)
    b = _pairwise_l1(p2, target, taus)
    a.backward()
    b.backward()
    assert torch.allclose(a, b, atol=1e-6)
    assert torch.allclose(p1.grad, p2.grad, atol=1e-7)


def test_binned_normalisation_standardises_each_bin():
    g = torch.Generator().manual_seed(1)
    alpha = draw_alphas(4000, 0.05, 0.2, g)
    assert (alpha == 1.0).float().mean().item() == pytest.approx(0.2, abs=0.03)
    assert alpha.min() >= 0.05 and alpha.max() <= 1.0
    edges = alpha_bin_edges(0.05, 5)
    bins = alpha_bins_of(alpha, edges)
    assert bins.min() == 0 and bins.max() == 4 and (bins[alpha == 1.0] == 4).all()
    adv = torch.randn(4000, generator=g) * (1 + 10 * bins.float()) + 3 * bins.float()
    out = binned_normalize(adv, bins, 5)
    for i in range(5):
        x = out[bins == i]
        assert abs(x.mean().item()) < 1e-5 and x.std().item() == pytest.approx(1.0, abs=1e-4)


# -- the critic sees the tail: the hazard chain ----------------------------------------------

REWARD, HAZARD, GAMMA = 0.03, 0.01, 0.99


def _chain_truth():
    """The chain's discounted return G = r (1 - gamma^L) / (1 - gamma), L ~ Geometric(hazard)
    on {1, 2, ...}: support g[l], probabilities p[l], CDF."""
    length = torch.arange(1, 6001, dtype=torch.float64)
    p = HAZARD * (1 - HAZARD) ** (length - 1)
    g = REWARD * (1 - GAMMA**length) / (1 - GAMMA)
    return g, p, torch.cumsum(p, 0)


def _chain_cvar(alpha: float) -> float:
    g, p, cdf = _chain_truth()
    w = torch.clamp(torch.minimum(cdf, torch.tensor(alpha, dtype=torch.float64)) - (cdf - p), 0)
    return float((w * g).sum() / alpha)


def _chain_quantile(tau: float) -> float:
    g, _, cdf = _chain_truth()
    return float(g[torch.searchsorted(cdf, torch.tensor(tau, dtype=torch.float64))])


def _fit_chain_quantiles(loss: str, K: int = 200, steps: int = 700) -> torch.Tensor:
    """K free quantiles fitted by Adam to Monte-Carlo returns of the chain, in the value
    normaliser's units (the targets standardised by their mean and std, as the critic sees
    them), back in return units, sorted."""
    torch.manual_seed(0)
    geo = torch.distributions.Geometric(probs=torch.tensor(HAZARD))

    def sample(n):
        return (REWARD * (1 - GAMMA ** (geo.sample((n,)) + 1)) / (1 - GAMMA)).float()

    ref = sample(100_000)
    mu, sd = ref.mean(), ref.std()
    taus = quantile_taus(K)
    q = torch.zeros(1, K, requires_grad=True)
    opt = torch.optim.Adam([q], lr=0.03)
    for it in range(steps):
        if it == steps // 2:
            opt.param_groups[0]["lr"] = 0.005
        tgt = ((sample(2048) - mu) / sd).reshape(1, -1)
        if loss == "l1":
            value = quantile_l1_loss(q, tgt, taus)
        else:
            value = quantile_huber_loss(q, tgt, taus, kappa=1.0)
        opt.zero_grad()
        value.backward()
        opt.step()
    return torch.sort(q.detach()[0] * sd + mu).values


def _chain_errors(q: torch.Tensor) -> dict[str, float]:
    K = q.shape[0]
    taus = quantile_taus(K)
    out = {}
    for a in (0.05, 0.25, 1.0):
        cv = float((q * cvar_weights_batch(K, torch.tensor([a]))[0]).sum())
        out[f"cvar_{a:g}"] = cv / _chain_cvar(a) - 1
    for t in (0.05, 0.25, 0.5, 0.75, 0.95):
        i = int(t * K)
        out[f"q_{t:g}"] = float(q[i]) / _chain_quantile(float(taus[i])) - 1
    return out


def test_quantile_l1_critic_sees_the_chain_tail_within_5_percent():
    err = _chain_errors(_fit_chain_quantiles("l1"))
    assert all(abs(e) < 0.05 for e in err.values()), err


def test_the_same_fit_with_huber_kappa_1_misses_the_tail():
    err = _chain_errors(_fit_chain_quantiles("huber"))
    assert abs(err["cvar_1"]) < 0.05, err  # the mean is right...
    assert err["cvar_0.05"] > 0.5 and err["cvar_0.25"] > 0.2, err  # ...the tail is pulled up


# -- one run, every alpha: the safe-versus-risky choice at the Go2's scale -------------------

#: safe pays 0.01; risky 0.02 w.p. 0.8 and -0.02 w.p. 0.2: CVaR_alpha(risky) = 0.02 - 0.008 /
#: alpha above alpha = 0.2 (-0.02 below), so safe is better for alpha < 0.8
CHOICE = dict(safe=0.01, win=0.02, p_loss=0.2, loss_low=-0.02, loss_high=-0.02, wait_steps=0)
CHOICE_OBS = torch.tensor([1.0, 0.0, 0.0, 0.0])
GRID = (0.05, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.65, 0.7, 0.75, 0.8, 0.85, 0.9, 0.95, 1.0)


def _choice_run(iters: int, choice: dict | None = None, **alpha_kw) -> Runner:
    cfg = small_cfg("alpha-dppo", env_id="riskloco/RiskChoice-v0", num_envs=64, iters=iters)
    cfg = replace(
        cfg,
        env=RiskChoiceEnvConfig(num_envs=64, **(choice or CHOICE)),
        policy=PolicyConfig(hidden_dims=(32, 32)),
        alpha_dppo=AlphaDPPOConfig(**{"num_quantiles": 50, "switch_share": 0.0, **alpha_kw}),
    )
    r = Runner(cfg.env.make(cfg.seed), cfg, None)
    r.learn()
    return r


def _choice_means(r: Runner, grid=GRID) -> torch.Tensor:
    """The deterministic action at the choice, per alpha of the grid (> 0: risky)."""
    al = torch.tensor(grid)
    x = torch.cat([CHOICE_OBS.expand(len(al), 4), alpha_feature(al).unsqueeze(-1)], -1)
    with torch.no_grad():
        return r.model.act_mean(r.algo.obs_norm(x))[:, 0]


def test_one_run_picks_risky_at_alpha_1_and_safe_at_small_alpha():
    m = _choice_means(_choice_run(150))
    by = dict(zip(GRID, m.tolist()))
    assert by[1.0] > 0 and by[0.95] > 0, by
    assert all(by[a] < 0 for a in GRID if a <= 0.5), by


@pytest.mark.slow
def test_one_run_switches_where_cvar_says():
    """The switch point (CVaR's: 0.8) is found in [0.65, 0.95] and the risky choice never
    comes back as alpha falls."""
    m = _choice_means(_choice_run(300))
    risky = (m > 0).tolist()
    by = dict(zip(GRID, m.tolist()))
    assert all(risky[i] <= risky[i + 1] for i in range(len(GRID) - 1)), by  # non-increasing
    switch = min(a for a, rk in zip(GRID, risky) if rk)
    assert 0.65 <= switch <= 0.95, by


def test_cvar_in_gae_is_nearly_risk_neutral_where_the_premium_is_not():
    """alpha fixed at 0.05 (DPPO's mechanism) on the same choice: with the value CVaR_alpha in
    GAE(0.95) the later TD errors (positive in the mean: V is below the mean) give back what
    the choice's bootstrap took, and the policy goes risky; the premium advantage goes safe."""
    kw = {"sampling": "fixed", "num_quantiles": 50}
    runs = {}
    for adv in ("premium", "cvar_gae"):
        r = _choice_run_fixed(120, 0.05, advantage=adv, **kw)
        with torch.no_grad():
            runs[adv] = r.model.act_mean(r.algo.obs_norm(CHOICE_OBS[None]))[0, 0].item()
    assert runs["premium"] < 0 < runs["cvar_gae"], runs


def _choice_run_fixed(iters: int, alpha: float, **alpha_kw) -> Runner:
    cfg = small_cfg(
        "alpha-dppo", env_id="riskloco/RiskChoice-v0", num_envs=64, iters=iters, alpha=alpha
    )
    cfg = replace(
        cfg,
        env=RiskChoiceEnvConfig(num_envs=64, **CHOICE),
        policy=PolicyConfig(hidden_dims=(32, 32)),
        alpha_dppo=AlphaDPPOConfig(**alpha_kw),
    )
    r = Runner(cfg.env.make(cfg.seed), cfg, None)
    r.learn()
    return r


def test_on_a_deterministic_choice_the_policy_does_not_depend_on_alpha():
    """No risk (p_loss 0): the risky branch always wins 0.02 > 0.01, so every alpha takes it:
    the probability of the risky action, Phi(mean / std), is at least 0.95 at every alpha of
    the grid (how far past 0 the mean sits changes nothing in this env)."""
    r = _choice_run(100, choice={**CHOICE, "p_loss": 0.0})
    m = _choice_means(r)
    std = torch.exp(r.model.log_std.detach())[0]
    p_risky = torch.distributions.Normal(0.0, 1.0).cdf(m / std)
    assert (p_risky >= 0.95).all(), dict(zip(GRID, p_risky.tolist()))


# -- alpha fixed for every env: DPPO -----------------------------------------------------------


@pytest.mark.parametrize("loss", ["huber", "l1"])
def test_fixed_alpha_is_dppo_parameter_for_parameter(loss):
    base = small_cfg("dppo", iters=3, alpha=0.25)
    dppo = replace(base, dppo=DPPOConfig(num_quantiles=16, loss=loss))
    alpha = replace(
        base,
        algo="alpha-dppo",
        alpha_dppo=AlphaDPPOConfig(
            sampling="fixed", num_quantiles=16, loss=loss, advantage="cvar_gae"
        ),
    )
    params = []
    for cfg in (dppo, alpha):
        r = Runner(tiny_env(cfg), cfg, None)
        r.learn()
        params.append(params_vector(r.model))
    assert torch.equal(params[0], params[1])


# -- bookkeeping: switches, calibration logs, the alpha feature in the nets ------------------


def test_switches_cut_the_learner_segment_and_redraw_alpha():
    cfg = small_cfg("alpha-dppo", num_envs=32, iters=2)
    cfg = replace(
        cfg, alpha_dppo=AlphaDPPOConfig(num_quantiles=8, switch_share=1.0, switch_steps=(2, 3))
    )
    r = Runner(tiny_env(cfg), cfg, None)
    algo = r.algo
    env = r.env
    obs, cobs, _ = env.reset()
    for _ in range(cfg.ppo.num_steps):
        a = algo.act(obs, cobs)
        obs, cobs, rew, term, trunc, info = env.step(a)
        algo.process_env_step(rew, term, trunc, info)
    ro = algo.storage.data
    # a switch every 2-3 steps: many learner-only segment ends, each with a bootstrap value
    cut = ro.truncated & ~ro.terminated
    assert cut.sum() > cfg.env.num_envs, int(cut.sum())
    assert torch.isfinite(ro.final_values[cut]).all()
    # the alpha changes exactly where the learner's segment ends (the step after a cut)
    changed = algo.step_alpha[1:] != algo.step_alpha[:-1]
    assert (cut[:-1] | ro.terminated[:-1] | ro.truncated[:-1])[changed].all()


def test_the_nets_read_alpha():
    cfg = small_cfg("alpha-dppo", num_envs=8, iters=1)
    cfg = replace(cfg, alpha_dppo=AlphaDPPOConfig(num_quantiles=8))
    r = Runner(tiny_env(cfg), cfg, None)
    x = torch.zeros(2, r.model.num_obs)
    xc = torch.zeros(2, r.model.num_critic_obs)
    x[1, -1] = xc[1, -1] = 1.0  # alpha = 1 against alpha = alpha_min
    with torch.no_grad():
        a = r.model.act_mean(x)
        c = r.model.critic_out(xc)
    assert not torch.allclose(a[0], a[1]) and not torch.allclose(c[0], c[1])


# -- alpha bound where the policy is used ----------------------------------------------------


@pytest.fixture(scope="module")
def conditioned_ckpt(tmp_path_factory):
    root = tmp_path_factory.mktemp("alpha")
    cfg = small_cfg("alpha-dppo", num_envs=8, iters=2, runner={"log_dir": str(root)})
    cfg = replace(cfg, alpha_dppo=AlphaDPPOConfig(num_quantiles=8))
    r = Runner(tiny_env(cfg), cfg, root / "run")
    r.learn()
    return root / "run" / "checkpoints" / "last.pt", r


def test_a_conditioned_checkpoint_is_a_family(conditioned_ckpt):
    from riskloco.rl.checkpoint import expand_alpha_specs, load_policy

    path, r = conditioned_ckpt
    obs = torch.randn(5, r.model.num_obs - 1)
    for a in (0.05, 0.25, 1.0):
        pol = load_policy(f"{path}@{a}")
        assert pol.alpha == a and pol.name.endswith(f"@{a:g}")
        x = torch.cat([obs, alpha_feature(torch.full((5,), a)).unsqueeze(-1)], -1)
        with torch.no_grad():
            want = r.model.act_mean(r.algo.obs_norm(x))
        assert torch.allclose(pol(obs), want, atol=1e-6)
    assert not torch.allclose(load_policy(path, 0.05)(obs), load_policy(path, 1.0)(obs))
    assert expand_alpha_specs([f"{path}@0.05,0.25,1", "x.pt"]) == [
        f"{path}@0.05",
        f"{path}@0.25",
        f"{path}@1",
        "x.pt",
    ]


def test_alpha_binding_errors(conditioned_ckpt, tmp_path):
    from riskloco.rl.checkpoint import CheckpointError, load_policy

    path, _ = conditioned_ckpt
    with pytest.raises(CheckpointError, match=r"for every alpha: give its risk level as .*@ALPHA"):
        load_policy(path)
    with pytest.raises(ValueError, match=r"must be in \(0, 1\]"):
        load_policy(f"{path}@1.5")
    with pytest.raises(ValueError, match="must be a number"):
        load_policy(f"{path}@abc")
    plain = small_cfg("ppo", num_envs=8, iters=1, runner={"log_dir": str(tmp_path)})
    Runner(tiny_env(plain), plain, tmp_path / "ppo").learn()
    with pytest.raises(CheckpointError, match="only an alpha-conditioned checkpoint"):
        load_policy(f"{tmp_path / 'ppo' / 'checkpoints' / 'last.pt'}@0.25")


def test_onnx_takes_alpha_as_an_input(conditioned_ckpt, tmp_path):
    import onnxruntime as ort

    from riskloco.rl.checkpoint import load_policy
    from riskloco.rl.export import export_onnx

    path, r = conditioned_ckpt
    out = export_onnx(path, tmp_path / "p.onnx", verbose=False)
    sess = ort.InferenceSession(str(out), providers=["CPUExecutionProvider"])
    assert [i.name for i in sess.get_inputs()] == ["obs", "alpha"]
    obs = torch.randn(4, r.model.num_obs - 1)
    for a in (0.05, 0.3, 1.0):
        got = sess.run(None, {"obs": obs.numpy(), "alpha": torch.full((4, 1), a).numpy()})[0]
        want = load_policy(path, a)(obs).numpy()
        assert abs(got - want).max() < 1e-4, a
    with pytest.raises(ValueError, match="takes alpha as an input"):
        export_onnx(f"{path}@0.25", tmp_path / "q.onnx", verbose=False)


def test_per_bin_speed_and_tracking_error_are_episode_means_of_info_walk():
    """Each ended episode logs the mean over its steps of ``info["walk"]`` (speed, tracking
    error); fed the env's own alpha as speed and twice it as error, each bin's speed is its
    episodes' alpha mean and the error twice that."""
    cfg = small_cfg("alpha-dppo", num_envs=64, iters=1, num_steps=48)  # episodes: <= 40 steps
    cfg = replace(cfg, alpha_dppo=AlphaDPPOConfig(num_quantiles=8, switch_share=0.0))
    r = Runner(tiny_env(cfg), cfg, None)
    algo, env = r.algo, r.env
    obs, cobs, _ = env.reset()
    for _ in range(cfg.ppo.num_steps):
        a = algo.act(obs, cobs)
        obs, cobs, rew, term, trunc, info = env.step(a)
        a_now = algo.env_alpha.clone()
        info = {**info, "walk": torch.stack([a_now, 2.0 * a_now], -1)}
        algo.process_env_step(rew, term, trunc, info)
    rows = torch.cat(algo._ended)
    logs = algo.alpha_logs()
    b = alpha_bins_of(rows[:, 0], algo.edges)
    seen = 0
    for i in range(algo.ac.alpha_bins):
        mine = rows[b == i]
        if mine.shape[0] == 0:
            assert f"alpha/b{i}/speed" not in logs
            continue
        seen += 1
        assert logs[f"alpha/b{i}/speed"] == pytest.approx(mine[:, 0].mean().item(), rel=1e-5)
        assert logs[f"alpha/b{i}/tracking_error"] == pytest.approx(
            2.0 * mine[:, 0].mean().item(), rel=1e-5
        )
    assert seen >= 2
    # an env without info["walk"] (the tiny envs) logs neither
    algo.compute_returns(cobs)
    for _ in range(cfg.ppo.num_steps):
        obs, cobs, rew, term, trunc, info = env.step(algo.act(obs, cobs))
        algo.process_env_step(rew, term, trunc, info)
    assert not any(k.endswith("/speed") for k in algo.alpha_logs())
