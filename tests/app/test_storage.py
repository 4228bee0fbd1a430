"""The study store on a real sqlite file: round-trips, batching, injection, withdrawal."""

from __future__ import annotations

import sqlite3
import time
from pathlib import Path

import pytest

from agsa.errors import UserError
from app.core.migrations import SCHEMA_VERSION
from app.core.questionnaires import AGSA_3ITEM, NASA_TLX, make_answer
from app.core.session import StudySession
from app.core.storage import StudyStore
from app.core.withdrawal import withdraw
from tests.app.study_helpers import answers_for, complete_session, old_database, step_row


def new_session(store: StudyStore, pilot, pid: str = "P001") -> StudySession:
    return StudySession.new(store, pilot, pid, "0.1.0-test")


def new_block(store: StudyStore, pilot) -> int:
    """P001's first condition block (AGSA, 100 steps): the block_id that steps are recorded under."""
    return store.start_block(new_session(store, pilot).session_id, 1, "condition", "agsa", 100)


def test_schema_version_wal_and_reopen(tmp_path: Path) -> None:
    path = tmp_path / "s.sqlite"
    with StudyStore(path) as store:
        assert store.schema_version == SCHEMA_VERSION
    con = sqlite3.connect(path)
    assert con.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    assert con.execute("PRAGMA user_version").fetchone()[0] == SCHEMA_VERSION
    con.execute(f"PRAGMA user_version = {SCHEMA_VERSION + 1}")
    con.close()
    with pytest.raises(UserError, match="newer than this app"):
        StudyStore(path)


def test_version_1_database_upgrades_in_place(tmp_path: Path, pilot) -> None:
    """A study file written before the latency columns existed keeps its rows and gains the columns."""
    path = tmp_path / "v1.sqlite"
    old_database(path, version=1, controller="human")
    with StudyStore(path) as store:
        assert store.schema_version == SCHEMA_VERSION == 6
        (old,) = store.steps(1)
        assert (old["controller"], old["reward"], old["t_mono"]) == ("human", 0.5, 6.0)
        assert (old["latency_ms"], old["input_age_ms"], old["speedup"]) == (None, None, None)
        store.add_step(1, step_row(1))
        store.flush()
        assert store.steps(1)[1]["latency_ms"] == 21.0 and store.steps(1)[1]["speedup"] == 1.5
        assert store.integrity_check() == "ok"
    with StudyStore(path) as store:  # reopening does not migrate again
        assert store.schema_version == SCHEMA_VERSION and len(store.steps(1)) == 2


def test_not_a_database_is_a_user_error(tmp_path: Path) -> None:
    bad = tmp_path / "x.sqlite"
    bad.write_bytes(b"this is not sqlite" * 100)
    with pytest.raises(UserError, match="cannot open the study database"):
        StudyStore(bad)


