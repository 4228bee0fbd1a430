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
a separate buffer and each batch draws half from each (``use_balance_sample``), as the reference does.
The actor maximises Q_1(s, pi(s)) every ``policy_delay`` critic steps, as in TD3.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import torch

from agsa.baselines.common import adamw, as_batch, init_module, seed_torch
from agsa.config import BaselineConfig, LearnerConfig
from agsa.nets import DeterministicActor, TwinCritic, soft_update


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


class PVPBuffer:
    """Ring buffer of PVP transitions (numpy), sampled into a ``PVPBatch``."""

    def __init__(self, obs_dim: int, act_dim: int, capacity: int) -> None:
        self.capacity = int(capacity)
        self.obs = np.zeros((capacity, obs_dim), np.float32)
        self.next_obs = np.zeros((capacity, obs_dim), np.float32)
        self.a_b = np.zeros((capacity, act_dim), np.float32)
        self.a_n = np.zeros((capacity, act_dim), np.float32)
        self.done = np.zeros(capacity, np.float32)
        self.intervention = np.zeros(capacity, np.float32)
        self.stop_td = np.zeros(capacity, np.float32)
        self._pos = 0
        self._size = 0

    def __len__(self) -> int:
        return self._size

    def add(
        self,
        obs: np.ndarray,
        a_b: np.ndarray,
        a_n: np.ndarray,
        next_obs: np.ndarray,
        done: bool,
        intervention: bool,
        start: bool,
    ) -> None:
        i = self._pos
        self.obs[i], self.a_b[i], self.a_n[i], self.next_obs[i] = obs, a_b, a_n, next_obs
        self.done[i], self.intervention[i], self.stop_td[i] = float(done), float(intervention), 1.0 - float(start)
        self._pos = (i + 1) % self.capacity
        self._size = min(self._size + 1, self.capacity)

    def sample_idx(self, n: int, rng: np.random.Generator) -> np.ndarray:
        return rng.integers(0, self._size, size=n)

    def take(self, idx: np.ndarray) -> PVPBatch:
        t = torch.from_numpy
        return PVPBatch(
            t(self.obs[idx]), t(self.a_b[idx]), t(self.a_n[idx]), t(self.next_obs[idx]),
            t(self.done[idx]), t(self.intervention[idx]), t(self.stop_td[idx]),
        )


def concat(a: PVPBatch, b: PVPBatch) -> PVPBatch:
    return PVPBatch(*(torch.cat([x, y], dim=0) for x, y in zip(a, b)))


@dataclass(frozen=True)
class PVPStats:
    critic_loss: float
    actor_loss: float | None
    q_behavior: float
    """Mean Q_1 of the executed actions in the batch."""
    q_novice: float
    """Mean Q_1 of the agent's proposed actions in the batch."""


