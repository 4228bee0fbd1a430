"""SAC (Haarnoja et al., 2018) with automatic entropy tuning; CleanRL's update, step-wise.

The paper uses SAC for MuJoCo; ``LearnerConfig.algo = "sac"`` selects it for MetaDrive too.
``sac_alpha = None`` tunes alpha towards the target entropy -act_dim.
"""

from __future__ import annotations

import copy
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from agsa.config import LearnerConfig
from agsa.learners.base import ActorCopyPolicy
from agsa.nets import GaussianActor, TwinCritic, adamw, clone_state, soft_update


class SACPolicy(ActorCopyPolicy):
    """Acting side: squashed Gaussian sample (explore) or its mean (evaluation)."""

    def __init__(self, obs_dim: int, act_dim: int, cfg: LearnerConfig, rng: np.random.Generator) -> None:
        super().__init__(GaussianActor(obs_dim, act_dim, cfg.hidden), act_dim, rng)

    @torch.no_grad()
    def act(self, obs: np.ndarray, explore: bool = True) -> np.ndarray:
        mean, log_std = self.actor(torch.as_tensor(obs, dtype=torch.float32).reshape(1, -1))
        mu, std = mean[0].numpy(), log_std[0].exp().numpy()
        x = mu + std * self.rng.standard_normal(self.act_dim) if explore else mu
        return np.tanh(x).astype(np.float32)


class SAC:
    """Training side: Gaussian actor, twin critics with targets, entropy coefficient alpha."""

    def __init__(self, obs_dim: int, act_dim: int, cfg: LearnerConfig, generator: torch.Generator) -> None:
        self.cfg = cfg
        self.generator = generator
        self.actor = GaussianActor(obs_dim, act_dim, cfg.hidden)
        self.qf = TwinCritic(obs_dim, act_dim, cfg.hidden, cfg.critic_layer_norm)
        self.qf_target = copy.deepcopy(self.qf)
        self.q_optimizer = adamw(self.qf, cfg.lr, cfg.weight_decay)
        self.actor_optimizer = adamw(self.actor, cfg.lr, cfg.weight_decay)
        self.autotune = cfg.sac_alpha is None
        self.target_entropy = -float(act_dim)
        self.log_alpha = torch.zeros(1, requires_grad=True)
        self.a_optimizer = torch.optim.Adam([self.log_alpha], lr=cfg.lr)
        self.alpha = 1.0 if self.autotune else float(cfg.sac_alpha)  # type: ignore[arg-type]

    def update(
        self,
        obs: torch.Tensor,
        actions: torch.Tensor,
        rewards: torch.Tensor,
        next_obs: torch.Tensor,
        dones: torch.Tensor,
        discounts: torch.Tensor | None = None,
    ) -> dict[str, float]:
        """One SAC step. ``discounts``: the bootstrap factor per transition (gamma^m of an m-step return,
        options.learner_n_step); None = gamma."""
        cfg = self.cfg
        gamma = cfg.gamma if discounts is None else discounts
        with torch.no_grad():
            next_state_actions, next_state_log_pi, _ = self.actor.sample(next_obs, self.generator)
            qf1_next_target, qf2_next_target = self.qf_target(next_obs, next_state_actions)
            min_qf_next_target = torch.min(qf1_next_target, qf2_next_target) - self.alpha * next_state_log_pi
            next_q_value = rewards + (1.0 - dones) * gamma * min_qf_next_target.squeeze(1)

        qf1_a_values, qf2_a_values = self.qf(obs, actions)
        qf_loss = F.mse_loss(qf1_a_values.squeeze(1), next_q_value) + F.mse_loss(
            qf2_a_values.squeeze(1), next_q_value
        )
        self.q_optimizer.zero_grad()
        qf_loss.backward()
        self.q_optimizer.step()

        pi, log_pi, _ = self.actor.sample(obs, self.generator)
        qf1_pi, qf2_pi = self.qf(obs, pi)
        min_qf_pi = torch.min(qf1_pi, qf2_pi)
        actor_loss = (self.alpha * log_pi - min_qf_pi).mean()
        self.actor_optimizer.zero_grad()
        actor_loss.backward()
        self.actor_optimizer.step()
        stats = {"qf_loss": float(qf_loss.item()), "actor_loss": float(actor_loss.item())}

        if self.autotune:
            alpha_loss = (-self.log_alpha.exp() * (log_pi.detach() + self.target_entropy)).mean()
            self.a_optimizer.zero_grad()
            alpha_loss.backward()
            self.a_optimizer.step()
            self.alpha = float(self.log_alpha.exp().item())
        stats["alpha"] = self.alpha
        soft_update(self.qf_target, self.qf, cfg.tau)
        return stats

    def publish(self) -> dict[str, Any]:
        return {"actor": clone_state(self.actor)}

    def state_dict(self) -> dict[str, Any]:
        return {
            "actor": self.actor.state_dict(),
            "qf": self.qf.state_dict(),
            "qf_target": self.qf_target.state_dict(),
            "q_optimizer": self.q_optimizer.state_dict(),
            "actor_optimizer": self.actor_optimizer.state_dict(),
            "log_alpha": self.log_alpha.detach().clone(),
            "a_optimizer": self.a_optimizer.state_dict(),
            "alpha": self.alpha,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.actor.load_state_dict(state["actor"])
        self.qf.load_state_dict(state["qf"])
        self.qf_target.load_state_dict(state["qf_target"])
        self.q_optimizer.load_state_dict(state["q_optimizer"])
        self.actor_optimizer.load_state_dict(state["actor_optimizer"])
        with torch.no_grad():
            self.log_alpha.copy_(state["log_alpha"])
        self.a_optimizer.load_state_dict(state["a_optimizer"])
        self.alpha = float(state["alpha"])
