"""Where the learning agent's reward comes from: a small strategy per condition.

AGSA trains pi_l on r_pi, the gating agent's switching signal (Eq. 4): -1 on the
transition before a takeover, 0 otherwise, stored in D_l by the loop. The ablation
"AGSA w/ r_psi as r_pi" (Table 2) instead relabels every minibatch with the current
preference reward model, as PbRL does. Baselines (RLIF, PVP) add their own sources.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import torch

from agsa.buffers import LearnerBatch
from agsa.reward_model import RewardModel


@runtime_checkable
class LearnerRewardSource(Protocol):
    name: str

    def rewards(self, batch: LearnerBatch, reward_model: RewardModel) -> torch.Tensor:
        """Rewards for a D_l minibatch, shape (B,)."""
        ...


class ProxyReward:
    """r_pi of Eq. 4 as the loop stored it (-1 before a takeover, else 0)."""

    name = "r_pi"

    def rewards(self, batch: LearnerBatch, reward_model: RewardModel) -> torch.Tensor:
        return torch.as_tensor(batch.rewards)


class PreferenceModelReward:
    """r_psi(s, a) from the current reward model ('AGSA w/ r_psi as r_pi')."""

    name = "r_psi"

    def rewards(self, batch: LearnerBatch, reward_model: RewardModel) -> torch.Tensor:
        return reward_model.reward(torch.as_tensor(batch.obs), torch.as_tensor(batch.actions))
