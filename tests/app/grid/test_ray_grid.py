"""``main.py benchmark`` on a real local Ray cluster (2 CPUs) with real MetaDrive cells of 200 steps.

Each grid is the command line in a subprocess (the driver), which starts its own Ray and stops it;
``RAY_TMPDIR`` gives every grid a fresh folder, so "no process left behind" means no process whose
command line names that folder. About 2.5 minutes in all on 2 cores shared with a load of ~15
(the clean grid 43 s, the fault grid 60 s, Ctrl-C and its resume 48 s).
"""

from __future__ import annotations

import csv
import json
import os
import shutil
import signal
import sqlite3
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[3]
CONDITIONS = "agsa,pvp"
STEPS = 200


def _protocol(folder: Path) -> Path:
    # Short episodes (horizon 40): a checkpoint (taken at an episode boundary) comes soon after step 100.
    text = (ROOT / "study_protocols" / "agsa_paper.toml").read_text().replace("horizon = 1000", "horizon = 40")
    path = folder / "tiny.toml"
    path.write_text(text)
    return path


def _cmd(protocol: Path, out: Path, conditions: str = CONDITIONS) -> list[str]:
    return [sys.executable, str(ROOT / "main.py"), "benchmark", "--protocol", str(protocol), "--conditions", conditions,
            "--seeds", "0", "--env-steps", str(STEPS), "--test-episodes", "1", "--eval-every", "100",
            "--eval-episodes", "1", "--checkpoint-every", "100", "--jobs", "2", "--out", str(out)]


@contextmanager
def _ray_tmp() -> Iterator[str]:
    """A fresh, short RAY_TMPDIR (Ray's socket paths must fit 107 bytes), removed afterwards."""
    path = tempfile.mkdtemp(prefix="rg", dir="/tmp")
    try:
        yield path
    finally:
        shutil.rmtree(path, ignore_errors=True)


@pytest.fixture
def ray_tmp() -> Iterator[str]:
    with _ray_tmp() as path:
        yield path


def _env(ray_tmp: str) -> dict[str, str]:
    return dict(os.environ, PYTHONPATH=str(ROOT), OMP_NUM_THREADS="1", RAY_TMPDIR=ray_tmp)


def _processes_naming(text: str) -> list[int]:
    """Pids of processes whose command line contains ``text``."""
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            cmdline = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except OSError:
            continue
        if text in cmdline:
            found.append(int(entry.name))
    return found


def _assert_nothing_left(ray_tmp: str) -> None:
    deadline = time.monotonic() + 20  # raylet and GCS exit a moment after the driver
    while _processes_naming(ray_tmp) and time.monotonic() < deadline:
        time.sleep(0.5)
    assert not _processes_naming(ray_tmp), "Ray processes of the grid outlived it"


def _comparable(m: dict) -> dict:
    """metrics.json less what depends on the clock."""
    return {k: v for k, v in m.items() if k not in ("wall_seconds", "throughput")}


def _curve(cell: Path) -> list[dict]:
    with (cell / "learning_curve.csv").open() as fh:
        return [{k: v for k, v in r.items() if k != "wall_seconds"} for r in csv.DictReader(fh)]


@pytest.fixture(scope="module")
def clean_grid(tmp_path_factory):
    """The 2-condition x 1-seed grid, never interrupted: (protocol, out, stdout of the run)."""
    folder = tmp_path_factory.mktemp("grid")
    protocol = _protocol(folder)
    out = folder / "clean"
    with _ray_tmp() as ray_tmp:
        r = subprocess.run(_cmd(protocol, out), capture_output=True, text=True, env=_env(ray_tmp), cwd=ROOT,
                           timeout=600)
        assert r.returncode == 0, r.stdout + r.stderr
        _assert_nothing_left(ray_tmp)
    return protocol, out, r.stdout


@pytest.mark.slow
def test_grid_on_local_ray_writes_the_table_and_a_rerun_skips_its_cells(clean_grid):
    protocol, out, stdout = clean_grid
    assert "2 cells, 0 already finished, 2 to run" in stdout and "local Ray with 2 CPUs" in stdout
    with (out / "table.csv").open() as fh:
        rows = {r["condition"]: r for r in csv.DictReader(fh)}
    assert set(rows) == {"agsa", "pvp"} and all(r["seeds"] == "1" for r in rows.values())
    assert "| agsa | expert-medium | 1 |" in (out / "table.md").read_text()
    pids = set()
    for cond in ("agsa", "pvp"):
        cell = out / "cells" / f"{cond}__expert-medium__s0"
        assert json.loads((cell / "metrics.json").read_text())["env_steps"] == STEPS
        worker = json.loads((cell / "worker.json").read_text())
        pids.add(worker["pid"])
        # The local Ray's cells run at the grid's own priority, not Ray's default niceness of 15, which
        # starves them beside any other job on the machine.
        assert worker["niceness"] == os.nice(0)
    assert len(pids) == 2  # a worker process of its own per cell (max_calls=1)
    # The study database is the driver's: one simulated participant per cell, none written by a cell.
    assert not list((out / "cells").glob("*/study.sqlite"))
    with sqlite3.connect(out / "study.sqlite") as db:
        assert db.execute("SELECT COUNT(*) FROM participants").fetchone()[0] == 2

    before = {p: p.stat().st_mtime_ns for p in (out / "cells").glob("*/metrics.json")}
    with _ray_tmp() as ray_tmp:
        r = subprocess.run(_cmd(protocol, out), capture_output=True, text=True, env=_env(ray_tmp), cwd=ROOT,
                           timeout=300)
        _assert_nothing_left(ray_tmp)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "2 cells, 2 already finished, 0 to run" in r.stdout
    assert {p: p.stat().st_mtime_ns for p in before} == before
    with sqlite3.connect(out / "study.sqlite") as db:  # recorded once
        assert db.execute("SELECT COUNT(*) FROM participants").fetchone()[0] == 2


