"""The value gate: Eq. 1, the SMDP target of the takeover transition, and a toy where the
right switching is computable (takeover needed exactly in the danger cells)."""

from __future__ import annotations

import math

import numpy as np
import torch

from agsa.buffers import gate_buffer
from agsa.config import (
    AblationConfig,
    AGSAConfig,
    GateConfig,
    OptionsConfig,
    RewardModelConfig,
    with_overrides,
)
from agsa.gating import ValueGate, ValueGateLearner, epsilon_at
from agsa.reward_model import RewardModel
from tests.agsa.helpers import ChainEnv, FixedPolicy, build, run_steps, small_config

OBS, ACT, T = 5, 2, 4


def _transition(buf, a_g, i_t, k, done, rng, failure=0.0):
    seg_o = np.zeros((T, OBS), np.float32)
    seg_a = np.zeros((T, ACT), np.float32)
    m = np.zeros(T, np.float32)
    seg_o[:k] = rng.normal(size=(k, OBS))
    seg_a[:k] = rng.uniform(-1, 1, (k, ACT))
    m[:k] = 1
    buf.append(obs=seg_o[0], gate_actions=a_g, eval_feedback=i_t, seg_obs=seg_o, seg_actions=seg_a, seg_mask=m,
               next_obs=rng.normal(size=OBS).astype(np.float32), dones=float(done), steps=float(k),
               failures=float(failure))


def test_td_target_discounts_the_takeover_as_an_option():
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    cfg = AGSAConfig(gating=GateConfig(hidden=(8,)), reward_model=RewardModelConfig(hidden=(8,)))
    learner = ValueGateLearner(OBS, cfg)
    with torch.no_grad():  # make the target net differ from the online net
        for p in learner.q_target.parameters():
            p.add_(0.3)
    rm = RewardModel(OBS, ACT, cfg.reward_model)
    buf = gate_buffer(OBS, ACT, T, 8)
    _transition(buf, 1, 1.0, T, False, rng)  # takeover, needed
    _transition(buf, 0, 0.0, 1, False, rng)  # agent step
    _transition(buf, 1, 0.0, 2, True, rng)  # takeover cut short by the end of the episode
    b = buf.all()
    y = learner.td_target(b, rm)
    lam, gamma = cfg.algorithm.pref_reward_ratio, cfg.gating.gamma
    with torch.no_grad():
        r_psi = rm.net(torch.as_tensor(b.seg_obs), torch.as_tensor(b.seg_actions)).squeeze(-1) * torch.as_tensor(b.seg_mask)
        q_next_t = learner.q_target(torch.as_tensor(b.next_obs))
        a_star = learner.q(torch.as_tensor(b.next_obs)).argmax(1)
    # takeover: I + lambda sum_{n<T} r_psi + gamma^T Q_targ(s_{t+T}, 0)  (no takeover right after one)
    assert math.isclose(y[0], 1.0 + lam * r_psi[0].sum() + gamma**T * q_next_t[0, 0], rel_tol=1e-5)
    # agent step: lambda r_psi(s_t, a_t) + gamma Q_targ(s', argmax_a Q(s', a))  (double DQN)
    assert math.isclose(y[1], lam * r_psi[1, 0] + gamma * q_next_t[1, a_star[1]], rel_tol=1e-5)
    # terminated inside the takeover: no bootstrap
    assert math.isclose(y[2], lam * r_psi[2, :2].sum(), rel_tol=1e-5, abs_tol=1e-7)
    # A myopic gate (gamma_g = 0, condition agsa-myopic-gate): every target is the transition's own r_g.
    myopic = ValueGateLearner(OBS, with_overrides(cfg, {"gating": {"gamma": 0.0}}))
    myopic.q.load_state_dict(learner.q.state_dict())
    myopic.q_target.load_state_dict(learner.q_target.state_dict())
    assert torch.allclose(torch.as_tensor(myopic.td_target(b, rm)), torch.as_tensor(myopic.gate_rewards(b, rm)), atol=1e-7)
    assert not math.isclose(y[0], float(myopic.td_target(b, rm)[0]), rel_tol=1e-3)

    ablated = ValueGateLearner(OBS, with_overrides(cfg, {"ablations": {"use_pref_feedback": False}, "options": {"eval_centred": True}}))
    r = ablated.gate_rewards(b, rm)
    assert r.tolist() == [1.0, 0.0, -1.0]  # centred I, no lambda term; agent steps carry no I


