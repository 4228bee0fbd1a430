"""One block, two drivers: the headless block runner and the app's driving controller give the same block.

The same short AGSA block (chain world, seed, scripted participant) runs once through
``BlockRunner.run()`` (the headless session's path: the participant answers through the loop) and
once through the app's ``DrivingController`` offscreen, its ticks and the participant's answers
given by the test, with the updates paced synchronously (``inline``): the worker thread's timing is
the one thing allowed to differ in the app. Buffers, recorded steps, takeovers, checkpoints,
training-log rows and the final weights must all be equal.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from psygnal import Signal

from agsa.loop import LoopState
from app.core.devices.base import InputSample
from app.core.protocol import load_protocol
from app.core.session import StudySession
from app.core.storage import StudyStore
from app.core.study_block import StudyBlock, open_block
from app.ui.driving_controller import BlockSpec, DrivingController
from app.ui.participant import ScreenParticipant
from app.ui.settings import UiSettings
from tests.agsa.toy import ChainEnv
from tests.ui.conftest import TEST_PROTOCOL

SMALL_AGSA = (
    'overrides = { options = { q_init_bias = 0.3 }, gating = { hidden = [32, 32], batch_size = 32, learning_starts = 32 }, '
    'learner = { hidden = [32, 32], batch_size = 32, learning_starts = 32 }, '
    'reward_model = { hidden = [32, 32], batch_size = 16 } }'
)
BLOCK_STEPS = 160
ACTION = (1.0, 0.0)
"""The scripted participant's (steering, throttle): safe everywhere in the chain world."""


class ChainEnv2(ChainEnv):
    """The chain world with the app's (steering, throttle) action and a blank top-down frame."""

    def __init__(self) -> None:
        super().__init__(length=12, danger=(5, 6, 7), seed=0)
        self.act_dim = 2

    def topdown_frame(self, size: tuple[int, int]) -> np.ndarray:
        return np.zeros((size[1], size[0], 3), np.uint8)


class ScriptedParticipant:
    """Headless: drives ACTION, answers I(s_t) = 1 and p_t = 0.5, never takes over on its own."""

    name = "scripted"

    def act(self, ctx: Any) -> np.ndarray:
        return np.asarray(ACTION, dtype=np.float32)

    def evaluate(self, ctx: Any) -> int:
        return 1

    def true_evaluation(self, ctx: Any) -> None:
        return None

    def prefer(self, current: Any, previous: Any) -> float:
        return 0.5

    def wants_takeover(self, ctx: Any) -> bool:
        return False

    def begin_episode(self) -> None:
        return None


class ScriptedDevice:
    """The app's side of the same participant: a device whose every sample is ACTION."""

    sig_button = Signal(str, float)

    def poll(self) -> InputSample:
        return InputSample(0.0, *ACTION)


def _block(tmp: Path, participant: Any) -> tuple[StudyStore, StudyBlock]:
    tmp.mkdir(parents=True)
    proto_file = tmp / "equiv.toml"
    proto_file.write_text(TEST_PROTOCOL.replace("overrides = { options = { q_init_bias = 5.0 } }", SMALL_AGSA))
    protocol = load_protocol(proto_file)
    store = StudyStore(tmp / "study.sqlite")
    session = StudySession.new(store, protocol, "P001", "0.1.0")
    session.set_budgets(BLOCK_STEPS, 0)  # no practice: the first block is the AGSA condition
    session.give_consent(True, {})
    session.instructions_done()
    plan = session.start_block()
    assert plan.condition == "agsa" and plan.kind == "condition"
    block = open_block(store, protocol, session.session_id, "P001", plan, ChainEnv2(), participant, seed=1,
                       checkpoint_dir=tmp / "ckpt", checkpoint_every=40, inline=True)
    return store, block


def _headless(tmp: Path) -> tuple[StudyStore, StudyBlock]:
    store, block = _block(tmp, ScriptedParticipant())
    block.recorder.attach(block.loop)
    block.runner.run()
    block.recorder.detach()
    return store, block


def _app(tmp: Path) -> tuple[StudyStore, StudyBlock]:
    participant = ScreenParticipant()
    store, block = _block(tmp, participant)
    loop = block.loop
    spec = BlockSpec("Block 1", BLOCK_STEPS, control_hz=1.0)  # the timer never fires: the test ticks
    c = DrivingController(loop, loop.env, ScriptedDevice(), participant, spec,
                          UiSettings(handback_countdown_s=0, resume_countdown_s=0), runner=block.runner)
    c.sig_events.connect(block.recorder.record_all)
    c.start()
    while not c.finished:
        state = loop.state
        if state is LoopState.ALERT:
            assert c.acknowledge_takeover()
        elif state is LoopState.ASK_EVALUATION:
            c.answer_evaluation(1, 0.5)
        elif state is LoopState.ASK_PREFERENCE:
            c.answer_preference(0.5, 0.5)
        else:
            c.tick()
    c.stop()
    block.recorder.detach()
    return store, block


def _assert_same(a: Any, b: Any, where: str = "") -> None:
    if isinstance(a, dict):
        assert a.keys() == b.keys(), where
        for k in a:
            _assert_same(a[k], b[k], f"{where}.{k}")
    else:
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b), err_msg=where)


def _rows(store: StudyStore, block: StudyBlock, table: str, drop: tuple[str, ...]) -> list[dict[str, Any]]:
    bid = block.plan.block_id
    rows = store.query(f"SELECT * FROM {table} WHERE block_id = ?", (bid,))  # noqa: S608 - test constant
    return [{k: v for k, v in r.items() if k not in drop and "t_mono" not in k and "_rt_s" not in k} for r in rows]


def test_headless_runner_and_app_controller_give_the_same_block(qapp, tmp_path: Path) -> None:
    s1, headless = _headless(tmp_path / "headless")
    s2, app = _app(tmp_path / "app")
    try:
        for blk in (headless, app):
            assert blk.loop.stats.env_steps == BLOCK_STEPS and blk.loop.state is LoopState.AGENT
        assert headless.loop.stats.takeovers >= 5 and headless.trainer.updates > 64  # trained, and took over
        _assert_same(headless.trainer.buffers.state_dict(), app.trainer.buffers.state_dict(), "buffers")
        assert headless.trainer.updates == app.trainer.updates
        s1.flush()
        s2.flush()
        steps = _rows(s1, headless, "steps", ("step_id",))
        assert len(steps) == BLOCK_STEPS
        assert steps == _rows(s2, app, "steps", ("step_id",))
        takeover_cols = ("takeover_id",)
        assert _rows(s1, headless, "takeovers", takeover_cols) == _rows(s2, app, "takeovers", takeover_cols)
        assert [c["env_step"] for c in s1.checkpoints(headless.plan.block_id)] == \
            [c["env_step"] for c in s2.checkpoints(app.plan.block_id)] != []
        assert _rows(s1, headless, "training_progress", ("progress_id", "id")) == \
            _rows(s2, app, "training_progress", ("progress_id", "id"))
        _assert_same(headless.trainer.publish().policy, app.trainer.publish().policy, "policy")
    finally:
        s1.close()
        s2.close()
