"""EnsembleDAgger (Menda et al. 2019), with ThriftyDAgger's ensemble of BC policies.

The learner is an ensemble of ``ensemble_size`` BC policies imitating the participant (D_h); it
acts with the members' mean action. The gate hands control to the participant when the members
disagree: the action variance across members, averaged over action dimensions (ThriftyDAgger's
``variance``), exceeds ``baselines.ensemble_threshold`` (Table 7: 0.01 for MetaDrive). The gate needs no
participant decision.

Members differ by initialisation and by drawing their own minibatches (ThriftyDAgger trains each
member on independently resampled data, a bootstrap in expectation).

Two uses of the same ensemble gate:
- ``ensemble-dagger``: the gate reads the learner's own ensemble (``EnsembleGateLearner`` bound to
  the ``EnsembleLearner``; it trains nothing itself).
- ``agsa-ensemble-gate`` (Table 2, "AGSA w/ Ensemble"): the learner is AGSA's TD3 on r_pi, and the
  gate learner trains its own BC ensemble on D_h.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from agsa.baselines.common import DemoBatch, adamw, as_batch, human_demos
from agsa.baselines.imitation import BCPolicy, bc_loss
from agsa.config import LearnerConfig
from agsa.gating import GateDecision
from agsa.nets import clone_state


def action_variance(member_actions: np.ndarray) -> float:
    """ThriftyDAgger's disagreement: per-dimension variance across members, averaged over dimensions."""
    a = np.asarray(member_actions, dtype=np.float64)
    return float(np.square(a.std(axis=0)).mean())


