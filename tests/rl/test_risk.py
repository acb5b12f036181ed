import math
from dataclasses import replace

import pytest
import torch

from riskloco.rl.risk import (
    LagrangianConfig,
    LagrangianState,
    check_alpha,
    cvar,
    cvar_ru,
    lagrangian_grads,
    lagrangian_step,
    update_beta,
    update_eta,
    update_lambda,
    var,
)

N = 200_000


def _normal_cdf_inv(p: float) -> float:
    return math.sqrt(2) * torch.erfinv(torch.tensor(2 * p - 1, dtype=torch.float64)).item()


@pytest.mark.parametrize("alpha", [0.05, 0.1, 0.25, 0.5, 1.0])
def test_uniform_closed_form(alpha):
    x = torch.rand(N, generator=torch.Generator().manual_seed(0), dtype=torch.float64)
    assert var(x, alpha).item() == pytest.approx(alpha, abs=5e-3)
    assert cvar(x, alpha).item() == pytest.approx(alpha / 2, abs=5e-3)


@pytest.mark.parametrize("alpha", [0.05, 0.1, 0.25, 0.5])
def test_normal_closed_form(alpha):
    mu, sigma = 1.5, 2.0
    x = mu + sigma * torch.randn(N, generator=torch.Generator().manual_seed(1), dtype=torch.float64)
    z = _normal_cdf_inv(alpha)
    phi = math.exp(-0.5 * z * z) / math.sqrt(2 * math.pi)
    assert var(x, alpha).item() == pytest.approx(mu + sigma * z, abs=0.04)
    assert cvar(x, alpha).item() == pytest.approx(mu - sigma * phi / alpha, abs=0.05)


@pytest.mark.parametrize("alpha", [0.1, 0.25, 0.5, 0.9])
def test_exponential_closed_form(alpha):
    u = torch.rand(N, generator=torch.Generator().manual_seed(2), dtype=torch.float64)
    x = -torch.log1p(-u)  # Exp(1)
    assert var(x, alpha).item() == pytest.approx(-math.log(1 - alpha), abs=0.03)
    expected = 1 + (1 - alpha) * math.log(1 - alpha) / alpha
    assert cvar(x, alpha).item() == pytest.approx(expected, abs=0.01)


def test_small_sample_exact_values():
    x = torch.tensor([5.0, 1.0, 3.0, 2.0, 4.0])
    # alpha N = 1.5: worst sample at weight 1/5, the next at 0.1 -> (1 * .2 + 2 * .1) / .3
    assert var(x, 0.3).item() == 2.0
    assert cvar(x, 0.3).item() == pytest.approx((0.2 + 0.2) / 0.3)
    assert var(x, 0.2).item() == 1.0 and cvar(x, 0.2).item() == 1.0
    assert cvar(x, 1.0).item() == pytest.approx(3.0)
    assert var(x, 1.0).item() == 5.0
    # float noise: 0.3 * 10 must give k = 3
    y = torch.arange(10.0)
    assert var(y, 0.3).item() == 2.0


@pytest.mark.parametrize("seed", range(5))
@pytest.mark.parametrize("alpha", [0.01, 0.1, 0.33, 0.7, 1.0])
def test_sorted_tail_equals_rockafellar_uryasev(seed, alpha):
    g = torch.Generator().manual_seed(seed)
    n = int(torch.randint(1, 300, (1,), generator=g))
    x = torch.randn(n, generator=g, dtype=torch.float64) * 3
    c = cvar(x, alpha)
    assert cvar_ru(x, alpha).item() == pytest.approx(c.item(), abs=1e-9)
    # brute-force supremum of the RU objective: piecewise linear and concave in eta, so the
    # sup is attained at a sample point
    objective = torch.stack([cvar_ru(x, alpha, eta=e) for e in x])
    assert objective.max().item() == pytest.approx(c.item(), abs=1e-9)


