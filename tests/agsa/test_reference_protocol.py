"""RLIF's reference protocol (issue 22): the rlif-reference judgement, fixed-length interventions, the
cooldown, fall handling and prior expert data. Chain-world tests pin the loop's buffer writes; the judge
tests run the shipped Hopper experts."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from agsa.conditions import Condition, get_condition
from agsa.config import EnvConfig, MapBlock, with_overrides
from agsa.errors import ConfigError
from agsa.loop import StepRecord
from agsa.participants.base import DriveContext
from agsa.participants.judgement import RLIFReferenceJudgement
from agsa.participants.simulated import make_participant
from agsa.resolve import resolve_config
from agsa.runner import fill_prior_data
from agsa.sim.mujoco_env import MujocoEnv
from app.core.protocol import load_protocol
from tests.agsa.helpers import ChainEnv, ChainParticipant, FixedPolicy, ScriptedGate, build, small_config

ROOT = Path(__file__).resolve().parents[2]
HUMAN_GATED = Condition("test-human-gated", "participant decides", human_gated=True, make_gate=None,
                        make_gate_learner=lambda *a: None)


def controllers(env: ChainEnv, intervention: dict, episodes: int = 1) -> str:
    cfg = with_overrides(small_config(), {"intervention": intervention})
    _, loop, _ = build(env, cfg, condition=HUMAN_GATED, policy=FixedPolicy(0.5))
    events: list = []
    while loop.stats.episodes_done < episodes:
        events += loop.advance()
    return "".join("h" if e.controller == "human" else "a" for e in events if isinstance(e, StepRecord))


def test_fixed_interventions_last_exactly_T_then_one_agent_step_then_the_rule_again():
    env = ChainEnv(length=14, danger=tuple(range(4, 11)), seed=0)  # the participant wants control on 4..10
    # extend (today): one takeover from cell 4 while wanted, through cell 10.
    assert controllers(env, {"mode": "extend"}) == "aaaa" + "h" * 7 + "aa"
    # fixed (RLIF's intervene_n_steps = 4): 4..7 by the participant, 8 by the agent (cooldown), 9..12 again.
    assert controllers(env, {"mode": "fixed"}) == "aaaa" + "hhhh" + "a" + "hhhh"
    # fixed without the cooldown: the rule is asked again at once at cell 8 (8..11), then cell 12 is safe.
    assert controllers(env, {"mode": "fixed", "cooldown": False}) == "aaaa" + "hhhh" + "hhhh" + "a"


def test_extend_with_no_minimum_hands_back_as_soon_as_the_participant_stops_wanting():
    env = ChainEnv(length=10, danger=(4, 6), seed=0)
    # Minimum T = 4 (today): the participant drives 4..7 although only 4 and 6 call for it.
    assert controllers(env, {"mode": "extend"}) == "aaaa" + "hhhh" + "a"
    # PVP's fake human: no minimum; 5 is the step after a takeover, 6 wanted again.
    assert controllers(env, {"mode": "extend", "min_steps": 1}) == "aaaa" + "h" + "a" + "h" + "aa"


def test_the_oracle_gate_takes_over_where_the_participant_would_and_keeps_agsas_writes():
    env = ChainEnv(length=14, danger=tuple(range(4, 11)), seed=0)  # the participant wants control on 4..10
    never = ScriptedGate(set())  # Eq. 1 alone would never ask
    cfg = with_overrides(small_config(), {"options": {"gate_oracle": True}})
    trainer, loop, _ = build(env, cfg, policy=FixedPolicy(0.5), gate=never)
    events: list = []
    while loop.stats.episodes_done < 1:
        events += loop.advance()
    ctl = "".join("h" if e.controller == "human" else "a" for e in events if isinstance(e, StepRecord))
    # RLIF's decisions on AGSA's path: T = 4 steps by the participant, one agent step, the rule again.
    assert ctl == "aaaa" + "hhhh" + "a" + "hhhh"
    assert never.asked  # the gate still decides (and is logged); its decision is not used
    d_l = trainer.buffers.d_l.all()
    # The literal AGSA's line 5: the learner's step before each of the two takeovers gets -1 and ends there.
    assert d_l.rewards.tolist().count(-1) == 2 and d_l.dones[d_l.rewards == -1].tolist() == [1, 1]
    # Off (the paper): the same gate never takes over.
    trainer, loop, _ = build(env, small_config(), policy=FixedPolicy(0.5), gate=ScriptedGate(set()))
    while loop.stats.episodes_done < 1:
        loop.advance()
    assert loop.stats.takeovers == 0


def test_the_hand_over_leaves_the_decisions_to_the_gate_from_its_step_on():
    env = ChainEnv(length=14, danger=tuple(range(4, 11)), seed=0)  # the participant wants control on 4..10
    never = ScriptedGate(set())
    cfg = with_overrides(small_config(), {"options": {"gate_oracle_until": 5}})
    _, loop, _ = build(env, cfg, policy=FixedPolicy(0.5), gate=never)
    events: list = []
    while loop.stats.episodes_done < 1:
        events += loop.advance()
    ctl = "".join("h" if e.controller == "human" else "a" for e in events if isinstance(e, StepRecord))
    # The decision at step 4 is the participant's (4 < 5); from step 9 on the gate's, which never asks.
    assert ctl == "aaaa" + "hhhh" + "aaaaa" and loop.stats.takeovers == 1
    with pytest.raises(ConfigError, match="gate_oracle_until must be >= 0"):
        with_overrides(small_config(), {"options": {"gate_oracle_until": -1}})
    with pytest.raises(ConfigError, match="exclude each other"):
        with_overrides(small_config(), {"options": {"gate_oracle": True, "gate_oracle_until": 100}})


def fall_buffer(handling: str):
    env = ChainEnv(length=10, danger=(3,), seed=0)  # the learner's action -0.5 terminates at cell 3 (a fall)
    cfg = with_overrides(small_config(), {"options": {"fall_handling": handling}})
    trainer, loop, _ = build(env, cfg, policy=FixedPolicy(-0.5), gate=ScriptedGate(set()))
    while loop.stats.episodes_done < 1:
        loop.advance()
    return trainer.buffers.d_l.all()


def test_fall_handling_terminal_reference_and_failure_as_takeover():
    terminal = fall_buffer("terminal")
    assert terminal.rewards.tolist() == [0, 0, 0, 0] and terminal.dones.tolist() == [0, 0, 0, 1]
    reference = fall_buffer("reference")  # the episode's last transition is never stored
    assert reference.rewards.tolist() == [0, 0, 0] and reference.dones.tolist() == [0, 0, 0]
    penalised = fall_buffer("failure-as-takeover")
    assert penalised.rewards.tolist() == [0, 0, 0, -1] and penalised.dones.tolist() == [0, 0, 0, 1]


def test_the_reference_protocol_resolves_to_the_references_settings():
    proto = load_protocol(ROOT / "study_protocols" / "hopper_rlif.toml")
    cfg = proto.condition("rlif").resolved().cfg
    assert cfg.intervention.mode == "fixed" and cfg.algorithm.takeover_steps == 4
    assert cfg.options.fall_handling == "reference" and cfg.options.prior_expert_episodes == 10
    ln = cfg.learner
    assert (ln.algo, ln.hidden, ln.critic_ensemble_size, ln.critic_target_subset) == ("sac", (256, 256, 256), 10, 2)
    assert ln.critic_layer_norm and not ln.sac_backup_entropy and ln.sac_target_entropy_scale == 0.5
    assert ln.weight_decay == 0.0 and not cfg.baselines.rlif_train_on_human
    agsa = proto.condition("agsa").resolved().cfg
    assert agsa.options.prior_expert_episodes == 0 and agsa.intervention == resolve_config("agsa").cfg.intervention
    # agsa-action-gate-mild is agsa-action-gate but for the charge of an unneeded takeover (-0.25, not -1).
    gate, mild = (proto.condition(n).resolved().cfg for n in ("agsa-action-gate", "agsa-action-gate-mild"))
    assert gate.options.gate_sees_action and gate.options.eval_centred
    assert (mild.options.eval_centred, mild.options.unneeded_cost) == (False, 0.25)
    assert replace(mild, options=replace(mild.options, eval_centred=True, unneeded_cost=0.0)) == gate
    # agsa-soft-gate is agsa-action-gate but for taking over with the gate's odds, tau = 1/ln 19 (RLIF's 95/5).
    soft = proto.condition("agsa-soft-gate").resolved().cfg
    assert soft.options.gate_temperature == pytest.approx(1 / math.log(19), abs=1e-4)
    assert replace(soft, options=replace(soft.options, gate_temperature=0.0)) == gate
    # agsa-myopic-gate is agsa-action-gate but for the gate's discount (0: Q_g's advantage is one step's r_g).
    myopic = proto.condition("agsa-myopic-gate").resolved().cfg
    assert myopic.gating.gamma == 0.0 and gate.gating.gamma == 0.99
    assert replace(myopic, gating=replace(myopic.gating, gamma=0.99)) == gate
    boot = proto.condition("agsa-myopic-bootstrap-gate").resolved().cfg
    assert replace(boot, options=replace(boot.options, bootstrap_heads=0)) == myopic and boot.options.bootstrap_heads == 5
    # agsa-myopic-explore-gate is agsa-myopic-gate but for its epsilon, held at 0.3 (agsa-selective: 0.3 -> 0.05).
    explore = proto.condition("agsa-myopic-explore-gate").resolved().cfg
    assert (explore.options.epsilon_start, explore.options.epsilon_end) == (0.3, 0.3)
    assert (myopic.options.epsilon_start, myopic.options.epsilon_end) == (0.3, 0.05)
    assert replace(explore, options=replace(explore.options, epsilon_end=0.05)) == myopic
    # agsa-myopic-contrast-gate is agsa-myopic-gate but for the participant's action contrasted in D_g.
    contrast = proto.condition("agsa-myopic-contrast-gate").resolved().cfg
    assert contrast.options.gate_contrast_participant_action and not myopic.options.gate_contrast_participant_action
    assert replace(contrast, options=replace(contrast.options, gate_contrast_participant_action=False)) == myopic
    # agsa-selective-fp-gate: Table 2's failure-prediction gate on agsa-selective's learner path with RLIF's prior
    # data: the learner's settings and writes are those of agsa-selective-oracle-gate, which learned.
    fp = proto.condition("agsa-selective-fp-gate")
    fpc, oracle_sel = fp.resolved().cfg, proto.condition("agsa-selective-oracle-gate").resolved().cfg
    assert fp.method_name == "agsa-fp-gate" and get_condition("agsa-fp-gate").labels_takeovers
    assert fpc.learner == oracle_sel.learner and fpc.algorithm.takeover_steps == 4
    for key in ("fall_handling", "prior_expert_episodes", "failure_as_takeover", "learner_continues_through_takeover"):
        assert getattr(fpc.options, key) == getattr(oracle_sel.options, key), key
    assert not fpc.options.gate_oracle and fpc.intervention == oracle_sel.intervention
    # The oracle-gate diagnostics are agsa-prior and agsa-selective but for whose decisions take over.
    for base, oracle in (("agsa-prior", "agsa-prior-oracle-gate"), ("agsa-selective", "agsa-selective-oracle-gate"),
                         ("agsa-action-gate", "agsa-action-gate-oracle-gate")):
        b, o = (proto.condition(n).resolved().cfg for n in (base, oracle))
        assert o.options.gate_oracle and not b.options.gate_oracle
        assert replace(o, options=replace(o.options, gate_oracle=False)) == b


@pytest.mark.parametrize(("env", "gym_id", "ensemble_threshold", "bcva"), [
    ("walker2d", "Walker2d-v5", 0.1, ("termination", 0.99, -0.5)),
    ("halfcheetah", "HalfCheetah-v5", 0.05, ("last_step", 0.999, 0.0)),
])
def test_the_other_reference_protocols_are_hoppers_but_for_the_environment_and_thresholds(
        env, gym_id, ensemble_threshold, bcva):
    hopper = load_protocol(ROOT / "study_protocols" / "hopper_rlif.toml")
    other = load_protocol(ROOT / "study_protocols" / f"{env}_rlif.toml")
    paper_text = load_protocol(ROOT / "study_protocols" / f"{env}.toml")  # the baselines' thresholds come from it
    assert other.env_config().gym_id == gym_id and hopper.env_config().gym_id == "Hopper-v5"
    # HalfCheetah never terminates: the two ablations of how a fall is stored are left out there.
    falls = {"rlif-terminal", "rlif-fall-penalty"} if env == "halfcheetah" else set()
    assert {c.name for c in other.model.conditions} == {c.name for c in hopper.model.conditions} - falls
    for name in ("rlif", "agsa", "agsa-prior", "agsa-selective", "agsa-action-gate", "agsa-action-gate-mild", "agsa-soft-gate", "agsa-myopic-gate", "agsa-myopic-bootstrap-gate", "agsa-myopic-explore-gate", "agsa-myopic-contrast-gate", "agsa-selective-fp-gate",
                 "agsa-prior-oracle-gate", "agsa-selective-oracle-gate", "agsa-action-gate-oracle-gate", "rlif-extend", "rlif-our-sac", "rlif-no-prior", "dagger", "failure-prediction"):
        assert other.condition(name).resolved().cfg == hopper.condition(name).resolved().cfg, name
    b = other.condition("bcva").resolved().cfg.baselines
    assert (b.bcva_goal, b.bcva_gamma, b.bcva_threshold) == bcva
    assert b == paper_text.condition("bcva").resolved().cfg.baselines
    assert other.condition("ensemble-dagger").resolved().cfg.baselines.ensemble_threshold == ensemble_threshold
    assert paper_text.condition("ensemble-dagger").resolved().cfg.baselines.ensemble_threshold == ensemble_threshold


# -- the judge, on the shipped Hopper experts ----------------------------------------------------------------
pytest.importorskip("mujoco")
HOPPER = EnvConfig(kind="mujoco", gym_id="Hopper-v5", train_maps=MapBlock(0, 1000), test_maps=MapBlock(5000, 3))


@pytest.fixture(scope="module")
def states() -> list[np.ndarray]:
    p = make_participant("hopper-high", seed=0)
    env = MujocoEnv(HOPPER, seed=0)
    obs, out = env.reset(7), []
    for t in range(400):
        if t % 4 == 0:
            out.append(obs)
        res = env.step(p.expert.action(obs))
        obs = res.obs
        if res.done:
            obs = env.reset(8 + t)
    env.close()
    return out


def ctx(obs: np.ndarray, action: np.ndarray, step: int) -> DriveContext:
    return DriveContext(env=None, obs=obs, agent_action=np.asarray(action, np.float32), env_step=step)  # type: ignore[arg-type]


def test_rlif_reference_compares_with_a_sampled_action_of_the_fixed_judge(states):
    p = make_participant("hopper-medium-rlif", seed=0)
    j = p.judgement
    assert isinstance(j, RLIFReferenceJudgement) and j.judge_expert is not p.expert  # the high expert judges
    s, a_l = states[3], np.zeros(3, np.float32)
    state = j.rng.bit_generator.state
    verdict = j.judge(ctx(s, a_l, 5))
    # Recompute by hand from the same stream: a_ref ~ pi_J(s), then Q_J(s, a_l) < 0.99 Q_J(s, a_ref).
    rng = np.random.default_rng()
    rng.bit_generator.state = state
    a_ref = j.judge_expert.sample_action(s, rng)
    q_ref, q_l = j.judge_expert.q_value(s, a_ref[None])[0], j.judge_expert.q_value(s, a_l[None])[0]
    assert verdict.needed == bool(q_l < 0.99 * q_ref)
    # The same step asked again (I(s_t) and its logged truth) gets the same draw, not a new one.
    after = j.rng.bit_generator.state
    assert j.judge(ctx(s, a_l, 5)) is verdict and j.rng.bit_generator.state == after


def test_rlif_reference_separates_bad_actions_from_the_judges_own(states):
    p = make_participant("hopper-medium-rlif", seed=1)
    rng = np.random.default_rng(0)
    bad = np.mean([p.judgement.judge(ctx(s, rng.uniform(-1, 1, 3), i)).needed for i, s in enumerate(states)])
    own = np.mean([p.judgement.judge(ctx(s, p.judgement.judge_expert.action(s), i)).needed
                   for i, s in enumerate(states)])
    assert bad > 0.25 and own < 0.1 and bad > own + 0.2  # the issue measured 27-35 % against 0-10 %


def test_the_coin_intervenes_with_probability_095_where_needed_and_005_elsewhere(states):
    p = make_participant("hopper-medium-rlif", seed=2)
    j = p.judgement
    coin = np.random.default_rng(1)
    needed, taken = [], []
    for i in range(4000):
        s = states[i % len(states)]
        a = np.full(3, -1.0 if i % 2 else 0.0, np.float32)
        c = ctx(s, a, i)
        needed.append(j.judge(c).needed)
        taken.append(j.takeover(c, coin))
    needed, taken = np.array(needed), np.array(taken)
    assert needed.sum() > 500 and (~needed).sum() > 500
    assert taken[needed].mean() == pytest.approx(0.95, abs=0.02)
    assert taken[~needed].mean() == pytest.approx(0.05, abs=0.02)


def test_a_sampling_participant_acts_by_samples_of_its_expert(states):
    p = make_participant("hopper-medium-rlif", seed=0)
    mean = p.expert.action(states[0])
    acts = np.stack([p.act(ctx(states[0], mean, 100 + i)) for i in range(50)])
    assert acts.std(axis=0).max() > 0.01 and np.abs(acts.mean(axis=0) - mean).max() < 0.5


def test_prior_data_fills_d_l_with_the_judges_episodes_at_reward_0():
    from agsa.buffers import Buffers

    p = make_participant("hopper-medium-rlif", seed=0)
    env = MujocoEnv(HOPPER, seed=0)
    buffers = Buffers(11, 3, 4, 100_000, 10, 10)
    info = fill_prior_data(env, p, buffers.d_l, 2)
    env.close()
    d = buffers.d_l.all()
    assert info["episodes"] == 2 and info["transitions"] == len(d.rewards) > 100
    assert not d.rewards.any() and d.dones.sum() <= 2
    assert info["mean_return"] > 2000  # the high expert's mean action


def test_prior_data_needs_a_participant_with_a_reference_expert():
    from agsa.buffers import Buffers
    from tests.agsa.toy import ChainParticipant

    env = ChainEnv()
    with pytest.raises(ConfigError, match="no reference expert"):
        fill_prior_data(env, ChainParticipant(env), Buffers(env.obs_dim, env.act_dim, 4, 100, 10, 10).d_l, 1)


class WantsControlAt(ChainParticipant):
    """Takes over only at the given cells (the chain's danger cells stay where the learner falls)."""

    def __init__(self, env: ChainEnv, cells: set[int]) -> None:
        super().__init__(env)
        self.cells = cells

    def wants_takeover(self, ctx: DriveContext) -> bool:
        return ChainEnv.cell(ctx.obs) in self.cells


def test_rlif_bootstraps_through_a_takeover_but_a_penalised_fall_stays_terminal():
    # The participant takes over at cell 2 for exactly 4 steps (2..5); the learner acts at 6, 7 and falls at 8.
    env = ChainEnv(length=12, danger=(2, 8), seed=0)
    cfg = with_overrides(small_config(), {"intervention": {"mode": "fixed"},
                                          "options": {"fall_handling": "failure-as-takeover"},
                                          "baselines": {"rlif_train_on_human": False},
                                          "learner": {"learning_starts": 1}})
    trainer, loop, _ = build(env, cfg, condition="rlif", policy=FixedPolicy(-0.5),
                             participant=WantsControlAt(env, {2}))
    while loop.stats.episodes_done < 1:
        loop.advance()
    d_l = trainer.buffers.d_l.all()
    assert [ChainEnv.cell(o) for o in d_l.obs] == [0, 1, 6, 7, 8]
    assert d_l.rewards.tolist() == [0, -1, 0, 0, -1]
    # The -1 before the takeover is bootstrapped (RLIF); the fall, also -1, ends the trajectory.
    assert d_l.dones.tolist() == [0, 0, 0, 0, 1]
    batch = trainer.learner.sample(trainer.buffers, np.random.default_rng(0))
    rewards, dones = batch[2].numpy(), batch[4].numpy()
    assert set(dones[rewards == -1].tolist()) == {0.0, 1.0}  # both kinds of -1 are sampled, each as stored
    assert dones[rewards == 0].max() == 0.0


def test_decision_truth_logs_each_allowed_decision_beside_the_ground_truth():
    from agsa.diagnostics import RunDiagnostics
    from agsa.events import DecisionJudged

    env = ChainEnv(length=14, danger=tuple(range(4, 11)), seed=0)  # needed at cells 4..10
    cfg = with_overrides(small_config(), {"options": {"log_decision_truth": True}})
    _, loop, _ = build(env, cfg, policy=FixedPolicy(0.5), gate=ScriptedGate({2, 9}))
    events: list = []
    while loop.stats.episodes_done < 1:
        events += loop.advance()
    judged = [(e.env_step, e.took_over, e.needed) for e in events if isinstance(e, DecisionJudged)]
    # Takeovers at 2 (not needed; cells 2..5) and 9 (needed; 9..12); 6 and 13 are the steps after one (no
    # decision allowed), 3..5 and 10..12 the participant's.
    assert judged == [(0, False, False), (1, False, False), (2, True, False), (7, False, True), (8, False, True),
                      (9, True, True)]
    diag = RunDiagnostics()
    for e in events:
        diag.on_event(e)
    row = diag.row(loop.stats)
    assert row["window_decision_recall"] == round(1 / 3, 5) and row["window_decision_precision"] == 0.5
    # Off (the default): no such events, the figures empty.
    _, loop, _ = build(env, small_config(), policy=FixedPolicy(0.5), gate=ScriptedGate({2, 9}))
    events = []
    while loop.stats.episodes_done < 1:
        events += loop.advance()
    assert not any(isinstance(e, DecisionJudged) for e in events)
    diag = RunDiagnostics()
    for e in events:
        diag.on_event(e)
    assert diag.row(loop.stats)["window_decision_recall"] == ""
