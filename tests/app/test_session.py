"""The session state machine on the real store: flow, pause, decline, resume after an interruption."""

from __future__ import annotations

from pathlib import Path

import pytest

from agsa.errors import UserError
from app.core.session import SessionState, StudySession
from app.core.storage import StudyStore
from tests.app.study_helpers import answers_for, complete_session, run_block, step_row


def test_full_session_flow_records_everything(study_store: StudyStore, pilot) -> None:
    s = StudySession.new(study_store, pilot, "P004", "0.1.0", participant_number=2)
    seen: list[tuple[str, str]] = []
    s.sig_state_changed.connect(lambda old, new: seen.append((old, new)))
    assert s.order == pilot.order_for(2) == ["pvp", "agsa"]
    assert [p.kind for p in s.plans] == ["practice", "condition", "condition"]
    complete_session(s, n_steps=10)
    assert s.state == SessionState.COMPLETED
    row = study_store.session(s.session_id)
    assert row["status"] == "completed" and row["state"] == "completed" and row["ended_utc"]
    assert row["protocol_sha256"] == pilot.sha256 and row["protocol_text"] == pilot.text
    blocks = study_store.blocks(s.session_id)
    assert [(b["block_index"], b["kind"], b["condition"], b["status"]) for b in blocks] == [
        (0, "practice", "pvp", "completed"), (1, "condition", "pvp", "completed"),
        (2, "condition", "agsa", "completed")]
    answers = study_store.answers(s.session_id)
    per_block = {(a["block_id"], a["instrument_id"]) for a in answers}
    assert per_block == {(blocks[1]["block_id"], "agsa3item"), (blocks[2]["block_id"], "agsa3item"),
                         (None, "pilotfeedback")}
    consent = study_store.consents(s.session_id)[0]
    assert consent["agreed"] == 1 and consent["text_version"] == "1" and len(consent["text_sha256"]) == 64
    assert ("consent", "instructions") in seen and seen[-1] == ("closing", "completed")


def test_questionnaire_requires_every_item_and_the_right_instrument(study_store: StudyStore, pilot) -> None:
    s = StudySession.new(study_store, pilot, "P001", "0.1.0")
    s.give_consent(True, {})
    s.instructions_done()
    run_block(s, 5)  # practice: no questionnaire
    assert s.state == SessionState.READY
    run_block(s, 5)
    assert s.state == SessionState.QUESTIONNAIRE
    inst = s.pending_instruments[0]
    with pytest.raises(UserError, match="missing: devotion"):
        s.submit_questionnaire(inst.id, answers_for(inst)[:2])
    with pytest.raises(UserError, match="expected answers to 'agsa3item'"):
        s.submit_questionnaire("nasatlx", answers_for(inst))
    with pytest.raises(UserError, match="cannot do that in state 'questionnaire'"):
        s.start_block()
    assert study_store.answers(s.session_id) == []


def test_decline_ends_the_session(study_store: StudyStore, pilot) -> None:
    s = StudySession.new(study_store, pilot, "P001", "0.1.0")
    s.give_consent(False, {})
    assert s.state == SessionState.DECLINED
    assert study_store.session(s.session_id)["status"] == "aborted"
    assert study_store.consents(s.session_id)[0]["agreed"] == 0
    assert study_store.interrupted_sessions() == []


def test_pause_and_resume_pause_are_recorded(study_store: StudyStore, pilot) -> None:
    s = StudySession.new(study_store, pilot, "P001", "0.1.0")
    s.give_consent(True, {})
    s.instructions_done()
    plan = s.start_block()
    s.pause("participant asked")
    assert s.state == SessionState.PAUSED and study_store.session(s.session_id)["status"] == "paused"
    with pytest.raises(UserError):
        s.finish_block(3)
    s.resume_pause()
    assert s.state == SessionState.RUNNING
    (p,) = study_store.pauses(s.session_id)
    assert p["block_id"] == plan.block_id and p["reason"] == "participant asked"
    assert p["ended_mono"] >= p["started_mono"]


def _interrupt(tmp_path: Path, pilot, steps: int, ckpt_at: int | None) -> tuple[int, int]:
    """Run a session into its first condition block and leave without closing anything (as a crash would)."""
    store = StudyStore(tmp_path / "s.sqlite")
    s = StudySession.new(store, pilot, "P001", "0.1.0")
    s.give_consent(True, {})
    s.instructions_done()
    run_block(s, 5)
    plan = s.start_block()
    for i in range(steps):
        store.add_step(plan.block_id, step_row(i))
    if ckpt_at is not None:
        store.add_checkpoint(plan.block_id, ckpt_at, tmp_path / "c.pt", [s.session_id])
    store.flush()
    store._conn.close()  # no end_session, no end_block: the process "died"
    store._closed = True
    return s.session_id, plan.block_id


