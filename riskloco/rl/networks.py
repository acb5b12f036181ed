"""Networks: MLP actor-critic (Gaussian policy with a state-independent log-std), a scalar or
quantile critic head, and a running (Welford) normaliser kept in the checkpoint."""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from torch import Tensor, nn

__all__ = [
    "RunningNorm",
    "make_activation",
    "mlp",
    "ActorCritic",
    "FiLMMLP",
    "alpha_feature",
    "quantile_taus",
    "gaussian_log_prob",
]

_ACTIVATIONS = {"elu": nn.ELU, "relu": nn.ReLU, "tanh": nn.Tanh, "silu": nn.SiLU}
_LOG_2PI = math.log(2.0 * math.pi)


class RunningNorm(nn.Module):
    """Running mean / variance over a batch axis (Chan et al.'s parallel Welford update).

    State lives in buffers (``mean[D]``, ``var[D]``, ``count[]``) so it is saved with the
    module's state_dict. ``forward(x[..., D])`` returns ``clamp((x - mean) / sqrt(var + eps),
    -clip, clip)``; ``update(x[B, D])`` folds a batch into the statistics.
    """

    def __init__(self, dim: int, eps: float = 1e-8, clip: float = 10.0):
        super().__init__()
        self.dim, self.eps, self.clip = int(dim), float(eps), float(clip)
        self.register_buffer("mean", torch.zeros(dim, dtype=torch.float64))
        self.register_buffer("var", torch.ones(dim, dtype=torch.float64))
        self.register_buffer("count", torch.zeros((), dtype=torch.float64))

    @torch.no_grad()
    def update(self, x: Tensor) -> None:
        """Fold x[B, D] (or [B]) into the running statistics."""
        x = x.reshape(-1, self.dim).double()
        b = x.shape[0]
        if b == 0:
            return
        b_mean = x.mean(0)
        b_var = x.var(0, unbiased=False)
        tot = self.count + b
        delta = b_mean - self.mean
        new_mean = self.mean + delta * (b / tot)
        m2 = self.var * self.count + b_var * b + delta.pow(2) * self.count * b / tot
        self.mean.copy_(new_mean)
        self.var.copy_(m2 / tot)
        self.count.copy_(tot)

    def std(self) -> Tensor:
        return torch.sqrt(self.var + self.eps)

    def forward(self, x: Tensor) -> Tensor:
        mean = self.mean.to(x.dtype)
        std = self.std().to(x.dtype)
        return torch.clamp((x - mean) / std, -self.clip, self.clip)

    def normalize(self, x: Tensor) -> Tensor:
        """Affine map without clipping (value normalisation)."""
        return (x - self.mean.to(x.dtype)) / self.std().to(x.dtype)

    def denormalize(self, x: Tensor) -> Tensor:
        return x * self.std().to(x.dtype) + self.mean.to(x.dtype)


def make_activation(name: str) -> nn.Module:
    """The hidden layers' activation module ``name`` (elu, relu, tanh, silu).

    Raises:
        ValueError: an unknown name, listing the allowed ones."""
    if name not in _ACTIVATIONS:
        raise ValueError(f"activation must be one of {sorted(_ACTIVATIONS)}, got {name!r}")
    return _ACTIVATIONS[name]()


def mlp(in_dim: int, hidden: Sequence[int], out_dim: int, activation: str = "elu") -> nn.Sequential:
    """in_dim -> hidden... (activation after each) -> out_dim (linear)."""
    make_activation(activation)  # the name is checked before any layer is built
    layers: list[nn.Module] = []
    d = in_dim
    for h in hidden:
        layers += [nn.Linear(d, int(h)), make_activation(activation)]
        d = int(h)
    layers.append(nn.Linear(d, out_dim))
    return nn.Sequential(*layers)


#: the risk level's feature spans [ALPHA_FLOOR, 1]: a = log(alpha / floor) / log(1 / floor)
ALPHA_FLOOR = 0.05


def alpha_feature(alpha: Tensor | float, floor: float = ALPHA_FLOOR) -> Tensor:
    """The conditioning input of a risk level: a = log(alpha / floor) / log(1 / floor), 0 at
    alpha = floor and 1 at alpha = 1 (below the floor it goes negative). alpha[...] -> [...]."""
    a = torch.as_tensor(alpha, dtype=torch.float32)
    return torch.log(a / floor) / math.log(1.0 / floor)


