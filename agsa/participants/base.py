"""The Participant protocol: what the loop asks of a human, on screen or simulated.

Following imitation's ``PreferenceGatherer`` design, the human is a pluggable
oracle. The on-screen participant (app/ui) and the simulated ones implement the
same four calls, so Algorithm 1 runs unchanged in the app and headless.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Protocol, runtime_checkable

import numpy as np

if TYPE_CHECKING:
    from agsa.sim.env import DrivingEnv


@dataclass
class Segment:
    """A participant's takeover segment sigma = (s_t, a_t^h, ..., s_{t+T-1}, a_{t+T-1}^h)."""

    obs: list[np.ndarray] = field(default_factory=list)
    """States s_{t+n}, each shape (obs_dim,)."""
    actions: list[np.ndarray] = field(default_factory=list)
    """Executed participant actions a_{t+n}, each shape (act_dim,)."""
    env_rewards: list[float] = field(default_factory=list)
    """MetaDrive reward per step: only simulated participants read it (ground truth for preferences)."""
    costs: list[float] = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.actions)

    def append(self, obs: np.ndarray, action: np.ndarray, env_reward: float, cost: float) -> None:
        self.obs.append(np.asarray(obs, dtype=np.float32))
        self.actions.append(np.asarray(action, dtype=np.float32))
        self.env_rewards.append(float(env_reward))
        self.costs.append(float(cost))

    def obs_array(self) -> np.ndarray:
        return np.stack(self.obs).astype(np.float32)

    def act_array(self) -> np.ndarray:
        return np.stack(self.actions).astype(np.float32)


@dataclass(frozen=True)
class GroundTruth:
    """What a simulated participant's judgement says before its profile's errors."""

    needed: bool
    """Was the takeover needed?"""
    reasons: tuple[str, ...] = ()
    """Which rules fired (agsa/participants/danger.py REASONS; empty for other judgements)."""


@dataclass
class DriveContext:
    """What a participant can see at a control step."""

    env: DrivingEnv
    obs: np.ndarray
    agent_action: np.ndarray
    """What the learning agent would do now (shown in no UI; simulated participants judge it)."""
    env_step: int
    """Environment steps so far in this run (for fatigue)."""


@runtime_checkable
class Participant(Protocol):
    """Implemented by the on-screen participant and by SimulatedParticipant."""

    name: str

    def act(self, ctx: DriveContext) -> np.ndarray:
        """Action (steering, throttle) in [-1, 1]^2 while in control."""
        ...

    def evaluate(self, ctx: DriveContext) -> int:
        """I(s_t) in {0, 1}: was the takeover the gate requested at s_t needed?"""
        ...

    def true_evaluation(self, ctx: DriveContext) -> GroundTruth | None:
        """The ground truth of I(s_t) where it is known (simulated participants), else None.

        Logged beside the answer so every run shows how good its labels were; never trained on.
        """
        ...

    def prefer(self, current: Segment, previous: Segment) -> float:
        """p_t in {0, 0.5, 1}: is the current segment better (1), the same (0.5) or worse (0)?"""
        ...

    def wants_takeover(self, ctx: DriveContext) -> bool:
        """Human-gated conditions: does the participant take over now on their own?"""
        ...

    def begin_episode(self) -> None:
        """A new episode starts (clears reaction-delay queues and the like)."""
        ...
