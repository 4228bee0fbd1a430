"""The condition registry: every condition by name, listed here in one place.

Names are what protocols and ``--condition`` / ``--conditions`` use:

=====================  ===========  ===========================================  ====================================
name                   gating       gate                                         learner
=====================  ===========  ===========================================  ====================================
agsa                   agent        AGSA's value gate (paper §3.5)               TD3 on r_pi = -1/0
agsa-selective         agent        value gate, centred I, penalties, epsilon    TD3 on r_pi (+ failures)
agsa-no-pref ...       agent        value gate, an ablation of Table 2           TD3 on r_pi (or r_psi)
pvp                    human        participant.wants_takeover (with lapses)     TD3 + PVP proxy values, reward-free,
                                                                                 the reference's settings
pvp-table7             human        participant.wants_takeover (with lapses)     PVP, per-sample loss, Table 7 settings
rlif                   human        participant.wants_takeover                   TD3 on r = -1 before a takeover
ensemble-dagger        agent        ensemble variance > 0.01 (Table 7)           ensemble of 5 BC policies
failure-prediction     agent        classifier of the participant's decisions    BC + next-state reconstruction
bcva                   agent        V(s) < bcva_threshold (goal-reaching value)  BC + value head (one network)
dagger                 agent        random switch (dagger_switch_prob)           BC
bc                     participant  the participant always drives                BC
gail                   participant  drives the first gail_demo_steps, then never TD3 on a discriminator's reward
agsa-fp-gate           agent        failure-prediction classifier                AGSA's TD3 on r_pi
agsa-ensemble-gate     agent        variance of a BC ensemble trained on D_h     AGSA's TD3 on r_pi
agsa-lambda-0.01 ...   agent        AGSA's value gate, lambda / T of Table 3     AGSA's TD3 on r_pi
=====================  ===========  ===========================================  ====================================

What a condition is (``Condition``, AGSA's default factories) is in agsa/condition.py; the baselines'
gates and learners are built by agsa/baselines/factories.py. Neither imports this module, so the
registry is built when it is imported, with no import cycle and no registration as a side effect.

The baselines that learn from neither I(s_t) nor p_t turn both prompts off (``ablations.use_eval_feedback``,
``ablations.use_pref_feedback`` = False), so a participant is not asked questions nobody reads.
"""

from __future__ import annotations

from typing import Any

from agsa.baselines import factories as f
from agsa.condition import Condition
from agsa.config import ConfigError

__all__ = ["CONDITIONS", "Condition", "condition_names", "get_condition"]

NO_FEEDBACK = {"ablations": {"use_eval_feedback": False, "use_pref_feedback": False}}
"""Conditions that use no evaluative or preference answer do not ask for them."""

