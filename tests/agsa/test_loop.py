"""Algorithm 1 on a scripted episode: what lands in D_l, D_g, D_p, D_h (lines 5, 7, 10) and when."""

from __future__ import annotations

import numpy as np
import pytest

from agsa.conditions import Condition
from agsa.loop import (
    EpisodeEnded,
    EpisodeStarted,
    LoopState,
    SegmentFinished,
    StepRecord,
    TakeoverRequested,
)
from tests.agsa.helpers import ChainEnv, FixedPolicy, ScriptedGate, build, small_config

T = 4


def cells(obs: np.ndarray) -> list[int]:
    return [int(np.argmax(o)) for o in obs.reshape(len(obs), -1)]


@pytest.fixture
def scripted():
    """Chain of 10 cells (episode ends on reaching cell 9); takeovers requested at steps 2, 6 and 7.

    Step 6 is the step right after the first takeover ends, so previous_intervene refuses it;
    the takeover at 7 is cut short at 2 steps by the end of the episode.
    """
    env = ChainEnv(length=10, danger=(7,), seed=1)
    cfg = small_config()
    gate = ScriptedGate({2, 6, 7})
    trainer, loop, participant = build(env, cfg, policy=FixedPolicy(0.5), gate=gate)
    events = []
    while loop.stats.episodes_done < 1 or loop.state is not LoopState.AGENT:
        if loop.state in (LoopState.AGENT, LoopState.HUMAN):
            events += loop.step()
        else:
            events += loop.answer_from_participant()
    return trainer, loop, participant, gate, events


def test_learner_buffer_marks_exactly_the_transitions_before_takeovers(scripted):
    trainer, loop, *_ = scripted
    d_l = trainer.buffers.d_l.all()
    # Agent transitions: (0->1, r 0), (1->2, r -1 : takeover at 2), (6->7, r -1 : takeover at 7).
    assert cells(d_l.obs) == [0, 1, 6]
    assert cells(d_l.next_obs) == [1, 2, 7]
    assert d_l.rewards.tolist() == [0.0, -1.0, -1.0]
    # The learner's trajectory ends at the transition before a takeover (§3.3).
    assert d_l.dones.tolist() == [0.0, 1.0, 1.0]
    # Human-driven steps (2..5, 7..8) never enter D_l.
    assert not set(cells(d_l.obs)) & {2, 3, 4, 5, 7, 8}
    np.testing.assert_allclose(d_l.actions, 0.5)


def test_gate_buffer_holds_lines_7_and_10(scripted):
    trainer, loop, *_ = scripted
    d_g = trainer.buffers.d_g.all()
    assert d_g.gate_actions.tolist() == [0, 0, 1, 0, 1]
    assert cells(d_g.obs) == [0, 1, 2, 6, 7]
    # a_g = 0: one step to s_{t+1}; a_g = 1: to s_{t+k} where control returns (k = T, or 2 at episode end).
    assert cells(d_g.next_obs) == [1, 2, 6, 7, 9]
    assert d_g.steps.tolist() == [1, 1, T, 1, 2]
    assert d_g.dones.tolist() == [0, 0, 0, 0, 1]
    # I(s_t): cell 2 is safe (0), cell 7 is dangerous (1); agent transitions carry no I.
    assert d_g.eval_feedback.tolist() == [0, 0, 0, 0, 1]
    # The r_psi inputs: (s_t, a_t) for agent steps, the participant's segment for takeovers.
    assert d_g.seg_mask.sum(axis=1).tolist() == [1, 1, T, 1, 2]
    takeover = d_g.seg_actions[2]
    np.testing.assert_allclose(takeover[:, 0], 1.0)  # the participant steers +1
    np.testing.assert_allclose(d_g.seg_actions[0, 0], 0.5)  # the learner's action
    assert cells(d_g.seg_obs[2]) == [2, 3, 4, 5]


def test_preference_and_human_buffers(scripted):
    trainer, *_ = scripted
    d_p = trainer.buffers.d_p.all()
    assert len(d_p.prefs) == 1  # the first segment has no predecessor
    assert d_p.prefs[0] == 0.0  # 2 steps of reward are worse than 4
    assert d_p.seg_mask[0].tolist() == [1, 1, 0, 0]
    assert d_p.prev_mask[0].tolist() == [1, 1, 1, 1]
    assert cells(d_p.prev_obs[0]) == [2, 3, 4, 5]
    d_h = trainer.buffers.d_h.all()
    assert cells(d_h.obs) == [2, 3, 4, 5, 7, 8]
    assert d_h.starts.tolist() == [1, 0, 0, 0, 1, 0]
    np.testing.assert_allclose(d_h.agent_actions, 0.5)


