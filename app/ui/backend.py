"""The app's link to the study core: ``StudySession`` for the sequence, ``Recorder`` for events.

A thin adapter, no logic of its own: the session state machine (app/core/session.py)
decides what comes next and records every transition; the recorder writes the loop's
events; each block is built and scheduled exactly as the headless session does
(app/core/study_block.py ``open_block``, agsa/block.py ``BlockRunner``). The screens talk to
this one object.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

from agsa.conditions import get_condition
from app.core.protocol import Protocol
from app.core.questionnaires import Instrument, make_answer
from app.core.session import BlockPlan, SessionState, StudySession
from app.core.study_block import StudyBlock, evaluation_summary, open_block
from app.core.version import app_version

log = logging.getLogger("app.ui.backend")


def block_label(session: StudySession, plan: BlockPlan) -> str:
    if plan.kind == "practice":
        return "Practice"
    n = sum(1 for p in session.plans if p.kind == "condition")
    return f"Block {plan.index} of {n}"


class SessionBackend:
    """One session of one participant, from consent to the closing screen."""

    def __init__(self, store: Any, protocol: Protocol, participant_id: str, operator: str = "",
                 seed: int = 0, session_id: int | None = None, env_factory: Any = None) -> None:
        self.store = store
        self.protocol = protocol
        self.seed = seed
        self.env: Any = None
        self.env_factory = env_factory
        """protocol -> DrivingEnv; the window shares one env across sessions (MetaDrive: one per process)."""
        self.block: StudyBlock | None = None
        self.resumed = session_id is not None
        if session_id is None:
            self.session = StudySession.new(store, protocol, participant_id, app_version(), operator=operator)
        else:
            self.session = StudySession.resume(store, protocol, session_id)
        self.participant_id = self.session.participant_id
        self.session_id = self.session.session_id

    @property
    def state(self) -> SessionState:
        return self.session.state

    def add_note(self, text: str) -> None:
        if text:
            self.store.add_note(text, session_id=self.session_id, participant_id=self.participant_id)

    @property
    def consent_text(self) -> str:
        return self.session.consent_text()

    def record_consent(self, agreed: bool, choices: dict[str, bool] | None = None) -> None:
        self.session.give_consent(agreed, choices)

    def instructions_done(self) -> None:
        if self.session.state == SessionState.INSTRUCTIONS:
            self.session.instructions_done()

    def finish(self) -> None:
        self.store.flush()
        self.session.finish()

    def interrupt(self) -> None:
        """Leave the session resumable (quit mid-session): the running block restarts on resume."""
        if self.block is not None:
            self.block.close()  # a checkpoint being written is registered: resume starts from the newest
            self.block.recorder.detach()
            self.block = None
        self.store.flush()
        if self.session.state not in (SessionState.COMPLETED, SessionState.DECLINED, SessionState.ABORTED):
            self.store.set_session_state(self.session_id, self.session.state.value, "interrupted")

    # -- blocks -------------------------------------------------------------------------------
    def set_budgets(self, condition_steps: int | None = None, practice_steps: int | None = None) -> None:
        """Launch options (demos, tests): the step budgets of the blocks not run yet (None keeps the
        protocol's); ``practice_steps = 0`` drops the practice block (``StudySession.set_budgets``)."""
        self.session.set_budgets(condition_steps, practice_steps)

    def next_block(self) -> BlockPlan | None:
        return self.session.next_block

    def ensure_env(self) -> Any:
        if self.env is None:
            if self.env_factory is not None:
                self.env = self.env_factory(self.protocol)
            else:
                from agsa.sim.env import DrivingEnv

                self.env = DrivingEnv(self.protocol.env_config(), split="train", seed=self.seed)
        return self.env

    def human_gated(self, plan: BlockPlan) -> bool:
        return get_condition(self.protocol.condition(plan.condition).method_name).human_gated

    def start_block(self, participant: Any) -> StudyBlock:
        """Start the next block; the caller sets ``block.runner.updates`` (the worker) to train it."""
        plan = self.session.start_block()
        self.block = open_block(self.store, self.protocol, self.session_id, self.participant_id, plan,
                                self.ensure_env(), participant, self.seed, self.checkpoint_dir,
                                int(self.protocol.model.blocks.checkpoint_every), inline=False,
                                on_bad_checkpoint=self._bad_checkpoint)
        return self.block

    def _bad_checkpoint(self, ckpt: dict[str, Any], exc: Exception) -> None:
        """A damaged checkpoint restarts the block from scratch, loudly."""
        log.error("could not load checkpoint %s (%s); the block restarts from scratch", ckpt.get("path"), exc)
        self.add_note(f"checkpoint {ckpt.get('checkpoint_id')} could not be loaded: {exc}")

    # -- checkpoints and the held-out evaluation (as app/core/headless_session.py does) ----------
    @property
    def checkpoint_dir(self) -> Path:
        return Path(self.store.path).parent / "checkpoints"

    @property
    def test_episodes(self) -> int:
        return int(self.protocol.model.blocks.test_episodes)

    def evaluation_seeds(self) -> list[int]:
        """The held-out test maps of the evaluation, in order (agsa.evaluation's convention)."""
        tm = self.ensure_env().cfg.test_maps
        return [tm.start_seed + i % tm.num_scenarios for i in range(self.test_episodes)]

    def record_evaluation(self, stats: list[Any], checkpoint_id: int | None) -> dict[str, Any]:
        from agsa.evaluation import EvalSummary

        summary = evaluation_summary(EvalSummary.of(stats))
        if self.block is not None:
            self.store.add_evaluation(self.block.plan.block_id, summary, checkpoint_id=checkpoint_id)
        return summary

    def end_block(self, env_steps_done: int) -> None:
        if self.block is None:
            return
        self.block.close()
        self.block.recorder.detach()
        self.block = None
        self.session.finish_block(env_steps_done)

    def record_events(self, events: list) -> None:
        if self.block is not None:
            self.block.recorder.record_all(events)

    def pause(self, by: str) -> None:
        if not self.session.paused:
            self.session.pause(by)

    def resume_pause(self) -> None:
        if self.session.paused:
            self.session.resume_pause()

    # -- questionnaires -------------------------------------------------------------------------
    def pending_instrument(self) -> Instrument | None:
        pending = self.session.pending_instruments
        return pending[0] if pending else None

    def submit_questionnaire(self, inst: Instrument, answers: dict[str, int], meta: dict[str, Any]) -> None:
        order = meta.get("order", [it.id for it in inst.items])
        rts = meta.get("rt_s", {})
        rows = [make_answer(inst, iid, answers[iid], order.index(iid), rts.get(iid)) for iid in order]
        self.session.submit_questionnaire(inst.id, rows)

    def close(self) -> None:
        if self.block is not None:
            self.block.close()
        if self.env is not None and self.env_factory is None:  # a shared env is closed by its owner
            self.env.close()
        self.env = None
