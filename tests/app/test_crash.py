"""Crash safety: a session process killed with SIGKILL leaves an intact database that holds
every answer and takeover committed before the kill, and loses at most ~1 s of steps."""

from __future__ import annotations

import os
import signal
import sqlite3
import subprocess
import sys
import threading
import time
from pathlib import Path

from app.core.storage import StudyStore

ROOT = Path(__file__).resolve().parents[2]


def test_sigkill_mid_session_loses_no_answer_and_at_most_a_second_of_steps(tmp_path: Path) -> None:
    db = tmp_path / "crash.sqlite"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen([sys.executable, "-m", "tests.app.crash_child", str(db), "50"], cwd=ROOT, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    lines: list[str] = []

    def reader() -> None:
        assert proc.stdout is not None
        for line in proc.stdout:
            lines.append(line.split())

    th = threading.Thread(target=reader, daemon=True)
    th.start()
    deadline = time.monotonic() + 30
    # Let it run through at least two questionnaires (several blocks) before the kill.
    while time.monotonic() < deadline and sum(1 for ln in lines if ln[0] == "ANSWER") < 2:
        time.sleep(0.05)
        assert proc.poll() is None, proc.stderr.read() if proc.stderr else ""
    time.sleep(0.4)  # mid-block
    t_kill = time.monotonic()
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=10)
    th.join(timeout=5)
    assert proc.returncode == -signal.SIGKILL

    answers = [int(i) for ln in lines if ln[0] == "ANSWER" for i in ln[1].split(",")]
    takeovers = [int(ln[1]) for ln in lines if ln[0] == "TAKEOVER"]
    steps = [(int(ln[1]), int(ln[2]), float(ln[3])) for ln in lines if ln[0] == "STEP"]
    assert len(answers) >= 2 and takeovers and len(steps) > 100

    # Raw sqlite first: the file opens and is intact (the WAL is replayed on open).
    con = sqlite3.connect(db)
    assert con.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
    stored_answers = {r[0] for r in con.execute("SELECT answer_id FROM answers")}
    assert set(answers) <= stored_answers
    finished = {r[0] for r in con.execute("SELECT takeover_id FROM takeovers WHERE status = 'finished'")}
    assert set(takeovers) <= finished
    stored_steps = {(b, e) for b, e in con.execute("SELECT block_id, env_step FROM steps")}
    lost = [(b, e, t) for b, e, t in steps if (b, e) not in stored_steps]
    # Everything acknowledged more than a second before the kill is on disk.
    assert all(t > t_kill - 1.0 for _, _, t in lost), f"lost steps older than 1 s: {lost[:3]}"
    assert len(lost) <= 50 * 1.0 + 5
    con.close()

    # The store reopens and lists the killed session as interrupted.
    with StudyStore(db) as store:
        assert store.integrity_check() == "ok"
        interrupted = store.interrupted_sessions()
        assert len(interrupted) == 1 and interrupted[0]["status"] == "running"
