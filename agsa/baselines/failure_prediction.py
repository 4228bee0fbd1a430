"""Failure prediction (Liu et al. 2023a), as the AGSA paper runs it (Appendix C.2).

- The gate is "trained by imitating human gating behaviors": a classifier p(takeover | s, a) on the
  agent's state and proposed action, fitted with binary cross-entropy to the participant's own
  takeover decisions (``Participant.wants_takeover``, with its lapses; the paper uses value
  comparisons as the proxy of human gating). It asks for a takeover when p > ``threshold``.
- The learner is "trained with imitation loss and next state reconstruction loss": a shared encoder
  z = E(s), a policy head pi(z) imitating the participant's actions, and a dynamics head
  f(z, a) -> s' reconstructing the next state from every transition (agent and participant). The
  dynamics loss shapes the latent the policy reads, as the world model does in Liu et al.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from agsa.baselines.common import DemoBuffer, adamw, as_batch, init_module, mlp, seed_torch
from agsa.baselines.imitation import ImitationStats
from agsa.buffers import RingBuffer
from agsa.config import LearnerConfig
from agsa.gating import GateDecision
from agsa.nets import clone_state


class FailureClassifier(nn.Module):
    """logit of p(participant takes over | s, a)."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: tuple[int, ...]) -> None:
        super().__init__()
        self.net = mlp(obs_dim + act_dim, 1, hidden)

    def forward(self, obs: torch.Tensor, act: torch.Tensor) -> torch.Tensor:
        return self.net(torch.cat([obs, act], dim=-1)).squeeze(-1)


class FailurePredictionGate:
    """Agent-gated, acting side: ask for a takeover when p(takeover | s, a) > ``threshold``."""

    name = "failure-prediction"

    def __init__(self, obs_dim: int, act_dim: int, hidden: tuple[int, ...], threshold: float) -> None:
        self.model = FailureClassifier(obs_dim, act_dim, hidden)
        self.model.eval()
        self.threshold = float(threshold)

    @torch.no_grad()
    def probability(self, obs: np.ndarray, agent_action: np.ndarray) -> float:
        return float(torch.sigmoid(self.model(as_batch(obs), as_batch(agent_action)))[0])

    def decide(self, obs: np.ndarray, agent_action: np.ndarray, env_step: int) -> GateDecision:
        p = self.probability(obs, agent_action)
        return GateDecision(bool(p > self.threshold), p)

    def load_weights(self, weights: dict[str, Any]) -> None:
        self.model.load_state_dict(weights["classifier"])

    def state_dict(self) -> dict[str, Any]:
        return {}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        return None


