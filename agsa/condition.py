"""What a condition is: the ``Condition`` type and AGSA's own factories (its gate, gate learner,
learner, acting policy and reward source), which a condition uses unless it names others.

A condition is configuration, not a fork of the loop: the AGSA ablations of Table 2 are switches
on AGSAConfig, the baselines (agsa/baselines/factories.py) swap factories. Every condition by
name is in the registry, agsa/conditions.py.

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

from agsa.config import AGSAConfig
from agsa.gating import Gate, GateLearner, ValueGate, ValueGateLearner, gate_input_dim
from agsa.learners import ActingPolicy, Learner, build_learner, build_policy
from agsa.reward_sources import LearnerRewardSource, PreferenceModelReward, ProxyReward

GateFactory = Callable[[int, int, AGSAConfig, np.random.Generator], Gate]
GateLearnerFactory = Callable[[int, int, AGSAConfig], "GateLearner | None"]
LearnerFactory = Callable[[int, int, AGSAConfig, torch.Generator], Learner]
PolicyFactory = Callable[[int, int, AGSAConfig, np.random.Generator], ActingPolicy]
RewardSourceFactory = Callable[[AGSAConfig], LearnerRewardSource]
TakeoverRule = Callable[[Any, Any], bool]
"""(participant, DriveContext) -> does the participant take over now (human-gated conditions)."""
TakeoverRuleFactory = Callable[[AGSAConfig], TakeoverRule]
"""The run's configuration -> its takeover rule (a rule with a setting, e.g. GAIL's demonstration steps)."""


def value_gate(obs_dim: int, act_dim: int, cfg: AGSAConfig, rng: np.random.Generator) -> Gate:
    return ValueGate(gate_input_dim(obs_dim, act_dim, cfg), cfg.gating, cfg.options, rng)


def value_gate_learner(obs_dim: int, act_dim: int, cfg: AGSAConfig) -> GateLearner:
    return ValueGateLearner(gate_input_dim(obs_dim, act_dim, cfg), cfg)


def default_learner(obs_dim: int, act_dim: int, cfg: AGSAConfig, gen: torch.Generator) -> Learner:
    return build_learner(obs_dim, act_dim, cfg.learner, gen)


def default_policy(obs_dim: int, act_dim: int, cfg: AGSAConfig, rng: np.random.Generator) -> ActingPolicy:
    return build_policy(obs_dim, act_dim, cfg.learner, rng)


def default_reward_source(cfg: AGSAConfig) -> LearnerRewardSource:
    return PreferenceModelReward() if cfg.ablations.rpsi_as_rpi else ProxyReward()


@dataclass(frozen=True)
class Condition:
    """One experimental condition (a column of Table 2 or Table 4)."""

    name: str
    description: str
    overrides: dict[str, Any] = field(default_factory=dict)
    """The condition's switches, e.g. {'ablations': {'use_pref_feedback': False}}: the second layer of
    ``agsa.resolve.resolve_config``, above the defaults and below a protocol's overrides and ``--set``."""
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
    make_takeover_rule: TakeoverRuleFactory | None = None
    """Human-gated: builds the rule from the run's configuration instead (GAIL: the participant drives the first
    ``baselines.gail_demo_steps``); wins over ``takeover_rule``."""
    monitored: bool | None = None
    """Does the participant watch every step, so that Table 4 counts every env step as human involvement?
    None = ``human_gated`` (PVP, RLIF, BC); GAIL: False, only its demonstrations involve the participant."""
    takeover_ends_learner_trajectory: bool = True
    """Algorithm 1 line 5: the learner's r_pi = -1 transition before a takeover is terminal (done = 1), its
    trajectory ended there. False (RLIF): the -1 transition is bootstrapped at the state where the takeover
    starts, as pd-perry/RLIF ``examples/train_rlif_main.py`` stores it with the step's own env mask. A fall
    stays terminal either way."""
    records_transitions: bool = False
    """True: the loop writes every executed step with the env's reward and outcome to D_v (buffers.d_v), for
    learners that learn a value of the environment's outcomes (BCVA's goal-reaching rewards)."""

    def takeover_rule_for(self, cfg: AGSAConfig) -> TakeoverRule | None:
        """The human-gated takeover rule of a run with configuration ``cfg`` (None: the participant's own)."""
        return self.make_takeover_rule(cfg) if self.make_takeover_rule is not None else self.takeover_rule

    @property
    def participant_monitors(self) -> bool:
        """Whether every env step counts as human involvement (``monitored``, default ``human_gated``)."""
        return self.human_gated if self.monitored is None else self.monitored

    def asks_evaluation(self, cfg: AGSAConfig) -> bool:
        """Whether the participant is asked I(s_t) after each segment."""
        return not self.human_gated and cfg.ablations.use_eval_feedback

    def asks_preference(self, cfg: AGSAConfig) -> bool:
        """Whether the participant is asked p_t (needed for r_psi in r_g or as r_pi)."""
        return not self.human_gated and (cfg.ablations.use_pref_feedback or cfg.ablations.rpsi_as_rpi)
