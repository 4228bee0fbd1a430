"""EnsembleDAgger (Menda et al. 2019), with ThriftyDAgger's ensemble of BC policies.

The learner is an ensemble of ``ensemble_size`` BC policies; it acts with the members' mean action.
The gate hands control to the participant when the members disagree: the action variance across
members, averaged over action dimensions (ThriftyDAgger ``variance``), exceeds ``threshold``
(Table 7: 0.01 for MetaDrive). The gate needs no participant decision.

Members differ by initialisation and by drawing their own minibatches from the shared buffer
(ThriftyDAgger trains each member on independently resampled data, a bootstrap in expectation).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from agsa.baselines.common import DemoBuffer, adamw, as_batch, init_module, seed_torch
from agsa.baselines.imitation import BCPolicy, ImitationStats
from agsa.config import LearnerConfig
from agsa.gating import GateDecision
from agsa.nets import clone_state


class EnsembleLearner:
    """K BC policies trained on the participant's samples; acting = the members' mean."""

    def __init__(self, obs_dim: int, act_dim: int, cfg: LearnerConfig, size: int, seed: int) -> None:
        if size < 2:
            raise ValueError("an ensemble needs at least 2 members to measure disagreement")
        self.cfg = cfg
        ss = np.random.SeedSequence(seed)
        self.members = [BCPolicy(obs_dim, act_dim, cfg.hidden) for _ in range(size)]
        for m, child in zip(self.members, ss.spawn(size)):
            init_module(m, seed_torch(int(child.generate_state(1)[0])))
        self.opts = [adamw(m, cfg.lr, cfg.weight_decay) for m in self.members]
        self.buffer = DemoBuffer(obs_dim, act_dim, cfg.buffer_size)
        self.rng = np.random.default_rng(ss.spawn(1)[0])

    def add(self, obs: np.ndarray, action: np.ndarray, next_obs: np.ndarray | None = None, human: bool = True) -> None:
        self.buffer.add(obs, action, next_obs, human)

    def update(self) -> ImitationStats | None:
        """One gradient step per member, each on its own minibatch."""
        losses = []
        for member, opt in zip(self.members, self.opts):
            batch = self.buffer.sample(self.cfg.batch_size, self.rng, only_human=True)
            if batch is None:
                return None
            loss = ((member(batch.obs) - batch.actions) ** 2).sum(-1).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
            losses.append(float(loss.item()))
        return ImitationStats(float(np.mean(losses)), samples=self.buffer.count_human())

    @torch.no_grad()
    def member_actions(self, obs: np.ndarray) -> np.ndarray:
        """Every member's action for one observation, shape (K, act_dim)."""
        x = as_batch(obs)
        return np.stack([m(x)[0].numpy() for m in self.members]).astype(np.float32)

    def act(self, obs: np.ndarray) -> np.ndarray:
        return self.member_actions(obs).mean(axis=0)

    def variance(self, obs: np.ndarray) -> float:
        return action_variance(self.member_actions(obs))

    def publish(self) -> dict[str, Any]:
        """Weight copies of every member, for the acting side (learner's mean policy and the gate)."""
        return {"members": [clone_state(m) for m in self.members]}

    def state_dict(self) -> dict[str, Any]:
        return {
            "members": [m.state_dict() for m in self.members],
            "opts": [o.state_dict() for o in self.opts],
            "buffer": self.buffer.state_dict(),
            "rng": self.rng.bit_generator.state,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        for m, w in zip(self.members, state["members"], strict=True):
            m.load_state_dict(w)
        for o, w in zip(self.opts, state["opts"], strict=True):
            o.load_state_dict(w)
        self.buffer.load_state_dict(state["buffer"])
        self.rng.bit_generator.state = state["rng"]


def action_variance(member_actions: np.ndarray) -> float:
    """ThriftyDAgger's disagreement: per-dimension variance across members, averaged over dimensions."""
    a = np.asarray(member_actions, dtype=np.float64)
    return float(np.square(a.std(axis=0)).mean())


class EnsembleGate:
    """Agent-gated, acting side: ask the participant when the members' action variance exceeds ``threshold``.

    Holds its own copies of the members (the trainer publishes weights, the loop loads them), so
    the loop's thread never touches the networks the trainer is updating.
    """

    name = "ensemble"

    def __init__(self, members: list[BCPolicy], threshold: float) -> None:
        self.members = members
        for m in self.members:
            m.eval()
        self.threshold = float(threshold)

    @classmethod
    def for_dims(cls, obs_dim: int, act_dim: int, cfg: LearnerConfig, size: int, threshold: float) -> EnsembleGate:
        return cls([BCPolicy(obs_dim, act_dim, cfg.hidden) for _ in range(size)], threshold)

    @torch.no_grad()
    def member_actions(self, obs: np.ndarray) -> np.ndarray:
        x = as_batch(obs)
        return np.stack([m(x)[0].numpy() for m in self.members]).astype(np.float32)

    def decide(self, obs: np.ndarray, agent_action: np.ndarray, env_step: int) -> GateDecision:
        var = action_variance(self.member_actions(obs))
        # tendency = var / (var + threshold): 0.5 exactly at the threshold, so tendency > 0.5 <=> intervene.
        return GateDecision(bool(var > self.threshold), var / (var + self.threshold))

    def load_weights(self, weights: dict[str, Any]) -> None:
        for m, w in zip(self.members, weights["members"], strict=True):
            m.load_state_dict(w)

    def state_dict(self) -> dict[str, Any]:
        return {}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        return None
