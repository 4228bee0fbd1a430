"""Output paths and databases at the command line.

``simulate`` never overwrites an earlier run (only the same run, resumed, continues in its
folder); unwritable or wrong-kind ``--out`` paths are one line and exit 2 with no half-created
session record; ``report`` and ``export`` leave a foreign SQLite file byte-for-byte unchanged.
"""

from __future__ import annotations

import hashlib
import json
import os
import sqlite3
import subprocess
import sys
from pathlib import Path

import pytest

from app.core.commands.simulate import claim_out, run_identity
from app.core.storage import StudyStore
from tests.test_cli import ROOT, assert_one_line_error, run_main

PILOT = ROOT / "study_protocols" / "pilot.toml"
SIM = ["simulate", "--protocol", str(PILOT), "--env-steps", "20", "--test-episodes", "1", "--eval-every", "0",
       "--no-progress"]


def _study_db(tmp_path: Path) -> Path:
    db = tmp_path / "study.sqlite"
    StudyStore(db).close()
    return db


@pytest.mark.parametrize("kind", ["proc", "file", "under-file"])
def test_simulate_unwritable_or_wrong_kind_out(tmp_path: Path, kind: str) -> None:
    afile = tmp_path / "a.txt"
    afile.write_text("x")
    out = {"proc": Path("/proc/x"), "file": afile, "under-file": afile / "run"}[kind]
    db = tmp_path / "s.sqlite"
    proc = run_main(*SIM, "--out", str(out), "--db", str(db))
    assert_one_line_error(proc, "--out")
    assert not db.exists()  # no half-created session record
    assert afile.read_text() == "x"


def test_simulate_refuses_a_folder_that_holds_something_else(tmp_path: Path) -> None:
    out = tmp_path / "mine"
    out.mkdir()
    (out / "thesis.tex").write_text("precious")
    proc = run_main(*SIM, "--out", str(out), "--db", str(tmp_path / "s.sqlite"))
    assert_one_line_error(proc, "not empty", "thesis.tex")
    assert sorted(os.listdir(out)) == ["thesis.tex"] and not (tmp_path / "s.sqlite").exists()


def test_simulate_refuses_another_run_and_names_both(tmp_path: Path) -> None:
    out = tmp_path / "run"
    claim_out(out, run_identity(PILOT, "agsa", "expert-medium", 0))
    (out / "metrics.json").write_text(json.dumps({"seed": 0}))
    before = (out / "metrics.json").read_bytes()
    proc = run_main(*SIM, "--seed", "1", "--out", str(out), "--db", str(tmp_path / "s.sqlite"))
    assert_one_line_error(proc, "another run", "seed 0", "seed 1")
    assert (out / "metrics.json").read_bytes() == before and not (tmp_path / "s.sqlite").exists()
    proc = run_main(*SIM, "--seed", "0", "--out", str(out), "--db", str(tmp_path / "s.sqlite"))
    assert_one_line_error(proc, "already finished", "--resume")
    assert (out / "metrics.json").read_bytes() == before


@pytest.mark.slow
def test_simulate_same_run_resumed_continues_in_its_folder(tmp_path: Path) -> None:
    out = tmp_path / "run"
    env = dict(os.environ, PYTHONPATH=str(ROOT), OMP_NUM_THREADS="1")
    first = subprocess.run([sys.executable, "main.py", *SIM, "--checkpoint-every", "10", "--out", str(out)], cwd=ROOT,
                           env=env, capture_output=True, text=True, timeout=400)
    assert first.returncode == 0, first.stderr[-2000:]
    again = subprocess.run([sys.executable, "main.py", *SIM[:4], "40", *SIM[5:], "--out", str(out),
                            "--resume", str(out / "checkpoint.pt")], cwd=ROOT, env=env, capture_output=True, text=True,
                           timeout=400)
    # The folder is recognised as the same run (condition, participant, seed, protocol) ...
    assert "continuing the run" in again.stdout and "seed 0" in again.stdout
    # ... but its last checkpoint was written where the 20-step budget ran out, mid-episode, without the
    # loop's state: extending it would restart the step count with trained networks, so it is refused in
    # one line and the finished run's results stay as they were.
    assert again.returncode != 0 and "final checkpoint of a finished run" in again.stderr, again.stderr[-2000:]
    assert "Traceback" not in again.stderr
    assert json.loads((out / "metrics.json").read_text())["env_steps"] == 20


@pytest.mark.parametrize("cmd", ["export", "report"])
@pytest.mark.parametrize("target", ["/proc/x", "file", "under-file"])
def test_export_and_report_unwritable_out(tmp_path: Path, cmd: str, target: str) -> None:
    db = _study_db(tmp_path)
    afile = tmp_path / "a.txt"
    afile.write_text("x")
    out = {"/proc/x": "/proc/x", "file": str(afile), "under-file": str(afile / "o")}[target]
    proc = run_main(cmd, "--db", str(db), "--out", out)
    assert_one_line_error(proc)
    with sqlite3.connect(db) as con:
        assert con.execute("SELECT COUNT(*) FROM exports").fetchone() == (0,)


@pytest.mark.parametrize("cmd", ["export", "report"])
def test_foreign_sqlite_file_is_left_byte_for_byte_unchanged(tmp_path: Path, cmd: str) -> None:
    foreign = tmp_path / "inventory.sqlite"
    con = sqlite3.connect(foreign)
    con.executescript("CREATE TABLE items (name TEXT, n INTEGER); INSERT INTO items VALUES ('bolts', 12);")
    con.close()
    digest = hashlib.sha256(foreign.read_bytes()).hexdigest()
    proc = run_main(cmd, "--db", str(foreign), "--out", str(tmp_path / "o"))
    assert_one_line_error(proc, "not a study database")
    assert hashlib.sha256(foreign.read_bytes()).hexdigest() == digest
    assert sorted(os.listdir(tmp_path)) == ["inventory.sqlite"]  # no -wal, -shm, no output folder


def test_report_opens_a_study_database_read_only(tmp_path: Path) -> None:
    db = _study_db(tmp_path)
    with StudyStore(db, readonly=True) as store:
        assert store.participants() == []
        with pytest.raises(sqlite3.OperationalError, match="readonly"):
            store.add_note("x")
