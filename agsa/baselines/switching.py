"""DAgger's gate, which uses no model (Appendix C.2): "No gating agent is involved, with random control
switches between the learning agent and the neural policy." At each agent step a switch to a T-step
participant segment happens with probability ``switch_prob``, from the generator passed in.
(BC needs no gate: the participant always drives, ``Condition.takeover_rule``.)
"""

from __future__ import annotations

from typing import Any

import numpy as np

from agsa.errors import ConfigError
from agsa.gating import GateDecision


class RandomSwitchGate:
    """DAgger's gate: a coin flip per agent step, from the generator passed in."""

    name = "random"

    def __init__(self, switch_prob: float, rng: np.random.Generator) -> None:
        if not 0.0 <= switch_prob <= 1.0:
            raise ConfigError(f"baselines.dagger_switch_prob must be in [0, 1], got {switch_prob}")
        self.switch_prob = float(switch_prob)
        self.rng = rng

    def decide(self, obs: np.ndarray, agent_action: np.ndarray, env_step: int) -> GateDecision:
        return GateDecision(bool(self.rng.random() < self.switch_prob), self.switch_prob)

    def load_weights(self, weights: dict[str, Any]) -> None:
        return None

    def state_dict(self) -> dict[str, Any]:
        return {"rng": self.rng.bit_generator.state}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.rng.bit_generator.state = state["rng"]
