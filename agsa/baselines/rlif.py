"""RLIF (Luo et al. 2024): off-policy RL with the participant's interventions as the only reward.

Reward -1 on the transition before a participant's takeover, 0 on every other transition; the
environment reward is never used. As in RLIF (Algorithm 1 there, and pd-perry/RLIF), every executed
transition enters the learner's buffer, the participant's own included (reward 0); set
``rlif_train_on_human = False`` to keep only the agent's. The -1 transition is not terminal: the
episode goes on under the participant, and the learner bootstraps through it.

The streaming labeller holds each transition until the next step's controller is known, because
whether (s_t, a_t, s_{t+1}) earns -1 depends on who drives at t+1.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np


def rlif_rewards(controllers: Sequence[str]) -> np.ndarray:
    """Rewards of one episode's transitions: -1 where an agent step is followed by a participant step."""
    c = list(controllers)
    r = np.zeros(len(c), dtype=np.float32)
    for t in range(len(c) - 1):
        if c[t] == "agent" and c[t + 1] == "human":
            r[t] = -1.0
    return r


@dataclass(frozen=True)
class RLIFTransition:
    obs: np.ndarray
    action: np.ndarray
    """The executed action (the agent's or the participant's)."""
    reward: float
    next_obs: np.ndarray
    done: bool
    """Environment termination at next_obs (truncation is not a terminal)."""
    human: bool
    """The participant produced the action."""


class RLIFLabeler:
    """Turns the stream of executed steps into RLIF transitions, one step late."""

    def __init__(self, train_on_human: bool) -> None:
        self.train_on_human = train_on_human
        self._pending: tuple[np.ndarray, np.ndarray, np.ndarray, bool, bool] | None = None

    def step(
        self, obs: np.ndarray, action: np.ndarray, next_obs: np.ndarray, terminated: bool, done: bool, human: bool
    ) -> list[RLIFTransition]:
        """Record one executed step; returns the transitions whose reward is now known."""
        out = self._resolve(next_is_human=human)
        self._pending = (
            np.asarray(obs, np.float32), np.asarray(action, np.float32), np.asarray(next_obs, np.float32),
            bool(terminated), bool(human),
        )
        if done:
            out += self._resolve(next_is_human=False)
        return out

    def _resolve(self, next_is_human: bool) -> list[RLIFTransition]:
        if self._pending is None:
            return []
        obs, act, nxt, term, human = self._pending
        self._pending = None
        if human and not self.train_on_human:
            return []
        reward = -1.0 if (not human and next_is_human) else 0.0
        return [RLIFTransition(obs, act, reward, nxt, term, human)]
