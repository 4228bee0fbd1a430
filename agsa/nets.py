"""The networks of AGSA: MLPs, the learner's actors and critics (twin or an ensemble), Q_g and r_psi.

Every network is a plain ``nn.Module`` over float32 tensors shaped (batch, features).
Widths come from the config's ``hidden`` tuples (Table 7: (256, 256)); nothing here
has a default hyperparameter of its own.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from typing import Any

import torch
import torch.nn.functional as F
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
_LOG_SQRT_2PI = math.log(math.sqrt(2 * math.pi))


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
        # Normal(mean, std).log_prob(x_t), term for term as torch.distributions writes it, without building the
        # distribution object and validating its arguments on every call (issue 23: the hot path).
        gauss = -((x_t - mean) ** 2) / (2 * std**2) - std.log() - _LOG_SQRT_2PI
        log_prob = gauss - torch.log(1 - y_t.pow(2) + 1e-6)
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


class EnsembleCritic(nn.Module):
    """Q_1 .. Q_N(s, a) as ONE network: each layer's N weight matrices stacked, one batched matmul per layer.

    N = 2 is the twin critic of TD3 and SAC (clipped double Q); N = 10 with a target over a random 2 is
    RLPD's critic (Ball et al. 2023; RLIF's ``configs/rlpd_config.py`` l. 44-47, ``agents/rlpd.py``
    l. 199, 312-325, which vmaps one critic over stacked parameters the same way). Weights are stored
    as nn.Linear's (N, out, in) and initialised by building the N member MLPs in turn, so for N = 2 the
    initial weights are exactly ``TwinCritic``'s for the same torch seed. A state dict in the
    TwinCritic layout (``q1.0.weight`` ...) loads into N = 2 (checkpoints written before the ensemble).
    """

    def __init__(self, obs_dim: int, act_dim: int, hidden: Sequence[int], n: int = 2,
                 layer_norm: bool = False, precision: str = "float32") -> None:
        super().__init__()
        self.n, self.layer_norm = int(n), bool(layer_norm)
        if precision not in ("float32", "bfloat16"):
            raise ValueError(f"critic precision must be float32 or bfloat16, got {precision!r}")
        # bfloat16: the hidden layers compute in bf16 (the parameters stay float32 and are cast per forward, so
        # the optimiser steps full-precision weights); the output layer is float32, because a Q of -50 in
        # bfloat16 is resolved only to 0.25, coarser than the TD errors the critic learns from.
        self.hidden_dtype = torch.bfloat16 if precision == "bfloat16" else None
        self.hidden = tuple(int(h) for h in hidden)
        members = [mlp(obs_dim + act_dim, 1, hidden, layer_norm) for _ in range(self.n)]
        linears = [[m for m in member if isinstance(m, nn.Linear)] for member in members]
        norms = [[m for m in member if isinstance(m, nn.LayerNorm)] for member in members]
        for i in range(len(self.hidden) + 1):
            self.register_parameter(f"w{i}", nn.Parameter(torch.stack([ls[i].weight.detach() for ls in linears])))
            self.register_parameter(f"b{i}", nn.Parameter(torch.stack([ls[i].bias.detach() for ls in linears])[:, None]))
            if layer_norm and i < len(self.hidden):
                self.register_parameter(f"g{i}", nn.Parameter(torch.stack([ns[i].weight.detach() for ns in norms])[:, None]))
                self.register_parameter(f"beta{i}", nn.Parameter(torch.stack([ns[i].bias.detach() for ns in norms])[:, None]))

    def forward(self, obs: torch.Tensor, act: torch.Tensor, members: torch.Tensor | slice | None = None) -> torch.Tensor:
        """Q of the chosen members (all by default; an index tensor or a slice), shape (K, batch, 1).

        Unpacking the result of N = 2 gives TwinCritic's (Q_1, Q_2)."""
        x = torch.cat([obs, act], dim=-1)
        pick = slice(None) if members is None else members
        last = len(self.hidden)
        low = self.hidden_dtype
        h = x.unsqueeze(0) if low is None else x.unsqueeze(0).to(low)
        for i in range(last + 1):
            w, b = getattr(self, f"w{i}")[pick], getattr(self, f"b{i}")[pick]
            if low is not None:
                w, b = (w, b) if i == last else (w.to(low), b.to(low))
                h = h.float() if i == last else h
            h = torch.baddbmm(b, h.expand(w.shape[0], -1, -1) if i == 0 else h, w.transpose(1, 2))
            if i < last:
                if self.layer_norm:  # per-member gain and shift: F.layer_norm's affine is one for all members
                    g, beta = getattr(self, f"g{i}")[pick], getattr(self, f"beta{i}")[pick]
                    if low is not None:
                        g, beta = g.to(low), beta.to(low)
                    h = torch.addcmul(beta, F.layer_norm(h, (h.shape[-1],)), g)
                h = h.relu_()  # in place: the matmul's backward does not read its output
        return h

    def _twin_names(self) -> list[tuple[str, list[str]]]:
        """(ensemble parameter, [TwinCritic parameter of each member]) in parameter order."""
        step = 3 if self.layer_norm else 2  # Linear[, LayerNorm], ReLU per hidden layer in nets.mlp
        out: list[tuple[str, list[str]]] = []
        for i in range(len(self.hidden) + 1):
            out += [(f"w{i}", [f"q{k + 1}.{i * step}.weight" for k in range(self.n)]),
                    (f"b{i}", [f"q{k + 1}.{i * step}.bias" for k in range(self.n)])]
            if self.layer_norm and i < len(self.hidden):
                out += [(f"g{i}", [f"q{k + 1}.{i * step + 1}.weight" for k in range(self.n)]),
                        (f"beta{i}", [f"q{k + 1}.{i * step + 1}.bias" for k in range(self.n)])]
        return out

    def _load_from_state_dict(self, state_dict, prefix, *args, **kwargs):  # type: ignore[no-untyped-def]
        if f"{prefix}q1.0.weight" in state_dict and self.n == 2:
            for name, twin in self._twin_names():
                shape = getattr(self, name).shape
                state_dict[prefix + name] = torch.stack([state_dict.pop(prefix + t) for t in twin]).reshape(shape)
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)

    def twin_state_dict(self) -> dict[str, torch.Tensor]:
        """This N = 2 critic's weights in TwinCritic's layout (the shipped experts' files read it)."""
        assert self.n == 2, "only a twin critic has a TwinCritic layout"
        out: dict[str, torch.Tensor] = {}
        for name, twin in self._twin_names():
            p = getattr(self, name).detach()
            for k, t in enumerate(twin):
                out[t] = p[k].clone() if name.startswith("w") else p[k].reshape(-1)
        return out

    def twin_optimizer_state(self, state: dict[str, Any]) -> dict[str, Any]:
        """An optimiser state dict of a TwinCritic's parameters, restacked for this network's parameters
        (Adam's per-parameter moments stack like the weights; every member shares the step count)."""
        names = self._twin_names()
        per_member = len(names)
        shapes = [getattr(self, n).shape for n, _ in names]
        new_state: dict[int, dict[str, Any]] = {}
        for j, shape in enumerate(shapes):
            olds = [state["state"][k * per_member + j] for k in range(self.n) if k * per_member + j in state["state"]]
            if not olds:
                continue
            # A tensor of its own per parameter: Adam increments its "step" in place.
            new_state[j] = {key: (torch.stack([o[key] for o in olds]).reshape(shape)
                                  if torch.is_tensor(olds[0][key]) and olds[0][key].dim() > 0
                                  else copy.deepcopy(olds[0][key])) for key in olds[0]}
        groups = [dict(g, params=list(range(per_member))) for g in state["param_groups"]]
        return {"state": new_state, "param_groups": groups}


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
    """Polyak averaging: target <- tau * source + (1 - tau) * target (one multi-tensor kernel per op, the same
    arithmetic as a per-parameter ``t.mul_(1 - tau).add_(s, alpha=tau)``)."""
    with torch.no_grad():
        t, s = list(target.parameters()), list(source.parameters())
        assert len(t) == len(s), "target and source must be the same architecture"
        torch._foreach_mul_(t, 1.0 - tau)
        torch._foreach_add_(t, s, alpha=tau)


