"""RLIF (Luo et al. 2024): off-policy RL with the participant's interventions as the only reward.

Reward -1 on the transition before a participant's takeover, 0 on every other transition; the
environment reward is never used. The -1 transition is not terminal: the episode goes on under the
participant and the learner bootstraps through it (pd-perry/RLIF ``train_rlif_main.py`` inserts it
with the step's own env mask). The reference also trains on expert data with reward 0 (its offline
dataset, half of each batch); with no offline data here, the participant's own transitions (D_h)
play that part, reward 0 (``rlif_train_on_human``; False keeps only the agent's).

In the loop, D_l already holds the agent's transitions with r = -1 before a takeover (AGSA's Eq. 4
and RLIF's rule coincide for a human-gated takeover), not terminal (the condition's
``takeover_ends_learner_trajectory = False``); ``RLIFLearner`` mixes in D_h. A fall stays terminal, also when
``fall_handling = "failure-as-takeover"`` gives it r = -1 (until 2026-12-20 the sampler undid done = 1 on
every r = -1 transition, so such a fall was bootstrapped as if the episode went on).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import torch

from agsa.config import BaselineConfig, LearnerConfig
from agsa.learners import build_learner


def rlif_rewards(controllers: Sequence[str]) -> np.ndarray:
    """Rewards of one episode's transitions: -1 where an agent step is followed by a participant step."""
    c = list(controllers)
    r = np.zeros(len(c), dtype=np.float32)
    for t in range(len(c) - 1):
        if c[t] == "agent" and c[t + 1] == "human":
            r[t] = -1.0
    return r


class RLIFLearner:
    """Training side: off-policy RL (``LearnerConfig.algo``) on the agent's transitions (r in {-1, 0})
    and the participant's (r = 0)."""

    def __init__(
        self, obs_dim: int, act_dim: int, cfg: LearnerConfig, bcfg: BaselineConfig, generator: torch.Generator
    ) -> None:
        self.cfg = cfg
        self.train_on_human = bcfg.rlif_train_on_human
        # TD3 for MetaDrive, SAC for MuJoCo (paper §4.1: "we use SAC to train both agents"): the
        # learner the condition's LearnerConfig names, so it matches the acting policy it publishes to.
        self.rl = build_learner(obs_dim, act_dim, cfg, generator)

    def sample(self, buffers: Any, rng: np.random.Generator) -> tuple[torch.Tensor, ...] | None:
        """(obs, actions, rewards, next_obs, dones) uniformly over the transitions RLIF trains on."""
        n = self.cfg.batch_size
        n_l = len(buffers.d_l)
        n_h = len(buffers.d_h) if self.train_on_human else 0
        if n_l + n_h < max(1, self.cfg.learning_starts):
            return None
        k_h = int(rng.binomial(n, n_h / (n_l + n_h)))
        parts = []
        if n - k_h:
            b = buffers.d_l.sample(rng, n - k_h)
            parts.append((b.obs, b.actions, b.rewards, b.next_obs, b.dones))
        if k_h:
            h = buffers.d_h.sample(rng, k_h)
            parts.append((h.obs, h.human_actions, np.zeros(k_h, np.float32), h.next_obs, h.dones))
        return tuple(torch.as_tensor(np.concatenate(x).astype(np.float32)) for x in zip(*parts))

    def update_from_buffers(self, buffers: Any, reward_model: Any, rng: np.random.Generator) -> dict[str, float]:
        batch = self.sample(buffers, rng)
        return {} if batch is None else self.rl.update(*batch)

    def update(self, *batch: torch.Tensor) -> dict[str, float]:
        return self.rl.update(*batch)

    def publish(self) -> dict[str, Any]:
        return self.rl.publish()

    def state_dict(self) -> dict[str, Any]:
        return self.rl.state_dict()

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.rl.load_state_dict(state)
