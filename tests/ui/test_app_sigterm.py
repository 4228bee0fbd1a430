"""SIGTERM mid-session ends the real app as a confirmed quit does: the session is marked interrupted (resumable),
every step and answer recorded is in the database, one line on stderr, exit 143 within a few seconds. Before,
the app went on running after SIGTERM."""

from __future__ import annotations

import os
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

from app.core.storage import StudyStore
from tests.test_cli import ROOT


def _steps(db: Path) -> int:
    try:
        con = sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=1)
        try:
            return int(con.execute("SELECT count(*) FROM steps").fetchone()[0])
        finally:
            con.close()
    except sqlite3.Error:
        return 0


def test_sigterm_mid_block_leaves_the_session_interrupted_and_resumable(tmp_path: Path) -> None:
    db = tmp_path / "study.sqlite"
    env = dict(os.environ, QT_QPA_PLATFORM="offscreen", SDL_VIDEODRIVER="dummy", SDL_AUDIODRIVER="dummy",
               OMP_NUM_THREADS="1")
    proc = subprocess.Popen(
        [sys.executable, "main.py", "--offscreen", "app", "--db", str(db), "--protocol", "study_protocols/pilot.toml",
         "--profile", "expert-medium", "--participant", "P9001", "--block-steps", "3000", "--control-hz", "20"],
        cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 150
        while _steps(db) < 40:  # a block is running: the participant drives, steps are being written
            assert proc.poll() is None, proc.communicate()[1][-2000:]
            assert time.monotonic() < deadline, "the session did not start driving"
            time.sleep(0.5)
        t0 = time.monotonic()
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=30)
        took = time.monotonic() - t0
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 143, err[-2000:]
    lines = [ln for ln in err.splitlines() if ln.strip() and not ln.startswith(("pygame", "Hello from"))]
    assert lines[-1].startswith("terminated (SIGTERM); the session is interrupted and resumable"), err[-2000:]
    assert took < 8.0, f"{took:.1f} s from SIGTERM to exit"
    with StudyStore(db) as store:
        assert store.integrity_check() == "ok"
        interrupted = store.interrupted_sessions()
        assert len(interrupted) == 1 and interrupted[0]["participant_id"] == "P9001"
        # Closed by the app (a kill leaves 'running'), its lease released: resumable at once.
        assert interrupted[0]["status"] == "interrupted" and interrupted[0]["in_use_by"] is None
    assert _steps(db) >= 40
