"""The networks of AGSA: MLPs, the learner's actors and twin critics, Q_g and r_psi.

Every network is a plain ``nn.Module`` over float32 tensors shaped (batch, features).
Widths come from the config's ``hidden`` tuples (Table 7: (256, 256)); nothing here
has a default hyperparameter of its own.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn


def mlp(in_dim: int, out_dim: int, hidden: Sequence[int], layer_norm: bool = False) -> nn.Sequential:
    """in_dim -> hidden... -> out_dim with ReLU between layers and a linear output.

    ``layer_norm`` puts a LayerNorm between each hidden Linear and its ReLU (RLPD's critic, Ball et al.
    2023, who use it against value divergence at many updates per env step; not measured here).
    """
    layers: list[nn.Module] = []
    last = in_dim
    for width in hidden:
        layers += [nn.Linear(last, width), *([nn.LayerNorm(width)] if layer_norm else []), nn.ReLU()]
        last = width
    layers.append(nn.Linear(last, out_dim))
    return nn.Sequential(*layers)


class DeterministicActor(nn.Module):
    """TD3's pi_l(s): tanh-squashed mean action in [-1, 1]^act_dim."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: Sequence[int]) -> None:
        super().__init__()
        self.net = mlp(obs_dim, act_dim, hidden)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return torch.tanh(self.net(obs))


LOG_STD_MIN, LOG_STD_MAX = -5.0, 2.0  # CleanRL's SAC bounds; keep the policy's std in a sane range


class GaussianActor(nn.Module):
    """SAC's pi_l(.|s): a tanh-squashed Gaussian."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: Sequence[int]) -> None:
        super().__init__()
        self.net = mlp(obs_dim, 2 * act_dim, hidden)

    def forward(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        mean, log_std = self.net(obs).chunk(2, dim=-1)
        log_std = torch.tanh(log_std)
        log_std = LOG_STD_MIN + 0.5 * (LOG_STD_MAX - LOG_STD_MIN) * (log_std + 1)
        return mean, log_std

    def sample(
        self, obs: torch.Tensor, generator: torch.Generator | None = None
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(action, log_prob, mean action), all squashed; log_prob shaped (batch, 1)."""
        mean, log_std = self(obs)
        std = log_std.exp()
        eps = torch.randn(mean.shape, generator=generator, dtype=mean.dtype)
        x_t = mean + std * eps  # reparameterisation trick
        y_t = torch.tanh(x_t)
        normal = torch.distributions.Normal(mean, std)
        log_prob = normal.log_prob(x_t) - torch.log(1 - y_t.pow(2) + 1e-6)
        return y_t, log_prob.sum(-1, keepdim=True), torch.tanh(mean)

    def deterministic(self, obs: torch.Tensor) -> torch.Tensor:
        mean, _ = self(obs)
        return torch.tanh(mean)


class TwinCritic(nn.Module):
    """Q_1(s, a), Q_2(s, a) for clipped double-Q learning (TD3 and SAC)."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: Sequence[int], layer_norm: bool = False) -> None:
        super().__init__()
        self.q1 = mlp(obs_dim + act_dim, 1, hidden, layer_norm)
        self.q2 = mlp(obs_dim + act_dim, 1, hidden, layer_norm)

    def forward(self, obs: torch.Tensor, act: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        x = torch.cat([obs, act], dim=-1)
        return self.q1(x), self.q2(x)


class DiscreteQ(nn.Module):
    """Q_g(s, a_g) for a_g in {0, 1}: one head per gating action, output shape (batch, 2)."""

    def __init__(self, obs_dim: int, hidden: Sequence[int], q_init_bias: float = 0.0) -> None:
        super().__init__()
        self.net = mlp(obs_dim, 2, hidden)
        if q_init_bias:
            # Start with Q(s,1) - Q(s,0) = q_init_bias on every state (OptionsConfig.q_init_bias).
            last = self.net[-1]
            assert isinstance(last, nn.Linear)
            with torch.no_grad():
                last.bias[1] += float(q_init_bias)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.net(obs)


class BootstrappedQ(nn.Module):
    """K heads of Q_g(s, a_g) on one trunk, each plus a fixed random prior: output (batch, K, 2).

    Option (not in the paper) for the gate's exploration by its own uncertainty: bootstrapped DQN
    (Osband et al. 2016) with randomized prior functions (Osband et al. 2018). The prior is a frozen,
    randomly initialised copy of the architecture scaled by ``prior_scale``; it keeps the heads apart
    where there is no data, so they disagree exactly where the gate has not learnt yet (a single
    network's one -1 generalises to every state; see BENCHMARKS.md "W, no epsilon").
    """

    def __init__(self, obs_dim: int, hidden: Sequence[int], heads: int, prior_scale: float,
                 q_init_bias: float = 0.0) -> None:
        super().__init__()
        self.heads = int(heads)
        self.prior_scale = float(prior_scale)
        self.net = mlp(obs_dim, 2 * self.heads, hidden)
        self.prior = mlp(obs_dim, 2 * self.heads, hidden)
        for p in self.prior.parameters():
            p.requires_grad_(False)
        if q_init_bias:
            last = self.net[-1]
            assert isinstance(last, nn.Linear)
            with torch.no_grad():
                last.bias.view(self.heads, 2)[:, 1] += float(q_init_bias)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        out = self.net(obs) + self.prior_scale * self.prior(obs)
        return out.view(obs.shape[0], self.heads, 2)


class RewardNet(nn.Module):
    """r_psi(s, a) = bound * tanh(f(s, a)): bounded so segment sums stay comparable (Eq. 2)."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: Sequence[int], bound: float) -> None:
        super().__init__()
        self.net = mlp(obs_dim + act_dim, 1, hidden)
        self.bound = float(bound)

    def forward(self, obs: torch.Tensor, act: torch.Tensor) -> torch.Tensor:
        """Reward per (s, a), shape (..., 1) for inputs shaped (..., obs_dim) and (..., act_dim)."""
        return self.bound * torch.tanh(self.net(torch.cat([obs, act], dim=-1)))


def soft_update(target: nn.Module, source: nn.Module, tau: float) -> None:
    """Polyak averaging: target <- tau * source + (1 - tau) * target."""
    with torch.no_grad():
        for t, s in zip(target.parameters(), source.parameters(), strict=True):
            t.mul_(1.0 - tau).add_(s, alpha=tau)


def clone_state(module: nn.Module) -> dict[str, torch.Tensor]:
    """A detached copy of a module's weights, safe to hand to another thread."""
    return {k: v.detach().clone() for k, v in module.state_dict().items()}


def adamw(module: nn.Module, lr: float, weight_decay: float) -> torch.optim.AdamW:
    """Table 7 'Common': Adam with decoupled weight decay (one place for every network here)."""
    return torch.optim.AdamW(module.parameters(), lr=lr, weight_decay=weight_decay)
