import numpy as np
import pytest
import torch

from riskloco.rl.networks import ActorCritic, RunningNorm, gaussian_log_prob, quantile_taus


def test_running_norm_matches_full_batch_statistics():
    g = torch.Generator().manual_seed(0)
    chunks = [torch.randn(n, 3, generator=g) * 2 + 1 for n in (5, 17, 1, 40)]
    norm = RunningNorm(3)
    for c in chunks:
        norm.update(c)
    allx = torch.cat(chunks).numpy().astype(np.float64)
    assert np.allclose(norm.mean.numpy(), allx.mean(0))
    assert np.allclose(norm.var.numpy(), allx.var(0))
    assert norm.count.item() == len(allx)
    y = norm(torch.cat(chunks))
    assert torch.allclose(y.mean(0), torch.zeros(3), atol=1e-5)
    assert torch.allclose(y.std(0, unbiased=False), torch.ones(3), atol=1e-4)
    assert norm(torch.full((1, 3), 1e6)).max().item() == norm.clip
    sd = norm.state_dict()
    n2 = RunningNorm(3)
    n2.load_state_dict(sd)
    assert torch.equal(n2(allx_t := torch.cat(chunks)), norm(allx_t))


def test_log_prob_and_entropy_match_torch():
    ac = ActorCritic(4, 5, 2, (8,), (8,))
    obs = torch.randn(6, 4)
    a, logp, mean = ac.sample(obs)
    d = torch.distributions.Normal(mean, ac.log_std.exp())
    assert torch.allclose(logp, d.log_prob(a).sum(-1), atol=1e-5)
    assert torch.allclose(gaussian_log_prob(a, mean, ac.log_std), logp)
    assert ac.entropy().item() == pytest.approx(d.entropy().sum(-1)[0].item(), abs=1e-5)
    assert ac.critic_out(torch.randn(6, 5)).shape == (6, 1)
    assert torch.exp(ac.log_std).tolist() == pytest.approx([1.0, 1.0])


def test_quantile_taus():
    assert quantile_taus(4).tolist() == pytest.approx([0.125, 0.375, 0.625, 0.875])