SELECTIVE_OVERRIDES: dict[str, Any] = {
    "options": {
        "failure_as_takeover": True,
        "learner_continues_through_takeover": True,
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

PVP_REFERENCE_OVERRIDES: dict[str, Any] = {
    "learner": {
        "lr": 1e-4,
        "weight_decay": 0.0,
        "batch_size": 128,
        "exploration_noise": 0.0,
        "learning_starts": 100,
        "buffer_size": 50_000,
    },
    # The reference's takeovers (egpo/fakehuman_env.py FakeHumanEnv.step): decided afresh at every step, so a
    # takeover lasts as long as the rule holds, at least 1 step, and may start again right after one.
    "intervention": {"min_steps": 1, "cooldown": False},
}
"""``pvp``: the settings PVP's authors train with (metadriverse/pvp ``pvp/experiments/metadrive/
train_pvp_metadrive.py`` l. 66-89): ``learning_rate=1e-4`` with SB3's Adam and no weight decay (AdamW at
weight decay 0 is Adam), ``batch_size=128`` "for real-time copilot", ``action_noise=None``,
``learning_starts=100`` (uniform random actions until then: ``baselines.pvp_random_warmup_steps``) and
``buffer_size=50_000``. Their loss averaging and batch rule are BaselineConfig's PVP defaults
(``pvp_proxy_averaging = "reference"``, ``pvp_full_buffers_only``). TD3's own settings (tau 0.005, gamma 0.99,
policy delay 2, target noise 0.2 clipped at 0.5, one update per step) are the same as ours."""

PVP_TABLE7_OVERRIDES: dict[str, Any] = {
    "baselines": {"pvp_proxy_averaging": "per-sample", "pvp_full_buffers_only": False, "pvp_random_warmup_steps": 0},
}
"""``pvp-table7``: PVP as this harness ran it before issue 26: the paper's per-sample proxy form, Table 7's
'Common' learner settings (AdamW 3e-4, weight decay 1e-3, batch 256, N(0, 0.1) exploration, 256 warm-up
transitions, no random actions) and half-half batches from the first takeover sample."""

AGSA_CONDITIONS = [
    Condition("agsa", "AGSA (paper §3.5): value gate, r_g = I + lambda sum r_psi, r_pi = -1/0"),
    Condition(
        "agsa-selective",
        "AGSA + centred I, missed-takeover and failure penalties, gate exploration (not in the paper; measured)",
        overrides=SELECTIVE_OVERRIDES,
    ),
    # Table 2: the ablations of AGSA's feedback (its gate ablations are below, with the baselines' gates).
    Condition(
        "agsa-no-pref",
        "AGSA w/o human preference feedback: the lambda r_psi term removed from r_g",
        overrides={"ablations": {"use_pref_feedback": False}},
    ),
    Condition(
        "agsa-no-eval",
        "AGSA w/o human evaluative feedback: I(s_t) removed from r_g",
        overrides={"ablations": {"use_eval_feedback": False}},
    ),
    Condition(
        "agsa-rpsi-as-rpi",
        "AGSA w/ r_psi as r_pi: the learner is trained on the preference reward model",
        overrides={"ablations": {"rpsi_as_rpi": True}},
    ),
]

BASELINES = [
    Condition(
        "pvp",
        "PVP (Peng et al. 2023): human-gated; TD3 critic pushed to +1 on the participant's actions and -1 on "
        "the agent's at takeover steps, TD elsewhere, reward-free",
        overrides=PVP_REFERENCE_OVERRIDES,
        human_gated=True,
        make_gate=None,
        make_gate_learner=f.no_gate_learner,
        make_learner=f.pvp_learner,
        make_policy=f.pvp_policy,
    ),
    Condition(
        "pvp-table7",
        "PVP with the paper's per-sample proxy loss and Table 7's common learner settings (the harness's PVP "
        "before issue 26)",
        overrides=PVP_TABLE7_OVERRIDES,
        human_gated=True,
        make_gate=None,
        make_gate_learner=f.no_gate_learner,
        make_learner=f.pvp_learner,
        make_policy=f.pvp_policy,
    ),
    Condition(
        "rlif",
        "RLIF (Luo et al. 2024): human-gated; off-policy TD3 with reward -1 on the transition before a "
        "takeover, 0 otherwise",
        human_gated=True,
        make_gate=None,
        make_gate_learner=f.no_gate_learner,
        make_learner=f.rlif_learner,
        takeover_ends_learner_trajectory=False,
    ),
    Condition(
        "ensemble-dagger",
        "EnsembleDAgger (Menda et al. 2019): takeover when the BC ensemble's action variance exceeds "
        "ensemble_threshold; the ensemble imitates the participant",
        overrides=NO_FEEDBACK,
        make_gate=f.ensemble_gate,
        make_gate_learner=f.ensemble_gate_learner,
        make_learner=f.ensemble_learner,
        make_policy=f.ensemble_policy,
    ),
    Condition(
        "failure-prediction",
        "Failure prediction (Liu et al. 2023a): a gate imitating the participant's takeover decisions; "
        "learner trained by imitation + next-state reconstruction",
        overrides=NO_FEEDBACK,
        make_gate=f.fp_gate,
        make_gate_learner=f.fp_gate_learner,
        make_learner=f.fp_learner,
        make_policy=f.fp_policy,
        labels_takeovers=True,
    ),
    Condition(
        "bcva",
        "BCVA (Gokmen et al. 2023): takeover when a value of goal-reaching rewards, learned jointly with the BC "
        "policy, falls below bcva_threshold; the policy imitates the participant",
        overrides=NO_FEEDBACK,
        make_gate=f.bcva_gate,
        make_gate_learner=f.bcva_gate_learner,
        make_learner=f.bcva_learner,
        make_policy=f.bcva_policy,
        records_transitions=True,
    ),
    Condition(
        "dagger",
        "DAgger (Ross et al. 2011): random switches to the participant; the learner imitates the participant",
        overrides=NO_FEEDBACK,
        make_gate=f.random_gate,
        make_gate_learner=f.no_gate_learner,
        make_learner=f.bc_learner,
        make_policy=f.bc_policy,
    ),
    Condition(
        "bc",
        "BC: the participant drives throughout; the learner imitates the participant's data (Table 4's BC: a "
        "30K-step dataset, so run it at 30,000 env steps)",
        human_gated=True,
        make_gate=None,
        make_gate_learner=f.no_gate_learner,
        make_learner=f.bc_learner,
        make_policy=f.bc_policy,
        takeover_rule=f.participant_always_drives,
    ),
    Condition(
        "gail",
        "GAIL (Ho & Ermon 2016): the participant's demonstrations first (baselines.gail_demo_steps), then the "
        "agent in full control, TD3 on the reward -log(1 - D(s, a)) of a discriminator over (s, a)",
        human_gated=True,
        monitored=False,
        make_gate=None,
        make_gate_learner=f.no_gate_learner,
        make_learner=f.gail_learner,
        make_takeover_rule=f.demonstrations_first,
    ),
    Condition(
        "agsa-fp-gate",
        "AGSA w/ failure prediction (Table 2): the gate imitates the participant's takeover decisions; "
        "the learner is AGSA's, on r_pi",
        overrides=NO_FEEDBACK,
        make_gate=f.fp_gate,
        make_gate_learner=f.fp_gate_learner,
        labels_takeovers=True,
    ),
    Condition(
        "agsa-ensemble-gate",
        "AGSA w/ ensemble (Table 2): the gate is the action variance of a BC ensemble trained on the "
        "participant's data; the learner is AGSA's, on r_pi",
        overrides=NO_FEEDBACK,
        make_gate=f.ensemble_gate,
        make_gate_learner=f.ensemble_gate_learner,
    ),
    # Table 3: the hyperparameter variants of AGSA.
    Condition("agsa-lambda-0.01", "AGSA w/ lambda = 0.01 (Table 3)", overrides={"algorithm": {"pref_reward_ratio": 0.01}}),
    Condition("agsa-lambda-0.1", "AGSA w/ lambda = 0.1 (Table 3)", overrides={"algorithm": {"pref_reward_ratio": 0.1}}),
    Condition("agsa-T-2", "AGSA w/ T = 2 (Table 3)", overrides={"algorithm": {"takeover_steps": 2}}),
    Condition("agsa-T-10", "AGSA w/ T = 10 (Table 3)", overrides={"algorithm": {"takeover_steps": 10}}),
]

CONDITIONS: dict[str, Condition] = {c.name: c for c in AGSA_CONDITIONS + BASELINES}
"""Every condition by name."""


def get_condition(name: str) -> Condition:
    """The condition of that name (ConfigError naming the known ones if there is none)."""
    if name not in CONDITIONS:
        raise ConfigError(f"unknown condition '{name}'; known: {', '.join(sorted(CONDITIONS))}")
    return CONDITIONS[name]


def condition_names() -> list[str]:
    """Every registered name, sorted."""
    return sorted(CONDITIONS)
