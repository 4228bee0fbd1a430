"""PVP: Proxy Value Propagation (Peng et al. 2023), human-gated and reward-free, on TD3.

The critic loss (metadriverse/pvp ``pvp/pvp_td3.py`` l. 100-122, per critic Q_i):

    L_i = 0.5 * mean[ (stop_td * (Q_i(s, a_b) - y))^2 ]                       TD, reward 0
        + P(Q_i(s, a_h), +B) + P(Q_i(s, a_n), -B)                            proxy values
    y   = gamma * (1 - done) * min_j Q'_j(s', clip(pi'(s') + clipped noise))

with a_b the executed (behaviour) action, a_h the participant's action (= a_b at takeover steps),
a_n the agent's ("novice") proposed action, I = 1 on takeover steps, stop_td = 1 - [takeover starts
here] and B = ``pvp_q_bound`` (1). The environment reward is never used (the reference's buffer
discards it, ``discard_reward=True``, train_pvp_metadrive.py l. 71). The proxy term P has two named forms
(``BaselineConfig.pvp_proxy_averaging``):

- ``reference`` (the shipped one): P(Q, t) = mean(I) * mean((Q - t)^2), which is what the reference's
  ``th.mean(I * F.mse_loss(Q, t))`` computes (pvp_td3.py l. 112-119: ``mse_loss`` at its default mean
  reduction is already a scalar over the batch). Every sample, the agent's own included, is pulled
  towards +B at a_b and towards -B at a_n; on an agent sample a_b = a_n, so the pair pulls Q(s, a) towards 0.
- ``per-sample``: P(Q, t) = mean(I * (Q - t)^2), the paper's E[I (Q - t)^2]: only takeover samples pulled.

The reference labels a takeover's first step I = 0 when a person drives (human_in_the_loop_env.py l. 73-74:
``takeover and not takeover_start``) and I = 1 under its simulated human (egpo/fakehuman_env.py l. 157,
``takeover = self.takeover``); we follow the simulated human's, I = 1 on every takeover step.

Transitions at takeover steps go to a separate buffer (pvp_td3.py l. 158-160). Batches (``sample``): with
``pvp_full_buffers_only`` (the reference, l. 71-80) a buffer is drawn from only once it holds more than one
batch: both -> half from each, one -> all from it, neither -> no update; without it, half from each from the
first takeover sample (``pvp_balanced_sampling`` off: in proportion to their sizes). D_l holds the agent's
transitions, D_h the takeover steps with the agent's proposals.

The reference's other settings (train_pvp_metadrive.py l. 66-89: Adam lr 1e-4 with no weight decay, batch
128, no action noise, ``learning_starts`` 100 with uniform random actions until then, 50K buffers) are the
``pvp`` condition's switches (agsa/conditions.py ``PVP_REFERENCE_OVERRIDES``); the random warm-up is
``PVPPolicy``'s. The actor maximises Q_1(s, pi(s)) every ``policy_delay`` critic steps: that step, the
target policy smoothing and the checkpoint layout are TD3's own (``PVPLearner`` subclasses it).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np
import torch

from agsa.config import BaselineConfig, ConfigError, LearnerConfig
from agsa.learners.base import target_members
from agsa.learners.td3 import TD3, TD3Policy

PROXY_AVERAGING = ("reference", "per-sample")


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


def proxy_term(q: torch.Tensor, target: float, intervention: torch.Tensor, averaging: str) -> torch.Tensor:
    """One proxy-value term: mean(I) * mean((Q - t)^2) ("reference") or mean(I * (Q - t)^2) ("per-sample")."""
    sq = (q - target) ** 2
    if averaging == "reference":
        return intervention.mean() * sq.mean()
    return (intervention * sq).mean()


def pvp_critic_loss(
    q_behavior: Sequence[torch.Tensor],
    q_novice: Sequence[torch.Tensor],
    td_target: torch.Tensor,
    intervention: torch.Tensor,
    stop_td: torch.Tensor,
    q_bound: float,
    averaging: str = "reference",
) -> torch.Tensor:
    """Sum over critics of masked TD + the two proxy-value terms, averaged as ``averaging`` (module docstring)."""
    if averaging not in PROXY_AVERAGING:
        raise ConfigError(f"baselines.pvp_proxy_averaging must be one of {PROXY_AVERAGING}, got {averaging!r}")
    total = torch.zeros(())
    for qb, qn in zip(q_behavior, q_novice):
        td = 0.5 * ((stop_td * (qb - td_target)) ** 2).mean()
        pos = proxy_term(qb, q_bound, intervention, averaging)
        neg = proxy_term(qn, -q_bound, intervention, averaging)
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


class PVPPolicy(TD3Policy):
    """TD3's acting side with the reference's random warm-up: the first ``pvp_random_warmup_steps`` exploring
    actions (the loop's agent steps) are uniform in the action box, as SB3's ``_sample_action`` before
    ``learning_starts`` (the reference's pvp/sb3/common/off_policy_algorithm.py l. 407-408). SB3 counts every
    env step there, takeover steps included; we count the agent's own (its proposals at takeover steps are
    the actor's). Evaluation (explore=False) never draws at random and does not count."""

    def __init__(
        self, obs_dim: int, act_dim: int, cfg: LearnerConfig, warmup_steps: int, rng: np.random.Generator
    ) -> None:
        super().__init__(obs_dim, act_dim, cfg, rng)
        self.warmup_steps = warmup_steps
        self.explored = 0

    def act(self, obs: np.ndarray, explore: bool = True) -> np.ndarray:
        if explore and self.explored < self.warmup_steps:
            self.explored += 1
            return self.rng.uniform(-1.0, 1.0, size=self.act_dim).astype(np.float32)
        return super().act(obs, explore)

    def state_dict(self) -> dict[str, Any]:
        return super().state_dict() | {"explored": self.explored}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        super().load_state_dict(state)
        self.explored = int(state.get("explored", self.warmup_steps))  # older checkpoints: warm-up long past


class PVPLearner(TD3):
    """TD3 with the PVP critic loss: TD3's networks, target smoothing and delayed actor step, the
    critic trained on PVP batches (D_l + D_h) instead of rewards. Acting is TD3Policy's."""

    def __init__(
        self, obs_dim: int, act_dim: int, cfg: LearnerConfig, bcfg: BaselineConfig, generator: torch.Generator
    ) -> None:
        if bcfg.pvp_proxy_averaging not in PROXY_AVERAGING:
            raise ConfigError(
                f"baselines.pvp_proxy_averaging must be one of {PROXY_AVERAGING}, got {bcfg.pvp_proxy_averaging!r}"
            )
        super().__init__(obs_dim, act_dim, cfg, generator)
        self.bcfg = bcfg

    def sample(self, buffers: Any, rng: np.random.Generator) -> PVPBatch | None:
        """A batch of agent (D_l) and takeover (D_h) samples, or None while warming up (module docstring)."""
        n = self.cfg.batch_size
        n_l, n_h = len(buffers.d_l), len(buffers.d_h)
        if n_l + n_h < max(1, self.cfg.learning_starts):
            return None
        if self.bcfg.pvp_full_buffers_only:
            # pvp_td3.py l. 71-80: ``buffer.pos > batch_size`` for each buffer.
            full_l, full_h = n_l > n, n_h > n
            if full_l and full_h:
                k_h = n // 2
                return concat(agent_part(buffers.d_l.sample(rng, n - k_h)), human_part(buffers.d_h.sample(rng, k_h)))
            if full_h:
                return human_part(buffers.d_h.sample(rng, n))
            if full_l:
                return agent_part(buffers.d_l.sample(rng, n))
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
            # The minimum over the target critics TD3 draws (all of them for the twin critic, the reference's;
            # M of N for learner.critic_ensemble_size = N, critic_target_subset = M).
            nq = self.qf_target(batch.next_obs, self.smoothed_target_action(batch.next_obs),
                                target_members(cfg, self.generator))
            y = pvp_td_target(nq.min(0).values.squeeze(-1), batch.done, cfg.gamma)
        qb = [q.squeeze(-1) for q in self.qf(batch.obs, batch.action_behavior)]
        qn = [q.squeeze(-1) for q in self.qf(batch.obs, batch.action_novice)]
        stop_td = batch.stop_td if self.bcfg.pvp_stop_td_at_takeover_start else torch.ones_like(batch.stop_td)
        critic_loss = pvp_critic_loss(
            qb, qn, y, batch.intervention, stop_td, self.bcfg.pvp_q_bound, self.bcfg.pvp_proxy_averaging
        )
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