class FailurePredictionGateLearner:
    """Training side: BCE of the classifier on the participant's observed takeover decisions."""

    def __init__(self, obs_dim: int, act_dim: int, cfg: LearnerConfig, seed: int) -> None:
        self.cfg = cfg
        self.model = FailureClassifier(obs_dim, act_dim, cfg.hidden)
        init_module(self.model, seed_torch(seed))
        self.opt = adamw(self.model, cfg.lr, cfg.weight_decay)
        self.labels = RingBuffer(
            {"obs": ((obs_dim,), np.float32), "actions": ((act_dim,), np.float32), "label": ((), np.float32)},
            cfg.buffer_size,
            LabelBatch,
        )
        self._positives = 0

    def __len__(self) -> int:
        return len(self.labels)

    def add_label(self, obs: np.ndarray, agent_action: np.ndarray, takeover: bool) -> None:
        """One observed decision of the participant on the agent's proposed action (thread-safe)."""
        self.labels.append(obs=obs, actions=agent_action, label=float(takeover))
        self._positives += int(takeover)

    def update(self, rng: np.random.Generator) -> dict[str, float]:
        """One BCE step; positives are re-weighted by the class ratio seen so far (takeovers are rarer)."""
        n = len(self.labels)
        if n == 0:
            return {}
        batch = self.labels.sample(rng, self.cfg.batch_size)
        pos = min(self._positives, n)
        pos_weight = torch.tensor((n - pos) / pos if 0 < pos < n else 1.0)
        logits = self.model(torch.from_numpy(batch.obs), torch.from_numpy(batch.actions))
        loss = F.binary_cross_entropy_with_logits(logits, torch.from_numpy(batch.label), pos_weight=pos_weight)
        self.opt.zero_grad()
        loss.backward()
        self.opt.step()
        return {"fp_gate_loss": float(loss.item()), "fp_label_rate": pos / n}

    def publish(self) -> dict[str, Any]:
        return {"classifier": clone_state(self.model)}

    def state_dict(self) -> dict[str, Any]:
        return {
            "model": self.model.state_dict(),
            "opt": self.opt.state_dict(),
            "labels": self.labels.state_dict(),
            "positives": self._positives,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.model.load_state_dict(state["model"])
        self.opt.load_state_dict(state["opt"])
        self.labels.load_state_dict(state["labels"])
        self._positives = int(state["positives"])


class LabelBatch(NamedTuple):
    """A minibatch of the participant's takeover decisions."""

    obs: np.ndarray
    """(B, obs_dim)"""
    actions: np.ndarray
    """(B, act_dim) the agent's proposed action the participant judged."""
    label: np.ndarray
    """(B,) 1.0 where the participant took over."""


class ReconstructionPolicy(nn.Module):
    """Encoder E(s) -> z, policy head pi(z) -> a, dynamics head f(z, a) -> s'."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: tuple[int, ...], latent: int) -> None:
        super().__init__()
        self.encoder = mlp(obs_dim, latent, hidden, out_act=nn.ReLU)
        self.policy_head = mlp(latent, act_dim, (hidden[-1],) if hidden else (), out_act=nn.Tanh)
        self.dynamics_head = mlp(latent + act_dim, obs_dim, hidden)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.policy_head(self.encoder(obs))

    def predict_next(self, obs: torch.Tensor, act: torch.Tensor) -> torch.Tensor:
        return self.dynamics_head(torch.cat([self.encoder(obs), act], dim=-1))


class ReconstructionImitationLearner:
    """Imitation of participant actions + ``recon_weight`` * next-state reconstruction on all transitions."""

    def __init__(
        self, obs_dim: int, act_dim: int, cfg: LearnerConfig, latent: int, recon_weight: float, seed: int
    ) -> None:
        self.cfg = cfg
        self.recon_weight = float(recon_weight)
        self.policy = ReconstructionPolicy(obs_dim, act_dim, cfg.hidden, latent)
        init_module(self.policy, seed_torch(seed))
        self.opt = adamw(self.policy, cfg.lr, cfg.weight_decay)
        self.buffer = DemoBuffer(obs_dim, act_dim, cfg.buffer_size)
        self.rng = np.random.default_rng(seed)

    def add(self, obs: np.ndarray, action: np.ndarray, next_obs: np.ndarray | None = None, human: bool = True) -> None:
        self.buffer.add(obs, action, next_obs, human)

    def update(self) -> ImitationStats | None:
        demo = self.buffer.sample(self.cfg.batch_size, self.rng, only_human=True)
        allb = self.buffer.sample(self.cfg.batch_size, self.rng)
        if allb is None:
            return None
        loss = torch.zeros(())
        bc = 0.0
        if demo is not None:
            bc_loss = ((self.policy(demo.obs) - demo.actions) ** 2).sum(-1).mean()
            loss = loss + bc_loss
            bc = float(bc_loss.item())
        # Reconstruction only where a real successor exists (the last step of an episode has none).
        err = ((self.policy.predict_next(allb.obs, allb.actions) - allb.next_obs) ** 2).mean(-1)
        recon = (err * allb.has_next).sum() / allb.has_next.sum().clamp(min=1.0)
        loss = loss + self.recon_weight * recon
        self.opt.zero_grad()
        loss.backward()
        self.opt.step()
        return ImitationStats(bc, float(recon.item()), samples=self.buffer.count_human())

    @torch.no_grad()
    def act(self, obs: np.ndarray) -> np.ndarray:
        return self.policy(as_batch(obs))[0].numpy().astype(np.float32)
