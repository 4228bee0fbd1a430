"""Builders shared by the fast AGSA tests: small networks, the chain world, a scripted gate."""

from __future__ import annotations

from typing import Any

import numpy as np

from agsa.conditions import Condition, get_condition
from agsa.config import AGSAConfig, with_overrides
from agsa.gating import GateDecision
from agsa.loop import Agents, InteractionLoop, StepRecord
from agsa.trainer import Trainer
from tests.agsa.toy import ChainEnv, ChainParticipant, FixedPolicy

SMALL = {
    "learner": {"hidden": [32, 32], "batch_size": 32, "learning_starts": 32},
    "gating": {"hidden": [32, 32], "batch_size": 32, "learning_starts": 32},
    "reward_model": {"hidden": [32, 32], "batch_size": 16},
}


def small_config(**extra: Any) -> AGSAConfig:
    cfg = with_overrides(AGSAConfig(), SMALL)
    return with_overrides(cfg, extra) if extra else cfg


class ScriptedGate:
    """Requests a takeover at the listed env steps (the loop still applies previous_intervene)."""

    name = "scripted"

    def __init__(self, steps: set[int]) -> None:
        self.steps = steps
        self.asked: list[int] = []

    def decide(self, obs: np.ndarray, agent_action: np.ndarray, env_step: int) -> GateDecision:
        self.asked.append(env_step)
        hit = env_step in self.steps
        return GateDecision(hit, float(hit))

    def load_weights(self, weights: dict[str, Any]) -> None:
        pass

    def state_dict(self) -> dict[str, Any]:
        return {}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        pass


def build(
    env: ChainEnv,
    cfg: AGSAConfig,
    condition: Condition | str = "agsa",
    policy: Any = None,
    gate: Any = None,
    seed: int = 0,
    participant: ChainParticipant | None = None,
) -> tuple[Trainer, InteractionLoop, ChainParticipant]:
    cond = get_condition(condition) if isinstance(condition, str) else condition
    trainer = Trainer(env.obs_dim, env.act_dim, cfg, cond, seed)
    agents = trainer.make_agents(seed)
    if policy is not None or gate is not None:
        agents = Agents(policy or agents.policy, gate if gate is not None else agents.gate)
    participant = participant or ChainParticipant(env, seed=seed)
    loop = InteractionLoop(env, agents, trainer.buffers, cfg, participant, cond)
    return trainer, loop, participant


def run_steps(trainer: Trainer, loop: InteractionLoop, env_steps: int, train: bool = True) -> list[Any]:
    """Advance the loop headless for env_steps control steps, one update per step; all events."""
    events: list[Any] = []
    target = loop.stats.env_steps + env_steps
    while loop.stats.env_steps < target:
        ev = loop.advance()
        events += ev
        n = sum(isinstance(e, StepRecord) for e in ev)
        if n and train:
            trainer.train(n)
            loop.load_weights(trainer.publish())
    return events


__all__ = ["ChainEnv", "ChainParticipant", "FixedPolicy", "ScriptedGate", "build", "run_steps", "small_config"]
