"""Behaviour cloning: the learner of BC and DAgger, and the members of EnsembleDAgger's ensemble.

Appendix C.2: BC "uses supervised learning to train the learning agent with the human-generated
dataset"; DAgger's learner is "trained by imitating the neural policy". Only the participant's own
actions are imitated (D_h): a real participant cannot label states they did not drive through.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from torch import nn

from agsa.baselines.common import DemoBatch, adamw, as_batch, human_demos, mlp
from agsa.config import LearnerConfig
from agsa.nets import clone_state


class BCPolicy(nn.Module):
    """Deterministic policy s -> a in [-1, 1]^act_dim."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: tuple[int, ...]) -> None:
        super().__init__()
        self.net = mlp(obs_dim, act_dim, hidden, out_act=nn.Tanh)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.net(obs)


def bc_loss(policy: nn.Module, batch: DemoBatch) -> torch.Tensor:
    """Mean over the batch of ||pi(s) - a_h||^2."""
    return ((policy(batch.obs) - batch.actions) ** 2).sum(-1).mean()


class PolicyLearner:
    """What every imitation learner shares: one ``policy`` net with one optimiser ``opt``,
    trained through ``update_from_buffers`` (never on D_l), published and checkpointed whole."""

    policy: nn.Module
    opt: torch.optim.Optimizer

    def update(self, *batch: torch.Tensor) -> dict[str, float]:
        raise TypeError(f"{type(self).__name__} trains through update_from_buffers, not on D_l")

    def publish(self) -> dict[str, Any]:
        return {"policy": clone_state(self.policy)}

    def state_dict(self) -> dict[str, Any]:
        return {"policy": self.policy.state_dict(), "opt": self.opt.state_dict()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.policy.load_state_dict(state["policy"])
        self.opt.load_state_dict(state["opt"])


class ImitationLearner(PolicyLearner):
    """Training side of BC / DAgger: MSE(pi(s), a_h) on the participant's samples."""

    def __init__(self, obs_dim: int, act_dim: int, cfg: LearnerConfig, generator: torch.Generator) -> None:
        self.cfg = cfg
        # Initialised from torch's global RNG, which the trainer seeds for the run (fork_rng).
        self.policy = BCPolicy(obs_dim, act_dim, cfg.hidden)
        self.opt = adamw(self.policy, cfg.lr, cfg.weight_decay)

    def update_batch(self, batch: DemoBatch) -> dict[str, float]:
        loss = bc_loss(self.policy, batch)
        self.opt.zero_grad()
        loss.backward()
        self.opt.step()
        return {"bc_loss": float(loss.item())}

    def update_from_buffers(self, buffers: Any, reward_model: Any, rng: np.random.Generator) -> dict[str, float]:
        """Trainer hook: one step on a D_h minibatch ({} while the participant has not driven)."""
        batch = human_demos(buffers, rng, self.cfg.batch_size)
        return {} if batch is None else self.update_batch(batch)



class DeterministicPolicy:
    """Acting side of an imitation learner: its own copy of a deterministic net, no exploration noise.

    Imitation learners do not explore (DAgger's exploration is the switching itself), so
    ``explore`` is accepted for the ActingPolicy protocol and ignored.
    """

    def __init__(self, net: nn.Module, key: str = "policy") -> None:
        self.net = net
        self.net.eval()
        self.key = key

    @torch.no_grad()
    def act(self, obs: np.ndarray, explore: bool = True) -> np.ndarray:
        return np.clip(self.net(as_batch(obs))[0].numpy(), -1.0, 1.0).astype(np.float32)

    def load_weights(self, weights: dict[str, Any]) -> None:
        self.net.load_state_dict(weights[self.key])

    def state_dict(self) -> dict[str, Any]:
        return {self.key: clone_state(self.net)}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.net.load_state_dict(state[self.key])
