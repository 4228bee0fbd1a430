"""The slowed alert (``InteractionLoop.alert_step``): recorded, never trained on (agsa/loop.py)."""

from __future__ import annotations

import numpy as np

from agsa.loop import EpisodeEnded, LoopState, SegmentFinished, StepRecord, TakeoverWithdrawn
from tests.agsa.helpers import ScriptedGate, build, small_config
from tests.agsa.toy import ChainEnv, FixedPolicy


def _to_alert(loop) -> None:
    while loop.state is not LoopState.ALERT:
        loop.step()


def _sizes(buffers) -> tuple[int, ...]:
    return tuple(len(b) for b in (buffers.d_l, buffers.d_g, buffers.d_h, buffers.d_p))


def test_alert_steps_are_recorded_but_enter_no_buffer():
    env = ChainEnv(length=20, danger=(), seed=1)
    trainer, loop, _ = build(env, small_config(), policy=FixedPolicy(0.5), gate=ScriptedGate({2}))
    _to_alert(loop)
    before = _sizes(trainer.buffers)
    recs = [e for _ in range(3) for e in loop.alert_step() if isinstance(e, StepRecord)]
    assert [r.controller for r in recs] == ["alert"] * 3 and [r.env_step for r in recs] == [2, 3, 4]
    assert _sizes(trainer.buffers) == before and loop.state is LoopState.ALERT
    assert (loop.stats.agent_steps, loop.stats.human_steps, loop.stats.env_steps) == (2, 0, 5)
    loop.acknowledge_takeover()
    events = []
    while loop.state is not LoopState.AGENT:
        events += loop.advance() if loop.state is LoopState.HUMAN else loop.answer_from_participant()
    seg = next(e for e in events if isinstance(e, SegmentFinished))
    assert (seg.start_step, seg.end_step, seg.length) == (5, 5 + loop.T, loop.T)  # the participant's steps
    d_g = trainer.buffers.d_g.all()
    assert d_g.gate_actions[-1] == 1 and d_g.steps[-1] == 3 + loop.T  # the option lasted j + k steps
    assert ChainEnv.cell(d_g.obs[-1]) == 2 and ChainEnv.cell(d_g.next_obs[-1]) == 5 + loop.T
    assert len(trainer.buffers.d_h) == before[2] + loop.T


def test_episode_ending_during_the_alert_withdraws_the_takeover():
    env = ChainEnv(length=12, danger=(4,), seed=1)
    trainer, loop, _ = build(env, small_config(), policy=FixedPolicy(-0.5), gate=ScriptedGate({2}))
    _to_alert(loop)
    before = _sizes(trainer.buffers)
    events = loop.alert_step() + loop.alert_step()  # cells 2 -> 3 -> 4
    assert loop.state is LoopState.ALERT
    events += loop.alert_step()  # coasting into the danger cell: the episode ends
    ended = [e for e in events if isinstance(e, EpisodeEnded)]
    assert len(ended) == 1 and ended[0].ended_in_takeover and not ended[0].success
    assert events[-1] == TakeoverWithdrawn(takeover=0, alert_steps=3)  # after EpisodeEnded
    assert loop.state is LoopState.AGENT and loop._takeover is None and loop.needs_reset
    assert _sizes(trainer.buffers) == before  # no segment, no D_g takeover entry
    np.testing.assert_array_equal(trainer.buffers.d_g.all().gate_actions, np.zeros(before[1]))
    assert any(isinstance(e, StepRecord) and e.controller == "agent" for e in loop.step())  # a new episode