def test_events_previous_intervene_and_reset(scripted):
    trainer, loop, participant, gate, events = scripted
    takeovers = [e for e in events if isinstance(e, TakeoverRequested)]
    assert [e.env_step for e in takeovers] == [2, 7]  # 6 refused: right after a takeover
    segs = [e for e in events if isinstance(e, SegmentFinished)]
    assert [(s.start_step, s.length, s.evaluation, s.preference) for s in segs] == [(2, 4, 0, None), (7, 2, 1, 0.0)]
    ends = [e for e in events if isinstance(e, EpisodeEnded)]
    assert len(ends) == 1 and ends[0].ended_in_takeover and ends[0].length == 9 and ends[0].human_steps == 6
    steps = [e for e in events if isinstance(e, StepRecord)]
    assert [s.controller for s in steps] == ["agent"] * 2 + ["human"] * 4 + ["agent"] + ["human"] * 2
    # The simulated participant judged I(s_t) at the requesting state itself.
    assert participant.evaluated == [2, 7]
    # The episode ended during the takeover: the env is reset on the next step.
    assert loop.needs_reset and loop.at_episode_boundary
    more = loop.step()
    assert isinstance(more[0], EpisodeStarted) and more[0].episode == 1
    assert loop.stats.human_steps == 6 and loop.stats.takeovers == 2


def test_prompts_are_a_state_machine():
    env = ChainEnv(length=10, danger=(), seed=0)
    trainer, loop, _ = build(env, small_config(), policy=FixedPolicy(0.5), gate=ScriptedGate({1}))
    loop.step()
    ev = loop.step()
    assert isinstance(ev[-1], TakeoverRequested) and loop.state is LoopState.ALERT
    with pytest.raises(RuntimeError):
        loop.step()
    loop.acknowledge_takeover()
    for _ in range(T):
        assert loop.state is LoopState.HUMAN
        loop.step()
    assert loop.state is LoopState.ASK_EVALUATION
    with pytest.raises(ValueError):
        loop.answer_evaluation(2)
    ev = loop.answer_evaluation(1, rt_s=0.8)
    # First segment: no preference to ask; the gating transition is written now.
    assert loop.state is LoopState.AGENT and ev[0].evaluation == 1 and ev[0].evaluation_rt_s == 0.8
    assert trainer.buffers.d_g.all().eval_feedback.tolist() == [0, 1]


def test_ablations_skip_the_prompts_they_do_not_use():
    env = ChainEnv(length=10, danger=(), seed=0)
    for cond, asks in (("agsa-no-eval", (False, True)), ("agsa-no-pref", (True, False))):
        _, loop, _ = build(env, small_config(), condition=cond, policy=FixedPolicy(0.5), gate=ScriptedGate(set()))
        assert (loop.ask_eval, loop.ask_pref) == asks


def test_human_gated_path_keeps_control_while_the_participant_wants_it():
    env = ChainEnv(length=12, danger=(4, 5, 6, 7, 8), seed=0)
    cond = Condition("test-human-gated", "participant decides", human_gated=True, make_gate=None,
                     make_gate_learner=lambda *a: None)
    trainer, loop, participant = build(env, small_config(), condition=cond, policy=FixedPolicy(0.5))
    events = []
    while loop.stats.episodes_done < 1:
        events += loop.advance()
        assert loop.state in (LoopState.AGENT, LoopState.HUMAN)  # no alert, no prompts
    steps = [e for e in events if isinstance(e, StepRecord)]
    ctrl = "".join("h" if s.controller == "human" else "a" for s in steps)
    # Takes over at cell 4 and keeps control through cell 8 (5 > T steps).
    assert ctrl == "aaaa" + "h" * 5 + "aa"
    assert [e.length for e in events if isinstance(e, SegmentFinished)] == [5]
    assert cells(trainer.buffers.d_l.all().obs) == [0, 1, 2, 3, 9, 10]
    assert trainer.buffers.d_l.all().rewards.tolist() == [0, 0, 0, -1, 0, 0]
