"""A chain world where the right switching is computable, for the fast AGSA tests.

The car moves one cell right per control step along cells 0..length-1. In the danger
region (``danger``) an action <= 0 crashes: cost 1, the episode terminates. Elsewhere
every action is safe. The scripted learner always steers -0.5, so it fails in the danger
region and nowhere else; the participant always steers +1 and never fails. A takeover
is therefore needed exactly at danger cells, and I(s_t) = 1 exactly there.

Observation: one-hot cell plus small Gaussian noise (from the env's own seeded RNG, so
checkpoints must restore it). Implements the loop's EnvLike interface.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from agsa.participants.base import DriveContext, GroundTruth, Segment


@dataclass(frozen=True)
class ToyStep:
    obs: np.ndarray
    reward: float
    cost: float
    terminated: bool
    truncated: bool
    success: bool
    route_completion: float
    info: dict[str, Any] = field(default_factory=dict)

    @property
    def done(self) -> bool:
        return self.terminated or self.truncated


class ChainEnv:
    """Cells 0..length-1; failure in `danger` cells unless the action is > 0."""

    def __init__(self, length: int = 12, danger: tuple[int, ...] = (5, 6, 7), noise: float = 0.01, seed: int = 0):
        self.length, self.danger, self.noise = length, set(danger), noise
        self.obs_dim, self.act_dim = length, 1
        self._rng = np.random.default_rng(seed)
        self.pos = 0
        self.map_seed: int | None = None
        self.episodes = 0

    def observe(self, pos: int) -> np.ndarray:
        o = np.zeros(self.length, dtype=np.float32)
        o[pos] = 1.0
        return o + self._rng.normal(0.0, self.noise, self.length).astype(np.float32)

    @staticmethod
    def cell(obs: np.ndarray) -> int:
        return int(np.argmax(obs))

    def reset(self, map_seed: int | None = None) -> np.ndarray:
        self.pos = 0
        self.map_seed = self.episodes if map_seed is None else map_seed
        self.episodes += 1
        return self.observe(self.pos)

    def step(self, action: np.ndarray) -> ToyStep:
        a = float(np.asarray(action).reshape(-1)[0])
        if self.pos in self.danger and a <= 0.0:
            return ToyStep(self.observe(self.pos), -10.0, 1.0, True, False, False, self.pos / (self.length - 1))
        self.pos += 1
        end = self.pos >= self.length - 1
        return ToyStep(self.observe(self.pos), 1.0, 0.0, end, False, end, self.pos / (self.length - 1))

    def state_dict(self) -> dict[str, Any]:
        return {"rng": self._rng.bit_generator.state, "episodes": self.episodes}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self._rng.bit_generator.state = state["rng"]
        self.episodes = state["episodes"]


class FixedPolicy:
    """The scripted learner: always the same action (ActingPolicy interface, ignores weights)."""

    def __init__(self, action: float = -0.5) -> None:
        self.action = np.array([action], dtype=np.float32)

    def act(self, obs: np.ndarray, explore: bool = True) -> np.ndarray:
        return self.action.copy()

    def load_weights(self, weights: dict[str, Any]) -> None:
        pass

    def state_dict(self) -> dict[str, Any]:
        return {}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        pass


class ChainParticipant:
    """Drives safely (+1); I(s_t) = 1 iff s_t is a danger cell; preferences by summed env reward."""

    name = "toy"

    def __init__(self, env: ChainEnv, seed: int = 0, eval_flip: float = 0.0) -> None:
        self.env = env
        self.rng = np.random.default_rng(seed)
        self.eval_flip = eval_flip
        self.evaluated: list[int] = []
        """Cells at which evaluate() was asked (the takeover request states)."""

    def act(self, ctx: DriveContext) -> np.ndarray:
        return np.array([1.0], dtype=np.float32)

    def evaluate(self, ctx: DriveContext) -> int:
        cell = ChainEnv.cell(ctx.obs)
        self.evaluated.append(cell)
        truth = int(cell in self.env.danger)
        return truth if self.rng.random() >= self.eval_flip else 1 - truth

    def true_evaluation(self, ctx: DriveContext) -> GroundTruth:
        return GroundTruth(ChainEnv.cell(ctx.obs) in self.env.danger)

    def prefer(self, current: Segment, previous: Segment) -> float:
        diff = sum(current.env_rewards) - sum(previous.env_rewards)
        return 1.0 if diff > 0.5 else (0.0 if diff < -0.5 else 0.5)

    def wants_takeover(self, ctx: DriveContext) -> bool:
        return ChainEnv.cell(ctx.obs) in self.env.danger

    def begin_episode(self) -> None:
        pass

    def state_dict(self) -> dict[str, Any]:
        return {"rng": self.rng.bit_generator.state}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.rng.bit_generator.state = state["rng"]
