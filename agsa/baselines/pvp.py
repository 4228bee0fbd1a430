"""PVP: Proxy Value Propagation (Peng et al. 2023), human-gated and reward-free, on TD3.

The critic loss (metadriverse/pvp ``pvp/pvp_td3.py``, per critic Q_i):

    L_i = 0.5 * E[ stop_td * (Q_i(s, a_b) - y)^2 ]                       TD, reward 0
        +       E[ I * (Q_i(s, a_h) - B)^2 ] + E[ I * (Q_i(s, a_n) + B)^2 ]   proxy values
    y   = gamma * (1 - done) * min_j Q'_j(s', clip(pi'(s') + clipped noise))

with a_b the executed (behaviour) action, a_h the participant's action (= a_b at takeover steps),
a_n the agent's ("novice") proposed action, I = 1 on takeover steps, stop_td = 1 - [takeover starts
here] and B = ``pvp_q_bound`` (1). The environment reward is never used. The reference code writes
the proxy terms as ``mean(I * mse_loss(...))`` with the MSE already averaged over the batch; we use
the per-sample form of the paper's objective, E[I * (Q - B)^2]. Transitions at takeover steps go to
a separate buffer and each batch draws half from each (``use_balance_sample``), as the reference does:
here D_l holds the agent's transitions and D_h the takeover steps (with the agent's proposals).
The actor maximises Q_1(s, pi(s)) every ``policy_delay`` critic steps: that step, the target
policy smoothing and the checkpoint layout are TD3's own (``PVPLearner`` subclasses it).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np
import torch

from agsa.config import BaselineConfig, LearnerConfig
from agsa.learners.td3 import TD3


def pvp_flags(controllers: Sequence[str]) -> tuple[np.ndarray, np.ndarray]:
    """Per step of one episode: (intervention I, takeover start) from 'agent'/'human' controllers."""
    human = np.array([c == "human" for c in controllers], dtype=np.float32)
    start = human.copy()
    start[1:] *= 1.0 - human[:-1]
    return human, start


class PVPBatch(NamedTuple):
    obs: torch.Tensor
    """(B, obs_dim)"""
    action_behavior: torch.Tensor
    """(B, act_dim) executed action."""
    action_novice: torch.Tensor
    """(B, act_dim) the agent's proposed action (= executed on agent steps)."""
    next_obs: torch.Tensor
    """(B, obs_dim)"""
    done: torch.Tensor
    """(B,) 1.0 where the episode terminated (not truncated) at s'."""
    intervention: torch.Tensor
    """(B,) 1.0 on takeover steps."""
    stop_td: torch.Tensor
    """(B,) 0.0 where a takeover starts, else 1.0."""


def pvp_td_target(next_q_min: torch.Tensor, done: torch.Tensor, gamma: float) -> torch.Tensor:
    """Reward-free TD target y = gamma * (1 - done) * min_j Q'_j(s', a')."""
    return gamma * (1.0 - done) * next_q_min


def pvp_critic_loss(
    q_behavior: Sequence[torch.Tensor],
    q_novice: Sequence[torch.Tensor],
    td_target: torch.Tensor,
    intervention: torch.Tensor,
    stop_td: torch.Tensor,
    q_bound: float,
) -> torch.Tensor:
    """Sum over critics of masked TD + the two proxy-value terms (module docstring)."""
    total = torch.zeros(())
    for qb, qn in zip(q_behavior, q_novice):
        td = 0.5 * ((stop_td * (qb - td_target)) ** 2).mean()
        pos = (intervention * (qb - q_bound) ** 2).mean()
        neg = (intervention * (qn + q_bound) ** 2).mean()
        total = total + td + pos + neg
    return total


def concat(a: PVPBatch, b: PVPBatch) -> PVPBatch:
    return PVPBatch(*(torch.cat([x, y], dim=0) for x, y in zip(a, b)))


def agent_part(d_l_batch: Any) -> PVPBatch:
    """D_l transitions as PVP samples: a_n = a_b, I = 0.

    D_l marks the transition before a takeover with r_pi = -1 and done = 1 (AGSA ends the learner's
    trajectory there). PVP bootstraps through it, and the env cannot have terminated at a state
    where a takeover then started, so done is kept only where r_pi = 0.
    """
    t = torch.as_tensor
    n = len(d_l_batch.obs)
    done = t(d_l_batch.dones) * (t(d_l_batch.rewards) == 0).float()
    act = t(d_l_batch.actions)
    return PVPBatch(t(d_l_batch.obs), act, act, t(d_l_batch.next_obs), done, torch.zeros(n), torch.ones(n))