class PVPLearner:
    """TD3 trained with the PVP critic loss on a takeover buffer and an agent buffer."""

    def __init__(
        self, obs_dim: int, act_dim: int, cfg: LearnerConfig, bcfg: BaselineConfig, seed: int
    ) -> None:
        self.cfg, self.bcfg = cfg, bcfg
        gen = seed_torch(seed)
        self.actor = DeterministicActor(obs_dim, act_dim, cfg.hidden)
        self.critic = TwinCritic(obs_dim, act_dim, cfg.hidden)
        init_module(self.actor, gen)
        init_module(self.critic, gen)
        self.actor_target = DeterministicActor(obs_dim, act_dim, cfg.hidden)
        self.critic_target = TwinCritic(obs_dim, act_dim, cfg.hidden)
        self.actor_target.load_state_dict(self.actor.state_dict())
        self.critic_target.load_state_dict(self.critic.state_dict())
        self.actor_opt = adamw(self.actor, cfg.lr, cfg.weight_decay)
        self.critic_opt = adamw(self.critic, cfg.lr, cfg.weight_decay)
        self.human_buffer = PVPBuffer(obs_dim, act_dim, cfg.buffer_size)
        self.agent_buffer = PVPBuffer(obs_dim, act_dim, cfg.buffer_size)
        self.rng = np.random.default_rng(seed)
        self.gen = gen
        self.n_updates = 0
        self.act_dim = act_dim

    # -- data -----------------------------------------------------------------------------
    def add(
        self,
        obs: np.ndarray,
        action_behavior: np.ndarray,
        action_novice: np.ndarray,
        next_obs: np.ndarray,
        done: bool,
        intervention: bool,
        intervention_start: bool,
    ) -> None:
        """Route a transition to the takeover buffer (takeover or its start) or the agent buffer."""
        buf = self.human_buffer if (intervention or intervention_start) else self.agent_buffer
        buf.add(obs, action_behavior, action_novice, next_obs, done, intervention, intervention_start)

    def _sample(self) -> PVPBatch | None:
        n = self.cfg.batch_size
        h, a = self.human_buffer, self.agent_buffer
        if len(h) + len(a) < max(self.cfg.learning_starts, 1):
            return None
        if self.bcfg.pvp_balanced_sampling and len(h) and len(a):
            return concat(a.take(a.sample_idx(n // 2, self.rng)), h.take(h.sample_idx(n - n // 2, self.rng)))
        # Without balancing, one pooled uniform sample.
        pool = [(buf, buf.sample_idx(k, self.rng)) for buf, k in self._split(n) if k]
        batches = [buf.take(idx) for buf, idx in pool]
        out = batches[0]
        for b in batches[1:]:
            out = concat(out, b)
        return out

    def _split(self, n: int) -> list[tuple[PVPBuffer, int]]:
        h, a = self.human_buffer, self.agent_buffer
        k_h = int(self.rng.binomial(n, len(h) / (len(h) + len(a))))
        return [(h, k_h), (a, n - k_h)]

    # -- learning ---------------------------------------------------------------------------
    def update(self) -> PVPStats | None:
        batch = self._sample()
        if batch is None:
            return None
        cfg = self.cfg
        with torch.no_grad():
            noise = (torch.randn(batch.action_behavior.shape, generator=self.gen) * cfg.target_noise).clamp(
                -cfg.noise_clip, cfg.noise_clip
            )
            next_a = (self.actor_target(batch.next_obs) + noise).clamp(-1.0, 1.0)
            nq1, nq2 = self.critic_target(batch.next_obs, next_a)
            y = pvp_td_target(torch.min(nq1, nq2).squeeze(-1), batch.done, cfg.gamma)
        qb = [q.squeeze(-1) for q in self.critic(batch.obs, batch.action_behavior)]
        qn = [q.squeeze(-1) for q in self.critic(batch.obs, batch.action_novice)]
        stop_td = batch.stop_td if self.bcfg.pvp_stop_td_at_takeover_start else torch.ones_like(batch.stop_td)
        critic_loss = pvp_critic_loss(qb, qn, y, batch.intervention, stop_td, self.bcfg.pvp_q_bound)
        self.critic_opt.zero_grad()
        critic_loss.backward()
        self.critic_opt.step()
        self.n_updates += 1
        actor_loss = None
        if self.n_updates % cfg.policy_delay == 0:
            loss = -self.critic(batch.obs, self.actor(batch.obs))[0].mean()
            self.actor_opt.zero_grad()
            loss.backward()
            self.actor_opt.step()
            actor_loss = float(loss.item())
            soft_update(self.critic_target, self.critic, cfg.tau)
            soft_update(self.actor_target, self.actor, cfg.tau)
        return PVPStats(
            float(critic_loss.item()), actor_loss, float(qb[0].detach().mean()), float(qn[0].detach().mean())
        )

    # -- acting -------------------------------------------------------------------------------
    @torch.no_grad()
    def act(self, obs: np.ndarray, explore: bool = False) -> np.ndarray:
        a = self.actor(as_batch(obs))[0].numpy()
        if explore and self.cfg.exploration_noise > 0:
            a = a + self.rng.normal(0.0, self.cfg.exploration_noise, size=a.shape)
        return np.clip(a, -1.0, 1.0).astype(np.float32)