@pytest.mark.parametrize("bad", [0.0, -0.1, 1.5, float("nan")])
def test_alpha_outside_range_raises(bad):
    with pytest.raises(ValueError, match="alpha"):
        check_alpha(bad)
    with pytest.raises(ValueError, match="alpha"):
        cvar(torch.ones(3), bad)


def test_grads_match_equations():
    d = torch.tensor([-2.0, 0.0, 1.0, 3.0])
    g_eta, g_lam = lagrangian_grads(d, eta=0.5, lam=0.2, beta=1.0, alpha=0.25)
    assert g_eta == pytest.approx(-0.2 + 0.2 / 0.25 * 0.5)
    assert g_lam == pytest.approx(1.0 - 0.5 + ((2.5 + 0.5) / 4) / 0.25)


@pytest.mark.parametrize("opt", ["sgd", "adam"])
@pytest.mark.parametrize("alpha", [0.1, 0.25, 0.5])
def test_eta_converges_to_var_for_fixed_sample(opt, alpha):
    x = torch.randn(2000, generator=torch.Generator().manual_seed(3))
    cfg = LagrangianConfig(eta_optimizer=opt, lr_eta=0.5 if opt == "sgd" else 0.05)
    st = LagrangianState(eta=3.0, lam=0.2)
    target = var(x, alpha).item()
    for i in range(3000):
        g, _ = lagrangian_grads(x, st.eta, st.lam, st.beta, alpha)
        lr_scale = 1.0 / (1 + i / 300)  # decaying steps settle inside the quantile's gap
        st = update_eta(st, g, replace(cfg, lr_eta=cfg.lr_eta * lr_scale))
    spacing = (torch.sort(x).values[1:] - torch.sort(x).values[:-1]).abs().max().item()
    assert abs(st.eta - target) < max(0.02, spacing)


def test_eta_frozen_when_lambda_zero():
    x = torch.randn(100)
    st = LagrangianState(eta=2.0, lam=0.0)
    for opt in ("sgd", "adam"):
        g, _ = lagrangian_grads(x, st.eta, st.lam, st.beta, 0.1)
        assert g == 0.0
        assert update_eta(st, g, LagrangianConfig(eta_optimizer=opt)).eta == 2.0


def test_lambda_clamp_and_warmup():
    cfg = LagrangianConfig(lr_lam=1.0, lam_max=0.25, lam_warmup_iters=3)
    st = LagrangianState(lam=0.1)
    assert update_lambda(st, 10.0, cfg, iteration=1).lam == 0.0  # warm-up holds 0
    assert update_lambda(st, 10.0, cfg, iteration=3).lam == 0.25
    assert update_lambda(st, -10.0, cfg, iteration=3).lam == 0.0


def test_beta_ema():
    st = update_beta(LagrangianState(beta=1.0), 2.0, LagrangianConfig())
    assert st.beta == pytest.approx(0.3 * 2.0 + 0.7 * 1.0)


def test_lagrangian_step_order_and_init():
    x = torch.arange(10.0)
    cfg = LagrangianConfig(eta_optimizer="sgd", lr_eta=0.1, lr_lam=0.1)
    st, logs = lagrangian_step(LagrangianState(lam=0.2), x, 0.3, cfg, iteration=0)
    # first batch: eta = beta = VaR_0.3 = 2; then eta step, lambda step at the new eta, beta EMA
    g_eta = -0.2 + 0.2 / 0.3 * 0.3
    eta = 2.0 - 0.1 * g_eta
    g_lam = 2.0 - eta + torch.clamp(eta - x, min=0).mean().item() / 0.3
    assert st.eta == pytest.approx(eta)
    assert st.lam == pytest.approx(min(max(0.2 + 0.1 * g_lam, 0), 0.25))
    assert st.beta == pytest.approx(2.0)
    assert logs["var"] == 2.0
    assert LagrangianState.from_dict(st.to_dict()) == st
