"""Behaviour cloning: the learner of BC, DAgger and (as an ensemble) EnsembleDAgger.

Appendix C.2: BC "uses supervised learning to train the learning agent with the human-generated
dataset"; DAgger's learner is "trained by imitating the neural policy". Only the participant's own
actions are imitated: a real participant cannot label states they did not drive through.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from agsa.baselines.common import DemoBuffer, adamw, as_batch, init_module, mlp, seed_torch
from agsa.config import LearnerConfig


class BCPolicy(nn.Module):
    """Deterministic policy s -> a in [-1, 1]^act_dim."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: tuple[int, ...]) -> None:
        super().__init__()
        self.net = mlp(obs_dim, act_dim, hidden, out_act=nn.Tanh)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.net(obs)


@dataclass(frozen=True)
class ImitationStats:
    """One gradient step of an imitation learner."""

    bc_loss: float
    """Mean squared error to the participant's actions."""
    recon_loss: float = 0.0
    """Next-state reconstruction error (failure-prediction learner only)."""
    samples: int = 0
    """Participant samples the learner has seen so far."""


class ImitationLearner:
    """BC on the participant's samples: MSE(pi(s), a_h), one minibatch per ``update``."""

    def __init__(self, obs_dim: int, act_dim: int, cfg: LearnerConfig, seed: int) -> None:
        self.cfg = cfg
        self.policy = BCPolicy(obs_dim, act_dim, cfg.hidden)
        init_module(self.policy, seed_torch(seed))
        self.opt = adamw(self.policy, cfg.lr, cfg.weight_decay)
        self.buffer = DemoBuffer(obs_dim, act_dim, cfg.buffer_size)
        self.rng = np.random.default_rng(seed)

    def add(self, obs: np.ndarray, action: np.ndarray, next_obs: np.ndarray | None = None, human: bool = True) -> None:
        self.buffer.add(obs, action, next_obs, human)

    def update(self) -> ImitationStats | None:
        batch = self.buffer.sample(self.cfg.batch_size, self.rng, only_human=True)
        if batch is None:
            return None
        loss = ((self.policy(batch.obs) - batch.actions) ** 2).sum(-1).mean()
        self.opt.zero_grad()
        loss.backward()
        self.opt.step()
        return ImitationStats(float(loss.item()), samples=self.buffer.count_human())

    @torch.no_grad()
    def act(self, obs: np.ndarray) -> np.ndarray:
        """The one numpy crossing: deterministic action for one observation."""
        return self.policy(as_batch(obs))[0].numpy().astype(np.float32)