def test_resume_restarts_interrupted_block_from_last_checkpoint(tmp_path: Path, pilot) -> None:
    sid, bid = _interrupt(tmp_path, pilot, steps=40, ckpt_at=30)
    store = StudyStore(tmp_path / "s.sqlite")
    try:
        (row,) = store.interrupted_sessions()
        assert row["session_id"] == sid
        s = StudySession.resume(store, pilot, sid)
        assert s.state == SessionState.READY and store.interrupted_sessions() == []
        assert store.block(bid)["status"] == "interrupted"
        plan = s.start_block()
        assert (plan.index, plan.attempt, plan.resume_from_block, plan.start_env_step) == (1, 2, bid, 30)
        b = store.block(plan.block_id)
        assert b["resumed_from_block"] == bid and b["start_env_step"] == 30 and b["attempt"] == 2
        assert b["resumed_from_checkpoint"] == plan.checkpoint["checkpoint_id"]
        events = [n["text"] for n in store.notes(session_id=sid) if n["kind"] == "event"]
        assert any("restarts as attempt 2 from checkpoint" in t and "env step 30" in t for t in events)
        # The interrupted attempt's steps stay, as recorded.
        assert len(store.steps(bid)) == 40
        for i in range(30, 35):
            store.add_step(plan.block_id, step_row(i))
        s.finish_block(35)
        assert s.state == SessionState.QUESTIONNAIRE
        complete_session(s, n_steps=5)
        assert store.session(sid)["status"] == "completed"
    finally:
        store.close()


def test_resume_without_checkpoint_restarts_from_scratch_and_wrong_protocol_refused(tmp_path: Path, pilot,
                                                                                   paper) -> None:
    sid, bid = _interrupt(tmp_path, pilot, steps=10, ckpt_at=None)
    store = StudyStore(tmp_path / "s.sqlite")
    try:
        with pytest.raises(UserError, match="same protocol file"):
            StudySession.resume(store, paper, sid)
        s = StudySession.resume(store, pilot, sid)
        plan = s.start_block()
        assert plan.checkpoint is None and plan.start_env_step == 0 and plan.attempt == 2
        assert any("scratch" in n["text"] for n in store.notes(session_id=sid))
    finally:
        store.close()


def test_resume_returns_to_unanswered_questionnaire(tmp_path: Path, pilot) -> None:
    store = StudyStore(tmp_path / "s.sqlite")
    s = StudySession.new(store, pilot, "P001", "0.1.0")
    s.give_consent(True, {})
    s.instructions_done()
    run_block(s, 5)
    bid = run_block(s, 5)
    assert s.state == SessionState.QUESTIONNAIRE
    store._conn.close()
    store._closed = True
    store = StudyStore(tmp_path / "s.sqlite")
    try:
        s2 = StudySession.resume(store, pilot, s.session_id)
        assert s2.state == SessionState.QUESTIONNAIRE and s2.pending_instruments[0].id == "agsa3item"
        s2.submit_questionnaire("agsa3item", answers_for(s2.pending_instruments[0]))
        assert {a["block_id"] for a in store.answers(s.session_id)} == {bid}
        assert s2.state == SessionState.READY and s2.next_block.index == 2
    finally:
        store.close()


def test_completed_session_cannot_be_resumed(study_store: StudyStore, pilot) -> None:
    s = StudySession.new(study_store, pilot, "P001", "0.1.0")
    complete_session(s, 5)
    with pytest.raises(UserError, match="only interrupted sessions"):
        StudySession.resume(study_store, pilot, s.session_id)


def test_session_left_in_this_process_is_listed_for_resume(study_store: StudyStore, pilot) -> None:
    s = StudySession.new(study_store, pilot, "P001", "0.1.0")
    s.give_consent(True, {})
    s.instructions_done()
    s.start_block()
    assert study_store.interrupted_sessions() == []  # running here, not interrupted
    study_store.set_session_state(s.session_id, s.state.value, "interrupted")  # the app quit the session
    (row,) = study_store.interrupted_sessions()
    s2 = StudySession.resume(study_store, pilot, row["session_id"])
    assert s2.state == SessionState.READY and s2.next_block.attempt == 2
    assert study_store.interrupted_sessions() == []