@contextmanager
def frozen(module: nn.Module) -> Iterator[None]:
    """No weight gradients for ``module`` inside the block (gradients still flow through it to its inputs).

    The actor step backpropagates through the critic only to reach the action; the critic's own weight
    gradients it used to form were thrown away by the critic's next ``zero_grad`` (issue 23)."""
    params = [p for p in module.parameters() if p.requires_grad]
    for p in params:
        p.requires_grad_(False)
    try:
        yield
    finally:
        for p in params:
            p.requires_grad_(True)


def clone_state(module: nn.Module) -> dict[str, torch.Tensor]:
    """A detached copy of a module's weights, safe to hand to another thread."""
    return {k: v.detach().clone() for k, v in module.state_dict().items()}


def adamw(module: nn.Module, lr: float, weight_decay: float) -> torch.optim.AdamW:
    """Table 7 'Common': Adam with decoupled weight decay (one place for every network here).

    ``fused``: torch's one-kernel AdamW for CPU tensors, the same update as the per-parameter loop to float
    rounding and ~2.7x faster here (BENCHMARKS.md, "Training at the hardware's pace"). Loading a state dict
    restores its saved flags; the hook puts ``fused`` back, so a checkpoint written before keeps the speed.
    """
    opt = torch.optim.AdamW(module.parameters(), lr=lr, weight_decay=weight_decay, fused=True)

    def refuse(optimizer: torch.optim.Optimizer) -> None:
        for group in optimizer.param_groups:
            group["fused"], group["foreach"] = True, None

    opt.register_load_state_dict_post_hook(refuse)
    return opt
