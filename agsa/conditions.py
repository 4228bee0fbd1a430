"""The condition registry: a name -> how to build its gate, gate learner, learner and reward source.

A condition is configuration, not a fork of the loop (issue 3, item 5). The AGSA
ablations of Table 2 are switches on AGSAConfig; baselines (agsa/baselines/) register
their own entries here with ``register_condition``.

Agent-gated conditions ask the gate at every agent step; human-gated ones
(``human_gated=True``) ask ``participant.wants_takeover`` instead, and the participant
keeps control while it stays true (at least T steps).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch

from agsa.config import AGSAConfig, ConfigError, with_overrides
from agsa.gating import Gate, GateLearner, ValueGate, ValueGateLearner
from agsa.learners import ActingPolicy, Learner, build_learner, build_policy
from agsa.reward_sources import LearnerRewardSource, PreferenceModelReward, ProxyReward

GateFactory = Callable[[int, int, AGSAConfig, np.random.Generator], Gate]
GateLearnerFactory = Callable[[int, int, AGSAConfig], "GateLearner | None"]
LearnerFactory = Callable[[int, int, AGSAConfig, torch.Generator], Learner]
PolicyFactory = Callable[[int, int, AGSAConfig, np.random.Generator], ActingPolicy]
RewardSourceFactory = Callable[[AGSAConfig], LearnerRewardSource]
TakeoverRule = Callable[[Any, Any], bool]
"""(participant, DriveContext) -> does the participant take over now (human-gated conditions)."""


def value_gate(obs_dim: int, act_dim: int, cfg: AGSAConfig, rng: np.random.Generator) -> Gate:
    return ValueGate(obs_dim, cfg.gating, rng)


def value_gate_learner(obs_dim: int, act_dim: int, cfg: AGSAConfig) -> GateLearner:
    return ValueGateLearner(obs_dim, cfg)


def default_learner(obs_dim: int, act_dim: int, cfg: AGSAConfig, gen: torch.Generator) -> Learner:
    return build_learner(obs_dim, act_dim, cfg.learner, gen)


def default_policy(obs_dim: int, act_dim: int, cfg: AGSAConfig, rng: np.random.Generator) -> ActingPolicy:
    return build_policy(obs_dim, act_dim, cfg.learner, rng)


def default_reward_source(cfg: AGSAConfig) -> LearnerRewardSource:
    return PreferenceModelReward() if cfg.rpsi_as_rpi else ProxyReward()


@dataclass(frozen=True)
class Condition:
    """One experimental condition (a column of Table 2 or Table 4)."""

    name: str
    description: str
    overrides: dict[str, Any] = field(default_factory=dict)
    """Applied to the run's AGSAConfig (dotted like with_overrides), e.g. {'use_pref_feedback': False}."""
    human_gated: bool = False
    """True: the participant decides when to take over (PVP, RLIF); no gate is asked."""
    make_gate: GateFactory | None = value_gate
    make_gate_learner: GateLearnerFactory = value_gate_learner
    make_learner: LearnerFactory = default_learner
    """Training side of the learner. A ``BufferLearner`` (agsa/learners/base.py) samples the buffers
    itself: the trainer calls its ``update_from_buffers`` instead of sampling D_l."""
    make_policy: PolicyFactory = default_policy
    """Acting side of the learner (must load what the learner's ``publish()`` returns)."""
    make_reward_source: RewardSourceFactory = default_reward_source
    labels_takeovers: bool = False
    """True: at every agent step the loop asks ``participant.wants_takeover`` and writes the
    answer to D_t (buffers.d_t) for gates that imitate takeover decisions (failure prediction)."""
    takeover_rule: TakeoverRule | None = None
    """Human-gated: replaces ``participant.wants_takeover`` (e.g. BC: the participant always drives)."""

    def config(self, base: AGSAConfig) -> AGSAConfig:
        """The run's configuration with this condition's switches applied."""
        return with_overrides(base, self.overrides) if self.overrides else base

    def asks_evaluation(self, cfg: AGSAConfig) -> bool:
        """Whether the participant is asked I(s_t) after each segment."""
        return not self.human_gated and cfg.use_eval_feedback

    def asks_preference(self, cfg: AGSAConfig) -> bool:
        """Whether the participant is asked p_t (needed for r_psi in r_g or as r_pi)."""
        return not self.human_gated and (cfg.use_pref_feedback or cfg.rpsi_as_rpi)


CONDITIONS: dict[str, Condition] = {}


def register_condition(cond: Condition) -> Condition:
    """Add (or replace) a condition; returns it so modules can register at import."""
    CONDITIONS[cond.name] = cond
    return cond


def get_condition(name: str) -> Condition:
    _load_baselines()
    if name not in CONDITIONS:
        raise ConfigError(f"unknown condition '{name}'; known: {', '.join(sorted(CONDITIONS))}")
    return CONDITIONS[name]


def condition_names() -> list[str]:
    _load_baselines()
    return sorted(CONDITIONS)


def _load_baselines() -> None:
    """Baselines register themselves on import of agsa.baselines (if that package defines any)."""
    import agsa.baselines  # noqa: F401


register_condition(Condition("agsa", "AGSA (paper §3.5): value gate, r_g = I + lambda sum r_psi, r_pi = -1/0"))

SELECTIVE_OVERRIDES: dict[str, Any] = {
    "failure_as_takeover": True,
    "learner_continues_through_takeover": True,
    "gating": {
        "eval_centred": True,
        "missed_takeover_penalty": 1.0,
        "epsilon_start": 0.3,
        "epsilon_end": 0.05,
        "epsilon_decay_steps": 5000,
    },
}
"""``agsa-selective``: AGSA with the options that, measured, make its gate selective and give its learner
something to learn from (BENCHMARKS.md, "AGSA learns to drive"; none is in the paper):
- an unneeded takeover costs the gate -1 (I(s_t) centred to {-1, +1}): with I in {0, 1} a takeover
  never costs anything and the gate asks at every step it may;
- a failure of the learner on a step the gate left to it (a crash, leaving the road: a needed takeover
  missed) costs the gate -1: otherwise a gate whose takeovers cost prefers the crash;
- the same failure gives the learner r_pi = -1 (failure_as_takeover): otherwise a crash is its best outcome;
- the learner's -1 before a takeover is bootstrapped where control returns (learner_continues_through_takeover):
  with the trajectory ended there, a stretch that ends in a takeover is worth -gamma^k whatever its length,
  and a learner that stands still differs little from one that drives;
- the gate explores its own action epsilon-greedily, 0.3 decaying to a floor of 0.05 over 5,000 env steps
  (a centred gate that stopped asking never learns where asking pays); an exploratory takeover gives the
  learner no -1 (a coin flip says nothing about its action)."""

register_condition(
    Condition(
        "agsa-selective",
        "AGSA + centred I, missed-takeover and failure penalties, gate exploration (not in the paper; measured)",
        overrides=SELECTIVE_OVERRIDES,
    )
)
register_condition(
    Condition(
        "agsa-no-pref",
        "AGSA w/o human preference feedback: the lambda r_psi term removed from r_g",
        overrides={"use_pref_feedback": False},
    )
)
register_condition(
    Condition(
        "agsa-no-eval",
        "AGSA w/o human evaluative feedback: I(s_t) removed from r_g",
        overrides={"use_eval_feedback": False},
    )
)
register_condition(
    Condition(
        "agsa-rpsi-as-rpi",
        "AGSA w/ r_psi as r_pi: the learner is trained on the preference reward model",
        overrides={"rpsi_as_rpi": True},
    )
)
