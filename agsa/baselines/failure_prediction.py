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

from typing import Any

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from agsa.baselines.common import DemoBatch, adamw, all_transitions, as_batch, human_demos, mlp
from agsa.baselines.imitation import PolicyLearner, bc_loss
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
    def logits(self, obs: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """logit p(takeover | s, a) for each row of ``actions`` (n, act_dim) at one state."""
        a = torch.as_tensor(np.asarray(actions, np.float32).reshape(len(actions), -1))
        return self.model(as_batch(obs).expand(len(a), -1), a).numpy()

    def probability(self, obs: np.ndarray, agent_action: np.ndarray) -> float:
        return float(1.0 / (1.0 + np.exp(-self.logits(obs, np.asarray(agent_action)[None])[0])))

    def decide(self, obs: np.ndarray, agent_action: np.ndarray, env_step: int) -> GateDecision:
        p = self.probability(obs, agent_action)
        return GateDecision(bool(p > self.threshold), p)

    def load_weights(self, weights: dict[str, Any]) -> None:
        self.model.load_state_dict(weights["classifier"])

    def state_dict(self) -> dict[str, Any]:
        # The acting copy may lag the trainer's weights: a resumed loop restores exactly this copy.
        return {"classifier": clone_state(self.model)}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        if "classifier" in state:
            self.load_weights(state)


class FailurePredictionGateLearner:
    """Training side: BCE of the classifier on the participant's takeover decisions in D_t.

    The loop writes D_t (``buffers.d_t``: obs, the agent's proposed action, label) at every agent
    step of a condition with ``labels_takeovers``, asking ``participant.wants_takeover``.
    """

    def __init__(self, obs_dim: int, act_dim: int, cfg: LearnerConfig) -> None:
        self.cfg = cfg
        self.model = FailureClassifier(obs_dim, act_dim, cfg.hidden)
        self.opt = adamw(self.model, cfg.lr, cfg.weight_decay)

    def update_batch(self, obs: torch.Tensor, actions: torch.Tensor, labels: torch.Tensor) -> dict[str, float]:
        """One BCE step. Positives are re-weighted by the batch's class ratio: takeovers are the rare class."""
        pos = float(labels.sum())
        neg = float(len(labels)) - pos
        pos_weight = torch.tensor(neg / pos if pos > 0 and neg > 0 else 1.0)
        logits = self.model(obs, actions)
        loss = F.binary_cross_entropy_with_logits(logits, labels, pos_weight=pos_weight)
        self.opt.zero_grad()
        loss.backward()
        self.opt.step()
        acc = float(((logits > 0).float() == labels).float().mean())
        return {"fp_gate_loss": float(loss.item()), "fp_gate_accuracy": acc, "fp_label_rate": pos / len(labels)}

    def update(self, buffers: Any, reward_model: Any, rng: np.random.Generator) -> dict[str, float]:
        d_t = buffers.d_t
        if len(d_t) < self.cfg.learning_starts:
            return {}
        b = d_t.sample(rng, self.cfg.batch_size)
        t = torch.as_tensor
        return self.update_batch(t(b.obs), t(b.actions), t(b.labels))

    def publish(self) -> dict[str, Any]:
        return {"classifier": clone_state(self.model)}

    def state_dict(self) -> dict[str, Any]:
        return {"model": self.model.state_dict(), "opt": self.opt.state_dict()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.model.load_state_dict(state["model"])
        self.opt.load_state_dict(state["opt"])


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


class ReconstructionImitationLearner(PolicyLearner):
    """Imitation of participant actions + ``recon_weight`` * next-state reconstruction on all transitions."""

    def __init__(self, obs_dim: int, act_dim: int, cfg: LearnerConfig, latent: int, recon_weight: float) -> None:
        self.cfg = cfg
        self.recon_weight = float(recon_weight)
        self.policy = ReconstructionPolicy(obs_dim, act_dim, cfg.hidden, latent)
        self.opt = adamw(self.policy, cfg.lr, cfg.weight_decay)

    def update_batch(self, demos: DemoBatch | None, transitions: DemoBatch) -> dict[str, float]:
        """One step of BC on ``demos`` (if any) plus reconstruction on ``transitions``."""
        loss = torch.zeros(())
        stats: dict[str, float] = {}
        if demos is not None:
            bc = bc_loss(self.policy, demos)
            loss = loss + bc
            stats["bc_loss"] = float(bc.item())
        # Reconstruction only where a real successor exists.
        err = ((self.policy.predict_next(transitions.obs, transitions.actions) - transitions.next_obs) ** 2).mean(-1)
        recon = (err * transitions.has_next).sum() / transitions.has_next.sum().clamp(min=1.0)
        loss = loss + self.recon_weight * recon
        self.opt.zero_grad()
        loss.backward()
        self.opt.step()
        stats["recon_loss"] = float(recon.item())
        return stats

    def update_from_buffers(self, buffers: Any, reward_model: Any, rng: np.random.Generator) -> dict[str, float]:
        transitions = all_transitions(buffers, rng, self.cfg.batch_size)
        if transitions is None:
            return {}
        return self.update_batch(human_demos(buffers, rng, self.cfg.batch_size), transitions)

