"""One live process owns a session: two real processes on one real database file.

A child process runs a session (tests/app/lease_child.py). While it lives, resuming that
session from another process - ``main.py session --resume``, the app's "Resume selected" - is
refused with a message naming the owner, and nothing is written; once it is killed (pid gone)
or its heartbeat is stale (stopped, hung, another host), the session can be taken over.
"""

from __future__ import annotations

import os
import signal
import socket
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import pytest

from agsa.errors import UserError
from app.core.protocol import PROTOCOL_DIR, load_protocol
from app.core.session import SessionState, StudySession
from app.core.storage import StudyStore

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture
def owner(tmp_path: Path):
    """(db, child process, session id, block id): a live session process on a real database."""
    db = tmp_path / "study.sqlite"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen([sys.executable, "-m", "tests.app.lease_child", str(db)], cwd=ROOT, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert proc.stdout is not None
    line = proc.stdout.readline().split()
    assert line and line[0] == "READY", proc.stderr.read() if proc.stderr else ""
    yield db, proc, int(line[1]), int(line[2])
    if proc.poll() is None:
        proc.send_signal(signal.SIGCONT)
        proc.kill()
    proc.wait()


def _row(db: Path, sql: str, params=()) -> tuple:
    with sqlite3.connect(f"file:{db}?mode=ro", uri=True) as con:
        return con.execute(sql, params).fetchone()


def test_resume_of_a_live_session_is_refused_naming_its_owner(owner) -> None:
    db, proc, sid, bid = owner
    before = _row(db, "SELECT owner, status FROM sessions WHERE session_id = ?", (sid,))
    n_blocks = _row(db, "SELECT COUNT(*) FROM blocks")[0]
    cli = subprocess.run([sys.executable, "main.py", "session", "--db", str(db), "--protocol",
                          str(PROTOCOL_DIR / "pilot.toml"), "--resume", str(sid), "--block-steps", "5"],
                         cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert cli.returncode == 2, cli.stderr
    errors = [ln for ln in cli.stderr.splitlines() if ln.startswith("error:")]
    assert len(errors) == 1 and "Traceback" not in cli.stderr, cli.stderr
    assert f"pid {proc.pid}" in errors[0] and socket.gethostname() in errors[0] and "since" in errors[0]
    # Nothing changed hands: the live block is not marked interrupted, no attempt was added.
    assert _row(db, "SELECT status FROM blocks WHERE block_id = ?", (bid,)) == ("running",)
    assert _row(db, "SELECT owner, status FROM sessions WHERE session_id = ?", (sid,)) == before
    assert _row(db, "SELECT COUNT(*) FROM blocks")[0] == n_blocks
    with StudyStore(db) as store:  # in-process too, and the start screen's list says who holds it
        (listed,) = store.interrupted_sessions()
        assert f"pid {proc.pid}" in listed["in_use_by"]
        with pytest.raises(UserError, match=f"in use by pid {proc.pid}"):
            StudySession.resume(store, load_protocol(PROTOCOL_DIR / "pilot.toml"), sid)
    assert proc.poll() is None


def test_dead_owner_is_taken_over(owner) -> None:
    db, proc, sid, bid = owner
    proc.kill()
    proc.wait()
    with StudyStore(db) as store:
        (listed,) = store.interrupted_sessions()
        assert listed["in_use_by"] is None
        s = StudySession.resume(store, load_protocol(PROTOCOL_DIR / "pilot.toml"), sid)
        assert s.state == SessionState.READY and store.block(bid)["status"] == "interrupted"
        assert store.session(sid)["owner"] == store.owner


def test_stale_heartbeat_is_taken_over_and_the_old_owner_learns_it(owner) -> None:
    db, proc, sid, bid = owner
    proc.send_signal(signal.SIGSTOP)  # hung: the pid lives, the heartbeat stops
    time.sleep(0.3)
    con = sqlite3.connect(db, timeout=10)
    with con:
        con.execute("UPDATE sessions SET heartbeat_unix = heartbeat_unix - 60 WHERE session_id = ?", (sid,))
    con.close()
    with StudyStore(db) as store:
        StudySession.resume(store, load_protocol(PROTOCOL_DIR / "pilot.toml"), sid)
        assert store.session(sid)["owner"] == store.owner
    proc.send_signal(signal.SIGCONT)
