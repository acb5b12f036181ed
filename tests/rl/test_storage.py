import pytest
import torch

from riskloco.rl.losses import clipped_surrogate, clipped_value_loss, gaussian_kl
from riskloco.rl.storage import (
    adapt_lr,
    compute_gae,
    segment_returns,
    spread_from_segment_end,
    spread_from_segment_start,
)

F = torch.zeros(3, 1, dtype=torch.bool)


def _col(*v):
    return torch.tensor(v, dtype=torch.float64).unsqueeze(-1)


def _gae(rew, val, term, trunc, last, final, g=0.9, lam=0.8):
    return compute_gae(
        rew, val, term, trunc, torch.tensor([last], dtype=torch.float64), final, g, lam
    )


def test_gae_hand_computed_no_done():
    adv, ret = _gae(_col(1, 2, 3), _col(0.5, 1, 1.5), F, F, 2.0, _col(0, 0, 0))
    # deltas 1.4, 2.35, 3.3; A = delta + 0.72 A_next
    assert adv[:, 0].tolist() == pytest.approx(
        [1.4 + 0.72 * (2.35 + 0.72 * 3.3), 2.35 + 0.72 * 3.3, 3.3]
    )
    assert ret[:, 0].tolist() == pytest.approx((adv[:, 0] + torch.tensor([0.5, 1, 1.5])).tolist())


def test_gae_timeout_bootstraps_with_final_value():
    trunc = F.clone()
    trunc[1] = True
    adv, _ = _gae(_col(1, 2, 3), _col(0.5, 1, 1.5), F, trunc, 2.0, _col(0, 10.0, 0))
    # step 1 is a time-out: delta = 2 + 0.9 * V(final) - 1 = 10, trace cut there
    assert adv[:, 0].tolist() == pytest.approx([1.4 + 0.72 * 10.0, 10.0, 3.3])


def test_gae_termination_cuts_with_zero():
    term = F.clone()
    term[1] = True
    adv, _ = _gae(_col(1, 2, 3), _col(0.5, 1, 1.5), term, F, 2.0, _col(0, 10.0, 0))
    assert adv[:, 0].tolist() == pytest.approx([1.4 + 0.72 * 1.0, 1.0, 3.3])


def test_gae_lambda_limits_closed_form():
    g = torch.Generator().manual_seed(0)
    T, N, gamma = 6, 4, 0.95
    r = torch.randn(T, N, generator=g, dtype=torch.float64)
    v = torch.randn(T, N, generator=g, dtype=torch.float64)
    last = torch.randn(N, generator=g, dtype=torch.float64)
    z = torch.zeros(T, N, dtype=torch.bool)
    _, ret1 = compute_gae(r, v, z, z, last, torch.zeros(T, N, dtype=torch.float64), gamma, 1.0)
    disc = gamma ** torch.arange(T, dtype=torch.float64)
    for t in range(T):
        mc = (r[t:] * disc[: T - t, None]).sum(0) + gamma ** (T - t) * last
        assert torch.allclose(ret1[t], mc)
    adv0, _ = compute_gae(r, v, z, z, last, torch.zeros(T, N, dtype=torch.float64), gamma, 0.0)
    nxt = torch.cat([v[1:], last[None]])
    assert torch.allclose(adv0, r + gamma * nxt - v)


def test_segment_returns_and_spreading():
    r = _col(1, 1, 1, 1)
    term = torch.tensor([[False], [True], [False], [False]])
    z = torch.zeros_like(term)
    G = segment_returns(
        r, term, z, torch.tensor([5.0], dtype=torch.float64), torch.zeros_like(r), 0.5
    )
    assert G[:, 0].tolist() == pytest.approx([1.5, 1.0, 2.75, 3.5])
    G2 = segment_returns(
        r, z, term, torch.tensor([5.0], dtype=torch.float64), _col(0, 4, 0, 0), 0.5
    )
    assert G2[:, 0].tolist() == pytest.approx([2.5, 3.0, 2.75, 3.5])  # time-out: 1 + 0.5 * 4
    per, start = spread_from_segment_start(G, term)
    assert per[:, 0].tolist() == pytest.approx([1.5, 1.5, 2.75, 2.75])
    assert start[:, 0].tolist() == [True, False, True, False]
    per_e, end = spread_from_segment_end(G, term)
    assert per_e[:, 0].tolist() == pytest.approx([1.0, 1.0, 3.5, 3.5])
    assert end[:, 0].tolist() == [False, True, False, True]


def test_clipped_surrogate_hand_values():
    ratio = torch.tensor([0.5, 1.5, 1.0, 0.5])
    adv = torch.tensor([1.0, 1.0, -1.0, -1.0])
    # min(rA, clip(r)A): 0.5, 1.2, -1, min(-0.5, -0.8) = -0.8
    assert clipped_surrogate(ratio, adv, 0.2).item() == pytest.approx(-(0.5 + 1.2 - 1.0 - 0.8) / 4)


def test_clipped_value_loss():
    pred, old, tgt = torch.tensor([0.1, 3.0]), torch.tensor([1.0, 0.0]), torch.tensor([0.0, 0.0])
    # sample 0: unclipped 0.01, clipped pred 0.8 -> 0.64; sample 1: 9 vs 0.04 -> 9
    assert clipped_value_loss(pred, old, tgt, 0.2).item() == pytest.approx((0.64 + 9.0) / 2)
    assert clipped_value_loss(pred, old, tgt, None).item() == pytest.approx((0.01 + 9.0) / 2)


def test_gaussian_kl_matches_torch():
    g = torch.Generator().manual_seed(0)
    m0, m1 = torch.randn(5, 3, generator=g), torch.randn(5, 3, generator=g)
    s0, s1 = torch.randn(3, generator=g) * 0.3, torch.randn(3, generator=g) * 0.3
    ref = torch.distributions.kl_divergence(
        torch.distributions.Normal(m0, s0.exp()), torch.distributions.Normal(m1, s1.exp())
    ).sum(-1)
    assert torch.allclose(gaussian_kl(m0, s0, m1, s1), ref, atol=1e-6)


def test_adapt_lr():
    assert adapt_lr(1e-3, 0.05, 0.01) == pytest.approx(1e-3 / 1.5)
    assert adapt_lr(1e-3, 0.001, 0.01) == pytest.approx(1.5e-3)
    assert adapt_lr(1e-3, 0.01, 0.01) == 1e-3
    assert adapt_lr(1e-2, 0.0, 0.01) == 1e-2
    assert adapt_lr(1e-5, 1.0, 0.01) == 1e-5