def test_decision_is_eq1_and_tendency_a_sigmoid():
    gate = ValueGate(OBS, GateConfig(hidden=(8,)), OptionsConfig(), np.random.default_rng(0))
    for seed in range(20):
        obs = np.random.default_rng(seed).normal(size=OBS).astype(np.float32)
        d = gate.decide(obs, np.zeros(ACT), env_step=0)
        assert d.intervene == (d.q1 > d.q0)
        assert math.isclose(d.tendency, 1 / (1 + math.exp(d.q0 - d.q1)))
    assert epsilon_at(OptionsConfig(), 10) == 0.0  # the paper's gate does not explore
    g = OptionsConfig(epsilon_start=0.5, epsilon_end=0.1, epsilon_decay_steps=100)
    assert epsilon_at(g, 0) == 0.5 and math.isclose(epsilon_at(g, 50), 0.3) and math.isclose(epsilon_at(g, 500), 0.1)
    biased = ValueGate(OBS, GateConfig(hidden=(8,)), OptionsConfig(q_init_bias=-3.0), np.random.default_rng(0))
    assert not biased.decide(np.zeros(OBS, np.float32), np.zeros(ACT), 0).intervene


def _train_gate_on_chain(eval_centred: bool, steps: int = 1000):
    """The scripted learner fails in cells 5-7; the participant never fails; I = 1 exactly there.

    The paper's gate has no exploration; here it starts with epsilon-greedy (an option) so that
    it sees both outcomes at all -- without it a gate initialised reluctant never asks anyone.
    """
    env = ChainEnv(length=12, danger=(5, 6, 7), seed=0)
    cfg = small_config(gating={"lr": 1e-3, "tau": 0.02},
                       options={"eval_centred": eval_centred, "epsilon_start": 0.3, "epsilon_end": 0.0,
                                "epsilon_decay_steps": steps * 2 // 3},
                       learner={"learning_starts": 10**9})
    trainer, loop, participant = build(env, cfg, policy=FixedPolicy(-0.5))
    run_steps(trainer, loop, steps)
    with torch.no_grad():
        q = loop.agents.gate.q(torch.eye(env.length))
    advantage = (q[:, 1] - q[:, 0]).numpy()
    # Greedy rollouts (epsilon has decayed to 0): where does the trained gate ask?
    participant.evaluated.clear()
    events = run_steps(trainer, loop, 120, train=False)
    crashed = sum(e.cost for e in events if type(e).__name__ == "StepRecord")
    return advantage, participant.evaluated, crashed


def test_gate_learns_to_take_over_where_the_learner_fails():
    adv, asked, crashed = _train_gate_on_chain(eval_centred=False)
    assert adv[5] > 0, f"Q_g(s,1) - Q_g(s,0) at the first danger cell: {adv[5]:.2f}"
    assert 5 in asked and crashed == 0  # the gate hands over before every crash


def test_centred_gate_takes_over_there_and_nowhere_else():
    adv, asked, crashed = _train_gate_on_chain(eval_centred=True)
    assert adv[5] > 0
    # Safe cells where the gate is free to choose: 8 and 9 follow the takeover at 5 (previous_intervene
    # forces a_g = 0 there, so Q_g(s, 1) is never trained), and 11 ends the episode.
    safe = [0, 1, 2, 3, 4, 10]
    assert (adv[safe] < 0).all(), f"advantage on safe cells {np.round(adv[safe], 2)}"
    assert set(asked) == {5} and crashed == 0


def test_takeover_budget_option_keeps_only_the_top_advantages():
    gate = ValueGate(OBS, GateConfig(hidden=(8,)), OptionsConfig(takeover_budget=0.2, budget_window=200),
                     np.random.default_rng(0))
    with torch.no_grad():  # every state prefers a takeover under Eq. 1 alone
        gate.q.net[-1].bias[1] += 5.0
    rng = np.random.default_rng(1)
    took = [gate.decide(rng.normal(size=OBS).astype(np.float32), np.zeros(ACT), t).intervene for t in range(400)]
    rate = np.mean(took[100:])
    assert 0.1 < rate < 0.3, f"takeover rate under a 0.2 budget: {rate:.2f}"
    paper = ValueGate(OBS, GateConfig(hidden=(8,)), OptionsConfig(), np.random.default_rng(0))
    paper.q.load_state_dict(gate.q.state_dict())
    assert all(paper.decide(rng.normal(size=OBS).astype(np.float32), np.zeros(ACT), 0).intervene for _ in range(50))


def test_gate_temperature_takes_over_with_the_gates_odds_and_zero_is_eq_1():
    """Option gate_temperature: P(takeover) = sigmoid((Q_g(s,1) - Q_g(s,0)) / tau); tau = 0 is Eq. 1 exactly."""
    rng = np.random.default_rng(1)
    states = [rng.normal(size=OBS).astype(np.float32) for _ in range(4000)]
    for diff, tau in ((0.5, 0.34), (-0.5, 0.34), (-1.0, 1 / math.log(19))):  # the last: RLIF's 5 % for a gate sure it is unneeded
        gate = ValueGate(OBS, GateConfig(hidden=(8,)), OptionsConfig(gate_temperature=tau), np.random.default_rng(0))
        with torch.no_grad():  # a constant advantage: the last layer ignores the state
            gate.q.net[-1].weight.zero_()
            gate.q.net[-1].bias.copy_(torch.tensor([0.0, diff]))
        took = np.array([gate.decide(o, np.zeros(ACT), t).intervene for t, o in enumerate(states)])
        p = 1.0 / (1.0 + math.exp(-diff / tau))
        se = math.sqrt(p * (1 - p) / len(states))
        assert abs(took.mean() - p) < 4 * se, (diff, tau, took.mean(), p)
        # The same gate at tau = 0 decides by the sign alone, every time.
        paper = ValueGate(OBS, GateConfig(hidden=(8,)), OptionsConfig(), np.random.default_rng(0))
        paper.q.load_state_dict(gate.q.state_dict())
        assert {paper.decide(o, np.zeros(ACT), 0).intervene for o in states[:200]} == {diff > 0}


def test_unneeded_cost_and_missed_takeover_penalty_enter_r_g():
    """Options: an unneeded takeover costs -c; a learner failure on a step the gate left to it costs -p."""
    rng = np.random.default_rng(0)
    base = AGSAConfig(gating=GateConfig(hidden=(8,)), reward_model=RewardModelConfig(hidden=(8,)),
                      ablations=AblationConfig(use_pref_feedback=False))
    rm = RewardModel(OBS, ACT, base.reward_model)
    buf = gate_buffer(OBS, ACT, T, 8)
    _transition(buf, 1, 1.0, T, False, rng)  # needed takeover
    _transition(buf, 1, 0.0, T, False, rng)  # unneeded takeover
    _transition(buf, 0, 0.0, 1, False, rng, failure=1.0)  # the learner crashed on its own step
    _transition(buf, 0, 0.0, 1, False, rng)  # a quiet agent step
    b = buf.all()
    paper = ValueGateLearner(OBS, base).gate_rewards(b, rm)
    assert paper.tolist() == [1.0, 0.0, 0.0, 0.0]
    opt = with_overrides(base, {"options": {"unneeded_cost": 0.5, "missed_takeover_penalty": 2.0}})
    assert ValueGateLearner(OBS, opt).gate_rewards(b, rm).tolist() == [1.0, -0.5, -2.0, 0.0]
    centred = with_overrides(base, {"options": {"eval_centred": True, "unneeded_cost": 0.5}})
    assert ValueGateLearner(OBS, centred).gate_rewards(b, rm).tolist() == [1.0, -1.0, 0.0, 0.0]


def test_the_loop_marks_a_crash_under_agent_control_as_a_gate_failure():
    """D_g's 'failures' is 1 exactly on the agent step that crashed (the toy chain's danger cell)."""
    env = ChainEnv(length=8, danger=(3,), seed=2)
    trainer, loop, _ = build(env, small_config(), policy=FixedPolicy(-0.5))
    while loop.stats.episodes_done < 1:
        loop.advance()
    d_g = trainer.buffers.d_g.all()
    assert d_g.failures.tolist() == [0.0, 0.0, 0.0, 1.0]
    assert loop.stats.agent_failures == 1
