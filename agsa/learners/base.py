"""What every learning agent offers: an acting policy (loop side) and an update (trainer side).

Acting and learning are separate objects (Tianshou's Policy / Algorithm split): the
trainer owns the networks and optimizers and publishes weight copies; the loop's
``ActingPolicy`` holds its own copy of the actor, so no module crosses threads.
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import numpy as np
import torch

from agsa.config import ConfigError, LearnerConfig
from agsa.nets import EnsembleCritic, clone_state


@runtime_checkable
class ActingPolicy(Protocol):
    """The learner's policy on the loop's thread."""

    def act(self, obs: np.ndarray, explore: bool = True) -> np.ndarray:
        """Action in [-1, 1]^act_dim, float32; exploration noise only when `explore`."""
        ...

    def load_weights(self, weights: dict[str, Any]) -> None: ...

    def state_dict(self) -> dict[str, Any]: ...

    def load_state_dict(self, state: dict[str, Any]) -> None: ...


@runtime_checkable
class Learner(Protocol):
    """The learner's training side (owned by the trainer)."""

    def update(
        self,
        obs: torch.Tensor,
        actions: torch.Tensor,
        rewards: torch.Tensor,
        next_obs: torch.Tensor,
        dones: torch.Tensor,
        discounts: torch.Tensor | None = None,
    ) -> dict[str, float]:
        """One gradient step on a minibatch; tensors shaped (B, .) and rewards/dones (B,); ``discounts`` (B,)
        is the bootstrap factor of each transition (gamma^m of an m-step return), None = gamma."""
        ...

    def publish(self) -> dict[str, Any]:
        """Weight copies of the actor for ActingPolicy.load_weights."""
        ...

    def state_dict(self) -> dict[str, Any]: ...

    def load_state_dict(self, state: dict[str, Any]) -> None: ...


@runtime_checkable
class BufferLearner(Protocol):
    """A learner that samples the loop's buffers itself (PVP, RLIF, the imitation baselines, the
    ensembles, failure prediction): the trainer calls ``update_from_buffers`` instead of sampling
    D_l and asking the condition's reward source (these learners have their own rewards, or none)."""

    def update_from_buffers(self, buffers: Any, reward_model: Any, rng: np.random.Generator) -> dict[str, float]:
        """One gradient step from the ``Buffers`` (and the reward model, where it is read); {} while warming up."""
        ...

    def publish(self) -> dict[str, Any]: ...

    def state_dict(self) -> dict[str, Any]: ...

    def load_state_dict(self, state: dict[str, Any]) -> None: ...


@runtime_checkable
class BehaviourCloningLearner(Protocol):
    """A learner with a behaviour-cloning actor step (option ``options.learner_bc_weight``; TD3)."""

    def bc_update(self, obs: torch.Tensor, target_actions: torch.Tensor, weight: float) -> dict[str, float]: ...


@runtime_checkable
class LearnerBoundGate(Protocol):
    """A gate learner built on the learner's own networks (EnsembleDAgger's gate reads its ensemble)."""

    def bind_learner(self, learner: Any) -> None: ...


class ActorCopyPolicy:
    """Shared acting-side plumbing: the loop's own actor copy and its seeded RNG.

    Subclasses set ``self.actor`` and implement ``act``; weights arrive as copies from the trainer.
    """

    actor: torch.nn.Module

    def __init__(self, actor: torch.nn.Module, act_dim: int, rng: np.random.Generator) -> None:
        self.actor = actor
        self.actor.eval()
        self.rng = rng
        self.act_dim = act_dim

    def load_weights(self, weights: dict[str, Any]) -> None:
        self.actor.load_state_dict(weights["actor"])

    def state_dict(self) -> dict[str, Any]:
        return {"rng": self.rng.bit_generator.state, "actor": clone_state(self.actor)}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.rng.bit_generator.state = state["rng"]
        self.actor.load_state_dict(state["actor"])


def build_critic(obs_dim: int, act_dim: int, cfg: LearnerConfig) -> EnsembleCritic:
    """The learner's N critics as one batched network; a readable error for an impossible N or M."""
    n, m = cfg.critic_ensemble_size, cfg.critic_target_subset
    if n < 1 or not 1 <= m <= n:
        raise ConfigError(f"learner.critic_ensemble_size must be >= 1 and 1 <= critic_target_subset <= it, got {n} and {m}")
    if cfg.sac_policy_delay < 1:
        raise ConfigError(f"learner.sac_policy_delay must be >= 1, got {cfg.sac_policy_delay}")
    return EnsembleCritic(obs_dim, act_dim, cfg.hidden, n, cfg.critic_layer_norm, cfg.critic_precision)


def target_members(cfg: LearnerConfig, generator: torch.Generator) -> torch.Tensor | None:
    """The M critics whose minimum is this update's target: M of N drawn without replacement (RLPD, RLIF's
    ``agents/rlpd.py`` l. 312-315 and ``models/model.py`` l. 51-54); None = all N, drawing nothing, so the
    twin critic (N = M = 2) consumes the generator exactly as before the ensemble existed."""
    n, m = cfg.critic_ensemble_size, cfg.critic_target_subset
    if m == n:
        return None
    return torch.randperm(n, generator=generator)[:m]


def load_critic_optimizer(optimizer: torch.optim.Optimizer, critic: EnsembleCritic, critic_state: dict[str, Any],
                          optimizer_state: dict[str, Any]) -> None:
    """Load a critic's optimiser state, restacking one written for the separate TwinCritic (checkpoints from
    before the ensemble; the critic's own weights convert in EnsembleCritic's state-dict hook)."""
    if "q1.0.weight" in critic_state:
        optimizer_state = critic.twin_optimizer_state(optimizer_state)
    optimizer.load_state_dict(optimizer_state)