def test_steps_round_trip_every_field(study_store: StudyStore, pilot) -> None:
    bid = new_block(study_store, pilot)
    rows = [step_row(i, episode=i // 5, controller="human" if i % 3 == 0 else "agent", cost=float(i % 2))
            for i in range(12)]
    for r in rows:
        study_store.add_step(bid, r, t_mono=1000.0 + r["env_step"])
    got = study_store.steps(bid)
    assert len(got) == 12
    for r, g in zip(rows, got):
        assert g["env_step"] == r["env_step"] and g["episode"] == r["episode"] and g["map_seed"] == r["map_seed"]
        assert g["controller"] == r["controller"] and g["t_mono"] == 1000.0 + r["env_step"]
        assert (g["agent_steer"], g["agent_throttle"]) == pytest.approx(r["agent_action"])
        assert (g["exec_steer"], g["exec_throttle"]) == pytest.approx(r["executed_action"])
        assert g["gate_tendency"] == pytest.approx(r["gate_tendency"])
        assert (g["gate_q0"], g["gate_q1"], g["cost"], g["reward"]) == (0.5, 0.25, r["cost"], 0.75)
        assert g["success"] == 0 and g["done"] == 0 and g["route_completion"] == pytest.approx(r["route_completion"])
        assert (g["latency_ms"], g["input_age_ms"], g["speedup"]) == tuple(
            r.get(k) for k in ("latency_ms", "input_age_ms", "speedup"))
    assert any(g["latency_ms"] is None for g in got) and any(g["latency_ms"] is not None for g in got)


def test_steps_are_committed_within_a_second_without_further_calls(tmp_path: Path, pilot) -> None:
    path = tmp_path / "s.sqlite"
    store = StudyStore(path)
    try:
        bid = new_block(store, pilot)
        for i in range(5):
            store.add_step(bid, step_row(i))
        other = sqlite3.connect(path)  # another reader sees only committed rows
        assert other.execute("SELECT COUNT(*) FROM steps").fetchone()[0] == 0
        deadline = time.monotonic() + 1.0
        while time.monotonic() < deadline and other.execute("SELECT COUNT(*) FROM steps").fetchone()[0] < 5:
            time.sleep(0.05)
        assert other.execute("SELECT COUNT(*) FROM steps").fetchone()[0] == 5
        assert store.max_commit_lag_s < 1.0
        other.close()
    finally:
        store.close()


def test_a_failed_flush_keeps_its_steps_for_the_next(study_store: StudyStore, pilot) -> None:
    """A flush that fails inside SQLite (here a trigger aborting the insert, as a full disk would) loses no step,
    whether the background flusher or the explicit flush below meets the failure first."""
    store = study_store
    bid = new_block(store, pilot)
    with store.lock:
        store.conn.execute("CREATE TEMP TRIGGER full_disk BEFORE INSERT ON steps "
                           "BEGIN SELECT RAISE(ABORT, 'database or disk is full'); END")
    for i in range(5):
        store.add_step(bid, step_row(i))
    with pytest.raises(sqlite3.IntegrityError, match="disk is full"):
        store.flush()
    assert not store.conn.in_transaction
    with store.lock:
        store.conn.execute("DROP TRIGGER full_disk")
    store.add_step(bid, step_row(5))
    store.flush()
    assert [g["env_step"] for g in store.steps(bid)] == [0, 1, 2, 3, 4, 5]


def test_an_interrupt_just_after_commit_is_not_masked(tmp_path: Path) -> None:
    """SIGTERM's handler raises between two bytecodes, so it can land after COMMIT returned; the interrupt must
    reach the caller as itself, not as "cannot rollback - no transaction is active" (CI of stop 37), and the
    committed rows stay."""
    from app.core.storage import transaction

    con = sqlite3.connect(tmp_path / "t.sqlite", isolation_level=None)
    con.execute("CREATE TABLE t (x INTEGER)")
    with pytest.raises(KeyboardInterrupt):
        with transaction(con):
            con.execute("INSERT INTO t VALUES (1)")
            con.execute("COMMIT")  # as if the block had ended and COMMIT had just returned
            raise KeyboardInterrupt
    with pytest.raises(KeyboardInterrupt):
        with transaction(con):
            con.execute("INSERT INTO t VALUES (2)")
            raise KeyboardInterrupt  # mid-transaction: rolled back
    assert con.execute("SELECT x FROM t").fetchall() == [(1,)] and not con.in_transaction
    con.close()


def test_answers_carry_version_anchors_and_order(study_store: StudyStore, pilot) -> None:
    s = new_session(study_store, pilot)
    bid = study_store.start_block(s.session_id, 1, "condition", "agsa", 100)
    ans = [make_answer(NASA_TLX, "performance", 15, 3, rt_s=2.5), make_answer(AGSA_3ITEM, "anxiety", 2, 0)]
    study_store.add_answers(s.session_id, bid, "agsa", ans)
    rows = study_store.answers(s.session_id)
    assert [(r["instrument_id"], r["instrument_version"], r["item_id"], r["value"], r["presented_position"])
            for r in rows] == [("nasatlx", "1", "performance", 15, 3), ("agsa3item", "1", "anxiety", 2, 0)]
    assert rows[0]["anchor_low"].startswith("Perfect") and rows[0]["anchor_high"].startswith("Failure")
    assert rows[0]["response_time_s"] == 2.5 and rows[0]["condition"] == "agsa" and rows[0]["block_id"] == bid
    with pytest.raises(UserError, match="one of 0..100 step 5"):
        make_answer(NASA_TLX, "mental", 7, 0)
    with pytest.raises(UserError):
        make_answer(AGSA_3ITEM, "devotion", 6, 0)


def test_nasa_tlx_shape() -> None:
    assert [it.id for it in NASA_TLX.items] == ["mental", "physical", "temporal", "performance", "effort",
                                                 "frustration"]
    for it in NASA_TLX.items:
        assert len(it.ticks) == 21 and it.ticks[0] == 0 and it.ticks[-1] == 100
    perf = NASA_TLX.item("performance")
    assert "Good" in perf.anchor_low and "Poor" in perf.anchor_high
    assert all(it.anchor_low == "Very Low" for it in NASA_TLX.items if it.id != "performance")
    assert NASA_TLX.summary({it.id: 50 for it in NASA_TLX.items}) == 50.0


def test_injection_attempts_are_stored_verbatim_and_harmless(study_store: StudyStore, pilot) -> None:
    evil_ids = ["P001'; DROP TABLE participants; --", "P001\" OR 1=1 --", "Robert'); DELETE FROM steps;--"]
    for pid in evil_ids:
        with pytest.raises(UserError, match="does not match"):
            study_store.add_participant(pid, 99, "pilot", ["agsa"])
    s = new_session(study_store, pilot)
    notes = ["'); DROP TABLE notes; --", "x' OR '1'='1", "\"; DELETE FROM sessions; --", "ünïcødé \x00 nul"]
    for n in notes:
        study_store.add_note(n, session_id=s.session_id, participant_id="P001", author="op'--")
    assert [r["text"] for r in study_store.notes(session_id=s.session_id)] == notes
    assert study_store.notes(participant_id="P001")[0]["author"] == "op'--"
    # Everything still there, nothing dropped, file intact.
    assert study_store.participant("P001") is not None and len(study_store.sessions()) == 1
    assert study_store.integrity_check() == "ok"
    tables = {r["name"] for r in study_store.query("SELECT name FROM sqlite_master WHERE type = 'table'")}
    assert {"participants", "notes", "steps", "sessions"} <= tables
    # The participant ID in a lookup is a value, not SQL.
    assert study_store.participant("P001' OR '1'='1") is None
    with pytest.raises(UserError, match="unknown participant"):
        withdraw(study_store, "P001' OR '1'='1")
    assert study_store.participant("P001") is not None
    # Even a lab's permissive pattern cannot let an ID become a path or SQL: BIDS labels only.
    for pid in ("../../etc", "P1';--", "P1/x"):
        with pytest.raises(UserError, match="letters and digits only"):
            study_store.add_participant(pid, 50, "pilot", ["agsa"], pattern=r"^\S+$")
    assert len(study_store.participants()) == 1


def test_duplicate_participant_and_number(study_store: StudyStore, pilot) -> None:
    new_session(study_store, pilot, "P001")
    with pytest.raises(UserError, match="already exists"):
        study_store.add_participant("P001", 5, "pilot", ["agsa"])
    with pytest.raises(UserError, match="number 1 is already taken"):
        study_store.add_participant("P002", 1, "pilot", ["agsa"])


def test_withdrawal_removes_rows_and_files_and_leaves_tombstone(tmp_path: Path, study_store: StudyStore,
                                                                 pilot) -> None:
    keep = new_session(study_store, pilot, "P001")
    complete_session(keep, n_steps=12)
    gone = new_session(study_store, pilot, "P002")
    complete_session(gone, n_steps=12)
    ckpt = tmp_path / "ckpt_P002.pt"
    ckpt.write_bytes(b"weights")
    run_file = tmp_path / "run_P002.json"
    run_file.write_text("{}")
    blk = study_store.blocks(gone.session_id)[-1]["block_id"]
    study_store.add_checkpoint(blk, 99, ckpt, [gone.session_id])
    study_store.register_file("P002", run_file, "run")
    # A checkpoint made in P001's block but trained on P002's data too must go as well.
    keep_blk = study_store.blocks(keep.session_id)[-1]["block_id"]
    mixed = study_store.add_checkpoint(keep_blk, 7, tmp_path / "mixed.pt", [keep.session_id, gone.session_id])
    own = study_store.add_checkpoint(keep_blk, 8, tmp_path / "own.pt", [keep.session_id])
    study_store.add_device_event(gone.session_id, "keyboard", "connected", {"name": "kb"})
    study_store.add_note("tired", session_id=gone.session_id, participant_id="P002")
    p = study_store.start_pause(gone.session_id, None, "break")
    study_store.end_pause(p)
    e1 = study_store.record_export(tmp_path / "exp1", "study", ["P001", "P002"], "0.1")
    study_store.record_export(tmp_path / "exp2", "participant", ["P001"], "0.1")
    before = {t: study_store.query_one(f"SELECT COUNT(*) AS n FROM {t}")["n"] for t in _TABLES}  # noqa: S608

    tomb = withdraw(study_store, "P002", reason="asked by participant")

    assert tomb["participant_id"] == "P002" and tomb["reason"] == "asked by participant" and tomb["withdrawn_utc"]
    assert [e["export_id"] for e in tomb["exports"]] == [e1]
    assert tomb["exports"][0]["out_path"] == str(tmp_path / "exp1")
    assert not ckpt.exists() and not run_file.exists()
    assert set(tomb["files_deleted"]) == {str(ckpt), str(run_file)}
    # No row mentions P002 or its session any more; P001 untouched.
    assert study_store.participant("P002") is None and study_store.sessions("P002") == []
    for table, col in (("sessions", "participant_id"), ("notes", "participant_id"), ("files", "participant_id"),
                       ("export_participants", "participant_id")):
        assert study_store.query(f"SELECT * FROM {table} WHERE {col} = ?", ("P002",)) == []  # noqa: S608
    for table in ("blocks", "answers", "consent", "pauses", "device_events", "notes"):
        assert study_store.query(f"SELECT * FROM {table} WHERE session_id = ?", (gone.session_id,)) == []  # noqa: S608
    after = {t: study_store.query_one(f"SELECT COUNT(*) AS n FROM {t}")["n"] for t in _TABLES}  # noqa: S608
    assert sum(before.values()) - sum(after.values()) == tomb["rows_deleted"]
    assert after["steps"] > 0 and len(study_store.answers(keep.session_id)) > 0
    left = {c["checkpoint_id"] for c in study_store.checkpoints(keep_blk)}
    assert own in left and mixed not in left
    assert study_store.integrity_check() == "ok"
    # The ID and the number stay retired.
    with pytest.raises(UserError, match="withdrew"):
        study_store.add_participant("P002", 77, "pilot", ["agsa"])
    assert study_store.next_participant_number() == 3


_TABLES = ("participants", "sessions", "consent", "blocks", "steps", "takeovers", "episodes", "training_progress",
           "checkpoints", "checkpoint_sessions", "evaluations", "answers", "pauses", "device_events", "notes",
           "files", "export_participants")


def test_answers_helper_covers_instruments(pilot) -> None:
    for inst in pilot.instruments.values():
        ans = answers_for(inst, 3)
        assert {a.item_id for a in ans} == {it.id for it in inst.items}