class EnsembleLearner:
    """Training side: K BC policies, one gradient step each (own minibatch) per update."""

    def __init__(self, obs_dim: int, act_dim: int, cfg: LearnerConfig, size: int) -> None:
        if size < 2:
            raise ValueError("an ensemble needs at least 2 members to measure disagreement")
        self.cfg = cfg
        # Members are initialised one after another from torch's global RNG (seeded by the trainer).
        self.members = [BCPolicy(obs_dim, act_dim, cfg.hidden) for _ in range(size)]
        self.opts = [adamw(m, cfg.lr, cfg.weight_decay) for m in self.members]
        self.samples_seen = 0
        """Participant steps (D_h) available at the last update: the gate trusts the variance only after a warm-up."""

    def update_batches(self, batches: list[DemoBatch]) -> dict[str, float]:
        losses = []
        for member, opt, batch in zip(self.members, self.opts, batches, strict=True):
            loss = bc_loss(member, batch)
            opt.zero_grad()
            loss.backward()
            opt.step()
            losses.append(float(loss.item()))
        return {"bc_loss": float(np.mean(losses))}

    def update_from_buffers(self, buffers: Any, reward_model: Any, rng: np.random.Generator) -> dict[str, float]:
        batches = [human_demos(buffers, rng, self.cfg.batch_size) for _ in self.members]
        if any(b is None for b in batches):
            return {}
        self.samples_seen = len(buffers.d_h)
        return self.update_batches(batches)  # type: ignore[arg-type]

    def update(self, *batch: torch.Tensor) -> dict[str, float]:
        raise TypeError("EnsembleLearner trains on D_h through update_from_buffers, not on D_l")

    @torch.no_grad()
    def member_actions(self, obs: np.ndarray) -> np.ndarray:
        x = as_batch(obs)
        return np.stack([m(x)[0].numpy() for m in self.members]).astype(np.float32)

    def publish(self) -> dict[str, Any]:
        """Weight copies of every member (the acting policy's mean and the gate's variance)."""
        return {"members": [clone_state(m) for m in self.members], "samples_seen": self.samples_seen}

    def state_dict(self) -> dict[str, Any]:
        return {
            "members": [m.state_dict() for m in self.members],
            "opts": [o.state_dict() for o in self.opts],
            "samples_seen": self.samples_seen,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        for m, w in zip(self.members, state["members"], strict=True):
            m.load_state_dict(w)
        for o, w in zip(self.opts, state["opts"], strict=True):
            o.load_state_dict(w)
        self.samples_seen = int(state.get("samples_seen", 0))


class _Members:
    """Acting-side copies of the members."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: tuple[int, ...], size: int) -> None:
        self.members = [BCPolicy(obs_dim, act_dim, hidden) for _ in range(size)]
        for m in self.members:
            m.eval()

    @torch.no_grad()
    def member_actions(self, obs: np.ndarray) -> np.ndarray:
        x = as_batch(obs)
        return np.stack([m(x)[0].numpy() for m in self.members]).astype(np.float32)

    def load_weights(self, weights: dict[str, Any]) -> None:
        for m, w in zip(self.members, weights["members"], strict=True):
            m.load_state_dict(w)

    def state_dict(self) -> dict[str, Any]:
        return {"members": [clone_state(m) for m in self.members]}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        if "members" in state:
            self.load_weights(state)


class EnsemblePolicy(_Members):
    """Acting side of EnsembleDAgger's learner: the members' mean action (deterministic)."""

    def act(self, obs: np.ndarray, explore: bool = True) -> np.ndarray:
        return np.clip(self.member_actions(obs).mean(axis=0), -1.0, 1.0).astype(np.float32)


class EnsembleGate(_Members):
    """Acting side of the gate: take over when the members' action variance exceeds ``threshold``."""

    name = "ensemble"

    def __init__(
        self, obs_dim: int, act_dim: int, hidden: tuple[int, ...], size: int, threshold: float, warmup: int = 0
    ) -> None:
        super().__init__(obs_dim, act_dim, hidden, size)
        self.threshold = float(threshold)
        self.warmup = int(warmup)
        self.samples_seen = 0

    def load_weights(self, weights: dict[str, Any]) -> None:
        super().load_weights(weights)
        self.samples_seen = int(weights.get("samples_seen", 0))

    def decide(self, obs: np.ndarray, agent_action: np.ndarray, env_step: int) -> GateDecision:
        if self.samples_seen < self.warmup:
            # An ensemble that has seen (almost) no demonstration knows nothing: hand over.
            return GateDecision(True, 1.0)
        var = action_variance(self.member_actions(obs))
        # tendency = var / (var + threshold): 0.5 exactly at the threshold, so tendency > 0.5 <=> intervene.
        return GateDecision(bool(var > self.threshold), var / (var + self.threshold))

    def state_dict(self) -> dict[str, Any]:
        # The acting copy may lag the trainer's weights: a resumed loop restores exactly this copy.
        return {**super().state_dict(), "samples_seen": self.samples_seen}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        super().load_state_dict(state)
        self.samples_seen = int(state.get("samples_seen", 0))


class EnsembleGateLearner:
    """Training side of the ensemble gate: its own BC ensemble on D_h, or the learner's if bound."""

    def __init__(self, obs_dim: int, act_dim: int, cfg: LearnerConfig, size: int) -> None:
        self._own: EnsembleLearner | None = EnsembleLearner(obs_dim, act_dim, cfg, size)
        self._bound: EnsembleLearner | None = None

    def bind_learner(self, learner: Any) -> None:
        """Trainer hook: EnsembleDAgger's gate reads the learner's own ensemble (trained by the learner)."""
        if isinstance(learner, EnsembleLearner):
            self._bound, self._own = learner, None

    @property
    def ensemble(self) -> EnsembleLearner:
        ens = self._own or self._bound
        assert ens is not None
        return ens

    def update(self, buffers: Any, reward_model: Any, rng: np.random.Generator) -> dict[str, float]:
        if self._own is None:
            return {}  # bound: the learner's update trains the members
        st = self._own.update_from_buffers(buffers, reward_model, rng)
        return {f"gate_{k}": v for k, v in st.items()}

    def publish(self) -> dict[str, Any]:
        return self.ensemble.publish()

    def state_dict(self) -> dict[str, Any]:
        return {"own": self._own.state_dict() if self._own is not None else None}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        if self._own is not None and state.get("own") is not None:
            self._own.load_state_dict(state["own"])