@pytest.mark.slow
def test_killed_worker_resumes_from_its_checkpoint_and_a_failing_cell_is_reported(clean_grid, ray_tmp):
    """kill -9 the agsa cell's worker after its first checkpoint; a third cell (bc) fails at once."""
    protocol, clean, _ = clean_grid
    out = clean.parent / "faulty"
    bad = out / "cells" / "bc__expert-medium__s0"
    bad.mkdir(parents=True)
    (bad / "checkpoint.pt").write_bytes(b"not a checkpoint")  # its resume raises in the worker
    (bad / "run.json").write_text(json.dumps({"condition": "bc", "participant": "expert-medium", "seed": 0,
                                              "protocol_sha256": _sha(protocol), "app": "main.py simulate"}))
    proc = subprocess.Popen(_cmd(protocol, out, "agsa,pvp,bc"), stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True, env=_env(ray_tmp), cwd=ROOT)
    cell = out / "cells" / "agsa__expert-medium__s0"
    try:
        killed = _kill_after_checkpoint(cell, proc)
        stdout, _ = proc.communicate(timeout=600)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 1, stdout  # one cell failed, the others finished
    _assert_nothing_left(ray_tmp)
    worker = json.loads((cell / "worker.json").read_text())
    assert worker["pid"] != killed  # the retry ran in a new worker process
    log = (cell / "log.txt").read_text()
    assert log.count("$ main.py simulate") == 2 and "--resume" in log.split("$ main.py simulate")[2]
    for cond in ("agsa", "pvp"):  # bit for bit what the uninterrupted grid computed
        got, ref = out / "cells" / f"{cond}__expert-medium__s0", clean / "cells" / f"{cond}__expert-medium__s0"
        assert _comparable(json.loads((got / "metrics.json").read_text())) == \
            _comparable(json.loads((ref / "metrics.json").read_text()))
        assert _curve(got) == _curve(ref)
    md = (out / "table.md").read_text()
    assert "## Failed cells" in md and "| bc__expert-medium__s0 |" in md
    assert "bc" not in {r["condition"] for r in csv.DictReader((out / "table.csv").open())}


def _sha(protocol: Path) -> str:
    from app.core.protocol import load_protocol

    return load_protocol(protocol).sha256


def _kill_after_checkpoint(cell: Path, proc: subprocess.Popen) -> int:
    """Wait for the cell's first checkpoint, then kill -9 the worker its worker.json names; its pid."""
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline and proc.poll() is None:
        if (cell / "checkpoint.pt").exists() and (cell / "worker.json").exists():
            pid = json.loads((cell / "worker.json").read_text())["pid"]
            os.kill(pid, signal.SIGKILL)
            return pid
        time.sleep(0.1)
    raise AssertionError(f"no checkpoint in {cell} before the grid ended (rc {proc.poll()})")


@pytest.mark.slow
def test_ctrl_c_stops_the_grid_cleanly_and_the_same_command_resumes_it(clean_grid, ray_tmp):
    """SIGINT to the driver's process group (what Ctrl-C in a terminal sends) after the first checkpoint."""
    protocol, clean, _ = clean_grid
    out = clean.parent / "interrupted"
    cell = out / "cells" / "pvp__expert-medium__s0"
    # As a terminal's foreground job: SIGINT at its default. A test run started in the background by a
    # non-interactive shell (nohup ... &) ignores SIGINT, the child would inherit that, and the grid would
    # rightly run to its end.
    proc = subprocess.Popen(_cmd(protocol, out, "pvp"), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env=_env(ray_tmp), cwd=ROOT, start_new_session=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        deadline = time.monotonic() + 300
        while not (cell / "checkpoint.pt").exists() and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.1)
        assert proc.poll() is None, "the cell finished before it could be interrupted"
        os.killpg(proc.pid, signal.SIGINT)
        stdout, _ = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130 and "run the same command again to resume" in stdout, stdout
    assert not (cell / "metrics.json").exists()
    _assert_nothing_left(ray_tmp)
    r = subprocess.run(_cmd(protocol, out, "pvp"), capture_output=True, text=True, env=_env(ray_tmp), cwd=ROOT,
                       timeout=600)
    assert r.returncode == 0, r.stdout + r.stderr
    # The rerun's invocation is the log's last (Ray may have started a retry of the cancelled task before it stopped).
    assert "--resume" in (cell / "log.txt").read_text().split("$ main.py simulate")[-1]
    ref = clean / "cells" / "pvp__expert-medium__s0"
    assert _comparable(json.loads((cell / "metrics.json").read_text())) == \
        _comparable(json.loads((ref / "metrics.json").read_text()))
    _assert_nothing_left(ray_tmp)
