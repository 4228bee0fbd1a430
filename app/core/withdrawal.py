"""Withdrawal: a participant's rows and files are deleted; a tombstone records what was done.

Data already exported cannot be recalled, so the tombstone names every earlier export
that held the participant's data (the ``exports`` / ``export_participants`` tables), with
the time, the reason, how many rows went and which files were removed. A checkpoint
trained on the participant's data holds it too and is deleted, even when another
session made it. The participant's ID and number are retired (never reused).

``withdraw(store, participant_id, reason)`` is the operation; the store knows nothing of it.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Any

from agsa.errors import UserError
from app.core.storage import StudyStore, transaction

log = logging.getLogger("app.core.withdrawal")

_SESSIONS = "SELECT session_id FROM sessions WHERE participant_id = :pid"
_BLOCKS = f"SELECT block_id FROM blocks WHERE session_id IN ({_SESSIONS})"  # noqa: S608 - constant
_CKPTS = (  # a checkpoint trained on this participant's data holds it too, even if another session made it
    f"SELECT checkpoint_id FROM checkpoints WHERE block_id IN ({_BLOCKS}) UNION"  # noqa: S608 - constant
    f" SELECT checkpoint_id FROM checkpoint_sessions WHERE session_id IN ({_SESSIONS})"
)
_WITHDRAW_SQL = (
    f"DELETE FROM steps WHERE block_id IN ({_BLOCKS})",  # noqa: S608 - constant
    f"DELETE FROM takeovers WHERE block_id IN ({_BLOCKS})",  # noqa: S608 - constant
    f"DELETE FROM episodes WHERE block_id IN ({_BLOCKS})",  # noqa: S608 - constant
    f"DELETE FROM training_progress WHERE block_id IN ({_BLOCKS})",  # noqa: S608 - constant
    f"DELETE FROM evaluations WHERE block_id IN ({_BLOCKS})",  # noqa: S608 - constant
    f"DELETE FROM answers WHERE session_id IN ({_SESSIONS})",  # noqa: S608 - constant
    f"DELETE FROM pauses WHERE session_id IN ({_SESSIONS})",  # noqa: S608 - constant
    f"DELETE FROM device_events WHERE session_id IN ({_SESSIONS})",  # noqa: S608 - constant
    f"DELETE FROM consent WHERE session_id IN ({_SESSIONS})",  # noqa: S608 - constant
    f"DELETE FROM notes WHERE participant_id = :pid OR session_id IN ({_SESSIONS})",  # noqa: S608 - constant
    "DELETE FROM files WHERE participant_id = :pid",
    f"DELETE FROM blocks WHERE session_id IN ({_SESSIONS})",  # noqa: S608 - constant
    "DELETE FROM sessions WHERE participant_id = :pid",
    "DELETE FROM export_participants WHERE participant_id = :pid",
    "DELETE FROM participants WHERE participant_id = :pid",
)
"""Withdrawal, child tables first; each statement takes the participant ID as :pid."""




def _partial_exports(store: StudyStore, partials: list[dict[str, Any]], removed: list[str]) -> list[dict[str, Any]]:
    """Remove killed exports' leftover folders that held the participant; return those that remain.

    A partial export whose writer died is deleted (its path joins ``removed``); one whose writer
    still runs, or that cannot be deleted, is returned: withdrawal cannot vouch for it, and the
    tombstone says so.
    """
    import shutil

    from app.core.export import partial_owner_alive

    left = []
    for r in partials:
        p = Path(r["out_path"])
        if p.is_dir() and not partial_owner_alive(p):
            shutil.rmtree(p, ignore_errors=True)
            if not p.exists():
                removed.append(str(p))
        if p.exists():
            why = "its export is still running" if partial_owner_alive(p) else "it could not be deleted"
            left.append({**r, "reason": why})
            log.warning("withdrawal cannot vouch for %s: %s", p, why)
        else:
            store.conn.execute("UPDATE exports SET status = 'cleaned' WHERE export_id = ?", (r["export_id"],))
    return left


def owned_files(store: StudyStore, participant_id: str) -> list[dict[str, Any]]:
    """The participant's checkpoint and run files: ``path`` (resolved against the database's folder) and
    ``mine`` (this database wrote it, so withdrawal here may delete it; issue 25: a copy's withdrawal
    deleted the original's checkpoints)."""
    rows = store.query(
        "SELECT c.path, c.owner_uid FROM checkpoints c JOIN blocks b ON b.block_id = c.block_id"
        " JOIN sessions s ON s.session_id = b.session_id WHERE s.participant_id = ?"
        " UNION SELECT c.path, c.owner_uid FROM checkpoints c JOIN checkpoint_sessions cs"
        " ON cs.checkpoint_id = c.checkpoint_id JOIN sessions s ON s.session_id = cs.session_id"
        " WHERE s.participant_id = ?"
        " UNION SELECT path, owner_uid FROM files WHERE participant_id = ?",
        (participant_id, participant_id, participant_id))
    out: dict[Path, dict[str, Any]] = {}
    for r in rows:
        p = store.file_path(r["path"])
        mine = r["owner_uid"] is not None and r["owner_uid"] == store.uid
        out[p] = {"path": p, "mine": mine or out.get(p, {}).get("mine", False)}
    return list(out.values())


def withdrawal_plan(store: StudyStore, participant_id: str) -> dict[str, Any]:
    """What ``withdraw`` would delete and report, without deleting anything (the CLI's confirmation)."""
    if not store.participant(participant_id):
        raise UserError(f"unknown participant {participant_id}" + (" (already withdrawn)"
                                                                   if store.tombstone(participant_id) else ""))
    q = ("SELECT e.export_id, e.out_path, e.created_utc, e.status FROM exports e JOIN export_participants ep"
         " ON ep.export_id = e.export_id WHERE ep.participant_id = ? AND e.status IN ('complete', 'partial')"
         " ORDER BY e.export_id")
    exports = store.query(q, (participant_id,))
    sessions = store.sessions(participant_id)
    steps = store.query_one(f"SELECT COUNT(*) AS n FROM steps WHERE block_id IN ({_BLOCKS})",  # noqa: S608 - constant
                            {"pid": participant_id})
    return {"participant_id": participant_id, "sessions": len(sessions), "steps": steps["n"] if steps else 0,
            "files": owned_files(store, participant_id),
            "exports": [e for e in exports if e["status"] == "complete"],
            "partial_exports": [e for e in exports if e["status"] == "partial"]}


def withdraw(store: StudyStore, participant_id: str, reason: str = "") -> dict[str, Any]:
    """Delete every row and file of a participant in one transaction; return the tombstone."""
    from app.core.storage import utc_now

    if not store.participant(participant_id):
        raise UserError(f"unknown participant {participant_id}")
    for ses in store.sessions(participant_id):
        holder = store.session_in_use(ses)
        if holder:  # its rows would be written again by the live process
            raise UserError(f"session {ses['session_id']} of {participant_id} is in use by {holder}; "
                            "end it there first, nothing was deleted")
    with store.lock:
        store.flush_locked()
        files = owned_files(store, participant_id)
        exports = store.query(
            "SELECT e.export_id, e.out_path, e.created_utc FROM exports e JOIN export_participants ep"
            " ON ep.export_id = e.export_id WHERE ep.participant_id = ? AND e.status = 'complete'"
            " ORDER BY e.export_id", (participant_id,))
        partials = store.query(
            "SELECT e.export_id, e.out_path, e.created_utc FROM exports e JOIN export_participants ep"
            " ON ep.export_id = e.export_id WHERE ep.participant_id = ? AND e.status = 'partial'"
            " ORDER BY e.export_id", (participant_id,))
        number = store.participant(participant_id)["number"]  # type: ignore[index]
        ckpts = [(r["checkpoint_id"],) for r in store.query(_CKPTS, {"pid": participant_id})]
        rows = 0
        with transaction(store.conn):
            for sql in ("DELETE FROM checkpoint_sessions WHERE checkpoint_id = ?",
                        "DELETE FROM checkpoints WHERE checkpoint_id = ?"):
                rows += sum(store.conn.execute(sql, c).rowcount for c in ckpts)
            # Children first, explicitly, so the tombstone can say how many rows went (the
            # ON DELETE CASCADE clauses are a safety net, not the mechanism).
            for sql in _WITHDRAW_SQL:
                rows += store.conn.execute(sql, {"pid": participant_id}).rowcount
            store.conn.execute(
                "INSERT INTO withdrawals (participant_id, number, withdrawn_utc, reason, exports, rows_deleted)"
                " VALUES (?, ?, ?, ?, ?, ?)",
                (participant_id, number, utc_now(), reason, json.dumps(exports), rows))
        removed, kept = [], [str(f["path"]) for f in files if not f["mine"]]
        for f in files:
            p = f["path"]
            if not f["mine"]:
                log.warning("%s of withdrawn %s was written by another database (%s is a copy); it was not "
                            "deleted: withdraw the participant in the original too", p, participant_id, store.path)
                continue
            try:
                if p.is_file():
                    p.unlink()
                    removed.append(str(p))
            except OSError as exc:
                log.warning("could not delete %s of withdrawn %s: %s", p, participant_id, exc)
        unvouched = _partial_exports(store, partials, removed)
        store.conn.execute("UPDATE withdrawals SET files_deleted = ?, partial_exports = ?, files_kept = ?"
                           " WHERE participant_id = ?",
                           (json.dumps(removed), json.dumps(unvouched), json.dumps(kept), participant_id))
    tomb = store.tombstone(participant_id)
    assert tomb is not None
    return tomb
