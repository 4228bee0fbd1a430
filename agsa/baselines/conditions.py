"""The baseline conditions and AGSA's ablations, registered in agsa.conditions' registry.

Names are what protocols and ``--condition`` / ``--conditions`` use:

=====================  ===========  ===========================================  ====================================
name                   gating       gate                                         learner
=====================  ===========  ===========================================  ====================================
pvp                    human        participant.wants_takeover (with lapses)     TD3 + PVP proxy values, reward-free
rlif                   human        participant.wants_takeover                   TD3 on r = -1 before a takeover
ensemble-dagger        agent        ensemble variance > 0.01 (Table 7)           ensemble of 5 BC policies
failure-prediction     agent        classifier of the participant's decisions    BC + next-state reconstruction
dagger                 agent        random switch (dagger_switch_prob)           BC
bc                     participant  the participant always drives                BC
agsa-fp-gate           agent        failure-prediction classifier                AGSA's TD3 on r_pi
agsa-ensemble-gate     agent        variance of a BC ensemble trained on D_h     AGSA's TD3 on r_pi
agsa-lambda-0.01 ...   agent        AGSA's value gate, lambda / T of Table 3     AGSA's TD3 on r_pi
=====================  ===========  ===========================================  ====================================

(agsa, agsa-no-pref, agsa-no-eval and agsa-rpsi-as-rpi are registered by agsa/conditions.py.)

The baselines that learn from neither I(s_t) nor p_t turn both prompts off (``use_eval_feedback``,
``use_pref_feedback`` = False), so a participant is not asked questions nobody reads.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from agsa.baselines.ensemble import EnsembleGate, EnsembleGateLearner, EnsembleLearner, EnsemblePolicy
from agsa.baselines.failure_prediction import (
    FailurePredictionGate,
    FailurePredictionGateLearner,
    ReconstructionImitationLearner,
    ReconstructionPolicy,
)
from agsa.baselines.imitation import BCPolicy, DeterministicPolicy, ImitationLearner
from agsa.baselines.pvp import PVPLearner
from agsa.baselines.rlif import RLIFLearner
from agsa.baselines.switching import RandomSwitchGate
from agsa.conditions import Condition, register_condition
from agsa.config import AGSAConfig
from agsa.gating import Gate

NO_FEEDBACK = {"use_eval_feedback": False, "use_pref_feedback": False}
"""Conditions that use no evaluative or preference answer do not ask for them."""


def _no_gate_learner(obs_dim: int, act_dim: int, cfg: AGSAConfig) -> None:
    return None


def _always(participant: Any, ctx: Any) -> bool:
    return True


# -- gates ------------------------------------------------------------------------------------------
def _ensemble_gate(obs_dim: int, act_dim: int, cfg: AGSAConfig, rng: np.random.Generator) -> Gate:
    b = cfg.baselines
    return EnsembleGate(
        obs_dim, act_dim, cfg.learner.hidden, b.ensemble_size, cfg.ensemble_threshold, b.ensemble_warmup_samples
    )


def _ensemble_gate_learner(obs_dim: int, act_dim: int, cfg: AGSAConfig) -> EnsembleGateLearner:
    return EnsembleGateLearner(obs_dim, act_dim, cfg.learner, cfg.baselines.ensemble_size)


def _fp_gate(obs_dim: int, act_dim: int, cfg: AGSAConfig, rng: np.random.Generator) -> Gate:
    return FailurePredictionGate(obs_dim, act_dim, cfg.learner.hidden, cfg.baselines.fp_threshold)


def _fp_gate_learner(obs_dim: int, act_dim: int, cfg: AGSAConfig) -> FailurePredictionGateLearner:
    return FailurePredictionGateLearner(obs_dim, act_dim, cfg.learner)


def _random_gate(obs_dim: int, act_dim: int, cfg: AGSAConfig, rng: np.random.Generator) -> Gate:
    return RandomSwitchGate(cfg.baselines.dagger_switch_prob, rng)


# -- learners (training side) and their acting policies ------------------------------------------------
def _pvp_learner(obs_dim: int, act_dim: int, cfg: AGSAConfig, gen: torch.Generator) -> PVPLearner:
    return PVPLearner(obs_dim, act_dim, cfg.learner, cfg.baselines, gen)


def _rlif_learner(obs_dim: int, act_dim: int, cfg: AGSAConfig, gen: torch.Generator) -> RLIFLearner:
    return RLIFLearner(obs_dim, act_dim, cfg.learner, cfg.baselines, gen)


def _bc_learner(obs_dim: int, act_dim: int, cfg: AGSAConfig, gen: torch.Generator) -> ImitationLearner:
    return ImitationLearner(obs_dim, act_dim, cfg.learner, gen)


def _bc_policy(obs_dim: int, act_dim: int, cfg: AGSAConfig, rng: np.random.Generator) -> DeterministicPolicy:
    return DeterministicPolicy(BCPolicy(obs_dim, act_dim, cfg.learner.hidden))


def _ensemble_learner(obs_dim: int, act_dim: int, cfg: AGSAConfig, gen: torch.Generator) -> EnsembleLearner:
    return EnsembleLearner(obs_dim, act_dim, cfg.learner, cfg.baselines.ensemble_size)


def _ensemble_policy(obs_dim: int, act_dim: int, cfg: AGSAConfig, rng: np.random.Generator) -> EnsemblePolicy:
    return EnsemblePolicy(obs_dim, act_dim, cfg.learner.hidden, cfg.baselines.ensemble_size)


def _fp_learner(obs_dim: int, act_dim: int, cfg: AGSAConfig, gen: torch.Generator) -> ReconstructionImitationLearner:
    b = cfg.baselines
    return ReconstructionImitationLearner(obs_dim, act_dim, cfg.learner, b.fp_latent_dim, b.fp_recon_weight)


def _fp_policy(obs_dim: int, act_dim: int, cfg: AGSAConfig, rng: np.random.Generator) -> DeterministicPolicy:
    return DeterministicPolicy(ReconstructionPolicy(obs_dim, act_dim, cfg.learner.hidden, cfg.baselines.fp_latent_dim))


# -- the registry ----------------------------------------------------------------------------------------
BASELINES = [
    Condition(
        "pvp",
        "PVP (Peng et al. 2023): human-gated; TD3 critic pushed to +1 on the participant's actions and -1 on "
        "the agent's at takeover steps, TD elsewhere, reward-free",
        human_gated=True,
        make_gate=None,
        make_gate_learner=_no_gate_learner,
        make_learner=_pvp_learner,
    ),
    Condition(
        "rlif",
        "RLIF (Luo et al. 2024): human-gated; off-policy TD3 with reward -1 on the transition before a "
        "takeover, 0 otherwise",
        human_gated=True,
        make_gate=None,
        make_gate_learner=_no_gate_learner,
        make_learner=_rlif_learner,
    ),
    Condition(
        "ensemble-dagger",
        "EnsembleDAgger (Menda et al. 2019): takeover when the BC ensemble's action variance exceeds "
        "ensemble_threshold; the ensemble imitates the participant",
        overrides=NO_FEEDBACK,
        make_gate=_ensemble_gate,
        make_gate_learner=_ensemble_gate_learner,
        make_learner=_ensemble_learner,
        make_policy=_ensemble_policy,
    ),
    Condition(
        "failure-prediction",
        "Failure prediction (Liu et al. 2023a): a gate imitating the participant's takeover decisions; "
        "learner trained by imitation + next-state reconstruction",
        overrides=NO_FEEDBACK,
        make_gate=_fp_gate,
        make_gate_learner=_fp_gate_learner,
        make_learner=_fp_learner,
        make_policy=_fp_policy,
        labels_takeovers=True,
    ),
    Condition(
        "dagger",
        "DAgger (Ross et al. 2011): random switches to the participant; the learner imitates the participant",
        overrides=NO_FEEDBACK,
        make_gate=_random_gate,
        make_gate_learner=_no_gate_learner,
        make_learner=_bc_learner,
        make_policy=_bc_policy,
    ),
    Condition(
        "bc",
        "BC: the participant drives throughout; the learner imitates the participant's data",
        human_gated=True,
        make_gate=None,
        make_gate_learner=_no_gate_learner,
        make_learner=_bc_learner,
        make_policy=_bc_policy,
        takeover_rule=_always,
    ),
    Condition(
        "agsa-fp-gate",
        "AGSA w/ failure prediction (Table 2): the gate imitates the participant's takeover decisions; "
        "the learner is AGSA's, on r_pi",
        overrides=NO_FEEDBACK,
        make_gate=_fp_gate,
        make_gate_learner=_fp_gate_learner,
        labels_takeovers=True,
    ),
    Condition(
        "agsa-ensemble-gate",
        "AGSA w/ ensemble (Table 2): the gate is the action variance of a BC ensemble trained on the "
        "participant's data; the learner is AGSA's, on r_pi",
        overrides=NO_FEEDBACK,
        make_gate=_ensemble_gate,
        make_gate_learner=_ensemble_gate_learner,
    ),
    # Table 3: the hyperparameter variants of AGSA.
    Condition("agsa-lambda-0.01", "AGSA w/ lambda = 0.01 (Table 3)", overrides={"pref_reward_ratio": 0.01}),
    Condition("agsa-lambda-0.1", "AGSA w/ lambda = 0.1 (Table 3)", overrides={"pref_reward_ratio": 0.1}),
    Condition("agsa-T-2", "AGSA w/ T = 2 (Table 3)", overrides={"takeover_steps": 2}),
    Condition("agsa-T-10", "AGSA w/ T = 10 (Table 3)", overrides={"takeover_steps": 10}),
]

for _cond in BASELINES:
    register_condition(_cond)
