"""A killed export: its hidden partial folder holds participant data.

The export is recorded as 'partial' before it writes, so a later withdrawal removes the folder
(its writer is dead) and a later export to the same parent cleans it; a folder whose writer is
alive is left alone, and withdrawal says it cannot vouch for it.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from app.core.export import export
from app.core.session import StudySession
from app.core.storage import StudyStore
from app.core.withdrawal import withdraw
from tests.app.study_helpers import step_row

ROOT = Path(__file__).resolve().parents[2]


def _big_study(db: Path, pilot, n_steps: int = 150_000) -> None:
    with StudyStore(db, synchronous="NORMAL") as store:
        s = StudySession.new(store, pilot, "P001", "0.1.0")
        s.give_consent(True, {})
        s.instructions_done()
        plan = s.start_block()
        for i in range(n_steps):
            store.add_step(plan.block_id, step_row(i))
        store.flush()


def _kill_export_midway(db: Path, out: Path) -> Path:
    proc = subprocess.Popen([sys.executable, "main.py", "export", "--db", str(db), "--out", str(out)], cwd=ROOT,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    partial = out.parent / f".{out.name}.partial-{proc.pid}"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and not (partial / "sub-P001").exists():
        assert proc.poll() is None, proc.stderr.read() if proc.stderr else ""
        time.sleep(0.01)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert (partial / "sub-P001").is_dir() and not out.exists()
    return partial


def test_withdrawal_removes_a_killed_exports_partial_folder(tmp_path: Path, pilot) -> None:
    db = tmp_path / "s.sqlite"
    _big_study(db, pilot)
    (tmp_path / "exports").mkdir()
    partial = _kill_export_midway(db, tmp_path / "exports" / "e1")
    with StudyStore(db) as store:
        (row,) = store.query("SELECT status, out_path FROM exports")
        assert row == {"status": "partial", "out_path": str(partial.resolve())}
        tomb = withdraw(store, "P001")
        assert str(partial.resolve()) in tomb["files_deleted"] and not partial.exists()
        assert tomb["exports"] == [] and tomb["partial_exports"] == []


def test_next_export_cleans_dead_partials_only(tmp_path: Path, pilot) -> None:
    db = tmp_path / "s.sqlite"
    _big_study(db, pilot, n_steps=60_000)
    parent = tmp_path / "exports"
    parent.mkdir()
    partial = _kill_export_midway(db, parent / "e1")
    live = parent / f".e9.partial-{os.getpid()}"  # a writer that is alive (this process)
    live.mkdir()
    with StudyStore(db) as store:
        res = export(store, parent / "e2")
        assert res.out.is_dir() and not partial.exists() and live.is_dir()
        assert [r["status"] for r in store.query("SELECT status FROM exports ORDER BY export_id")] == \
            ["cleaned", "complete"]
        # A live writer's folder recorded for P001 is reported by withdrawal, not silently kept.
        store.record_export(live.resolve(), "study", ["P001"], "t", status="partial")
        tomb = withdraw(store, "P001")
        assert [p["out_path"] for p in tomb["partial_exports"]] == [str(live.resolve())]
        assert "still running" in tomb["partial_exports"][0]["reason"] and live.is_dir()