def human_part(d_h_batch: Any) -> PVPBatch:
    """D_h transitions as PVP samples: a_b = a_h, a_n = the agent's proposal, I = 1, no TD at starts."""
    t = torch.as_tensor
    n = len(d_h_batch.obs)
    return PVPBatch(
        t(d_h_batch.obs), t(d_h_batch.human_actions), t(d_h_batch.agent_actions), t(d_h_batch.next_obs),
        t(d_h_batch.dones), torch.ones(n), 1.0 - t(d_h_batch.starts),
    )


class PVPLearner(TD3):
    """TD3 with the PVP critic loss: TD3's networks, target smoothing and delayed actor step, the
    critic trained on PVP batches (D_l + D_h) instead of rewards. Acting is TD3Policy's."""

    def __init__(
        self, obs_dim: int, act_dim: int, cfg: LearnerConfig, bcfg: BaselineConfig, generator: torch.Generator
    ) -> None:
        super().__init__(obs_dim, act_dim, cfg, generator)
        self.bcfg = bcfg

    def sample(self, buffers: Any, rng: np.random.Generator) -> PVPBatch | None:
        """Half agent (D_l), half takeover (D_h) samples when both exist (pvp_td3.py's balance sample)."""
        n = self.cfg.batch_size
        n_l, n_h = len(buffers.d_l), len(buffers.d_h)
        if n_l + n_h < max(1, self.cfg.learning_starts):
            return None
        if n_l and n_h:
            k_h = n // 2 if self.bcfg.pvp_balanced_sampling else int(rng.binomial(n, n_h / (n_l + n_h)))
            k_h = min(max(k_h, 1), n - 1)
            return concat(agent_part(buffers.d_l.sample(rng, n - k_h)), human_part(buffers.d_h.sample(rng, k_h)))
        if n_h:
            return human_part(buffers.d_h.sample(rng, n))
        return agent_part(buffers.d_l.sample(rng, n))

    def update_from_buffers(self, buffers: Any, reward_model: Any, rng: np.random.Generator) -> dict[str, float]:
        batch = self.sample(buffers, rng)
        return {} if batch is None else self.update_batch(batch)

    def update(self, *batch: torch.Tensor) -> dict[str, float]:
        raise TypeError("PVPLearner trains on D_l and D_h through update_from_buffers")

    def update_batch(self, batch: PVPBatch) -> dict[str, float]:
        cfg = self.cfg
        with torch.no_grad():
            nq1, nq2 = self.qf_target(batch.next_obs, self.smoothed_target_action(batch.next_obs))
            y = pvp_td_target(torch.min(nq1, nq2).squeeze(-1), batch.done, cfg.gamma)
        qb = [q.squeeze(-1) for q in self.qf(batch.obs, batch.action_behavior)]
        qn = [q.squeeze(-1) for q in self.qf(batch.obs, batch.action_novice)]
        stop_td = batch.stop_td if self.bcfg.pvp_stop_td_at_takeover_start else torch.ones_like(batch.stop_td)
        critic_loss = pvp_critic_loss(qb, qn, y, batch.intervention, stop_td, self.bcfg.pvp_q_bound)
        self.q_optimizer.zero_grad()
        critic_loss.backward()
        self.q_optimizer.step()
        stats = {
            "pvp_critic_loss": float(critic_loss.item()),
            "q_behavior": float(qb[0].detach().mean()),
            "q_novice": float(qn[0].detach().mean()),
        }
        return stats | self.delayed_actor_step(batch.obs)

    # Checkpoints written before PVPLearner shared TD3's layout named the networks differently.
    _LEGACY_KEYS = {
        "critic": "qf",
        "actor_target": "target_actor",
        "critic_target": "qf_target",
        "actor_opt": "actor_optimizer",
        "critic_opt": "q_optimizer",
    }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        super().load_state_dict({self._LEGACY_KEYS.get(k, k): v for k, v in state.items()})