class FiLMMLP(nn.Module):
    """An MLP conditioned on a scalar c through FiLM on every hidden layer.

    ``forward(x[B, D + 1])``: the last column is c; its features phi(c) = [c, cos(pi k c)]
    for k = 1..n_fourier enter the first layer beside x[:, :D] and set, per hidden layer l, a
    scale and a shift, h_l = act(W_l h_{l-1} + b_l) * (1 + g_l(phi)) + s_l(phi), with g and s
    one linear map of phi. So no layer's output is independent of c unless the map learns
    it. Returns [B, out_dim].
    """

    def __init__(
        self,
        in_dim: int,
        hidden: Sequence[int],
        out_dim: int,
        activation: str = "elu",
        n_fourier: int = 4,
    ):
        super().__init__()
        make_activation(activation)
        self.in_dim, self.hidden = int(in_dim), [int(h) for h in hidden]
        self.register_buffer("freqs", math.pi * torch.arange(1, n_fourier + 1, dtype=torch.float32))
        n_phi = 1 + n_fourier
        dims = [self.in_dim + n_phi, *self.hidden]
        self.layers = nn.ModuleList(nn.Linear(a, b) for a, b in zip(dims[:-1], dims[1:]))
        self.acts = nn.ModuleList(make_activation(activation) for _ in self.hidden)
        self.film = nn.Linear(n_phi, 2 * sum(self.hidden))
        with torch.no_grad():  # start near the plain MLP, every scale and shift live
            self.film.weight.mul_(0.1)
            self.film.bias.zero_()
        self.out = nn.Linear(dims[-1], out_dim)

    def features(self, c: Tensor) -> Tensor:
        """phi(c[B, 1]) -> [B, 1 + n_fourier]."""
        return torch.cat([c, torch.cos(c * self.freqs)], -1)

    def forward(self, x: Tensor) -> Tensor:
        phi = self.features(x[..., -1:])
        film = self.film(phi).split([h for h in self.hidden for _ in (0, 1)], -1)
        h = torch.cat([x[..., :-1], phi], -1)
        for i, (layer, act) in enumerate(zip(self.layers, self.acts)):
            h = act(layer(h)) * (1.0 + film[2 * i]) + film[2 * i + 1]
        return self.out(h)

    def __getitem__(self, i: int) -> nn.Module:
        """``net[-1]``: the output layer (as for the plain MLP's ``nn.Sequential``)."""
        if i != -1:
            raise IndexError("a FiLMMLP exposes its output layer only, as net[-1]")
        return self.out


def quantile_taus(n: int) -> Tensor:
    """Quantile midpoints tau_i = (2i + 1) / (2n), i = 0..n-1. Returns [n]."""
    return (2 * torch.arange(n, dtype=torch.float32) + 1) / (2 * n)


def gaussian_log_prob(actions: Tensor, mean: Tensor, log_std: Tensor) -> Tensor:
    """Diagonal Gaussian log-density summed over the action axis.

    Args: actions[B, A], mean[B, A], log_std[A]. Returns [B].
    """
    z = (actions - mean) * torch.exp(-log_std)
    return -0.5 * (z * z).sum(-1) - log_std.sum() - 0.5 * _LOG_2PI * actions.shape[-1]


class ActorCritic(nn.Module):
    """Separate MLP actor and critic. The actor reads (normalised) obs, the critic reads
    (normalised) critic_obs: asymmetric actor-critic.

    ``critic_outputs`` = 1 for a scalar value, K for a K-quantile critic (DPPO).
    ``conditioned``: both nets are :class:`FiLMMLP` whose input's last column is the
    condition (the risk level's feature, alpha-DPPO); num_obs and num_critic_obs count it.
    """

    def __init__(
        self,
        num_obs: int,
        num_critic_obs: int,
        num_actions: int,
        actor_hidden: Sequence[int] = (128, 128, 128),
        critic_hidden: Sequence[int] = (128, 128, 128),
        activation: str = "elu",
        init_std: float = 1.0,
        critic_outputs: int = 1,
        conditioned: bool = False,
    ):
        super().__init__()
        self.num_obs, self.num_critic_obs, self.num_actions = num_obs, num_critic_obs, num_actions
        self.critic_outputs = int(critic_outputs)
        self.conditioned = bool(conditioned)
        if self.conditioned:
            self.actor = FiLMMLP(num_obs - 1, actor_hidden, num_actions, activation)
            self.critic = FiLMMLP(
                num_critic_obs - 1, critic_hidden, self.critic_outputs, activation
            )
        else:
            self.actor = mlp(num_obs, actor_hidden, num_actions, activation)
            self.critic = mlp(num_critic_obs, critic_hidden, self.critic_outputs, activation)
        self.log_std = nn.Parameter(torch.full((num_actions,), math.log(init_std)))
        # small last actor layer: actions start near 0 with the exploration set by the std
        with torch.no_grad():
            self.actor[-1].weight.mul_(0.01)
            self.actor[-1].bias.zero_()

    def act_mean(self, obs: Tensor) -> Tensor:
        """obs[B, O] -> action mean [B, A]."""
        return self.actor(obs)

    def critic_out(self, critic_obs: Tensor) -> Tensor:
        """critic_obs[B, C] -> [B, K] raw critic outputs (K = critic_outputs)."""
        return self.critic(critic_obs)

    def sample(self, obs: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """obs[B, O] -> (actions[B, A], log_prob[B], mean[B, A]) from the Gaussian policy."""
        mean = self.actor(obs)
        std = torch.exp(self.log_std)
        actions = mean + std * torch.randn_like(mean)
        return actions, gaussian_log_prob(actions, mean, self.log_std), mean

    def entropy(self) -> Tensor:
        """Entropy of the state-independent diagonal Gaussian, [] (same for every state)."""
        return self.log_std.sum() + 0.5 * self.num_actions * (1.0 + _LOG_2PI)
