"""The grid's parts that need no Ray: a cell's simulate arguments, failed cells in table.md, the
driver's database records, the progress file, and the flags' defaults (app/core/grid/config.py)."""

from __future__ import annotations

import argparse
import json
import sqlite3

from app.core.commands import benchmark as bench
from app.core.grid.cells import FAILED_FILE, PROGRESS_FILE, Cell, cell_dir, simulate_argv
from app.core.grid.config import GridConfig
from app.core.grid.progress import GridProgress, read_steps
from app.core.grid.record import RECORD_FILE, record_cells, unrecorded
from app.core.grid.render import write_outputs

SETTINGS = {"protocol": "p.toml", "env_steps": 10, "test_episodes": None, "eval_every": None,
            "eval_episodes": None, "set": [], "checkpoint_every": 5}


def _metrics(cond: str, seed: int) -> dict:
    """A metrics.json with every field the table and the database record read."""
    test = {"episodes": 2, "episodic_return": 5.0, "episodic_return_std": 1.0, "episodic_cost": 1.0,
            "episodic_cost_std": 0.0, "success_rate": 0.5, "route_completion": 0.25}
    return {"condition": cond, "participant": "expert-medium", "seed": seed, "env_steps": 10,
            "train": {"human_involvement_steps": 10, "human_control_steps": 4, "total_safety_cost": 1.0},
            "test": test, "participant_alone": {"success_rate": 0.5, "episodic_return": 20.0}}


def test_a_cell_writes_no_database_and_reports_its_steps(tmp_path):
    argv = simulate_argv(Cell("pvp", "expert-medium", 0), SETTINGS, tmp_path)
    assert argv[argv.index("--db") + 1] == "none"  # the driver records it (SQLite on shared storage is unsafe)
    assert argv[argv.index("--progress-file") + 1] == str(tmp_path / PROGRESS_FILE)
    assert "--resume" not in argv
    (tmp_path / "checkpoint.pt").write_bytes(b"")  # decided when the cell (or its retry) starts
    assert "--resume" in simulate_argv(Cell("pvp", "expert-medium", 0), SETTINGS, tmp_path)
    assert read_steps(tmp_path) is None
    (tmp_path / PROGRESS_FILE).write_text(json.dumps({"env_step": 7, "env_steps": 10}))
    assert read_steps(tmp_path) == (7, 10)


def test_failed_cells_are_listed_in_table_md_until_they_finish(tmp_path):
    ok, bad = Cell("pvp", "expert-medium", 0), Cell("agsa", "expert-medium", 0)
    cell_dir(tmp_path, ok).mkdir(parents=True)
    (cell_dir(tmp_path, ok) / "metrics.json").write_text(json.dumps(_metrics("pvp", 0)))
    cell_dir(tmp_path, bad).mkdir(parents=True)
    (cell_dir(tmp_path, bad) / FAILED_FILE).write_text(json.dumps({"error": "WorkerCrashedError: the worker died"}))
    write_outputs(tmp_path, [ok, bad])
    md = (tmp_path / "table.md").read_text()
    assert "## Failed cells" in md and "| agsa__expert-medium__s0 | WorkerCrashedError: the worker died |" in md
    (cell_dir(tmp_path, bad) / "metrics.json").write_text(json.dumps(_metrics("agsa", 0)))
    write_outputs(tmp_path, [ok, bad])
    assert "Failed cells" not in (tmp_path / "table.md").read_text()


def test_the_driver_records_each_finished_cell_once(tmp_path):
    cells = [Cell("pvp", "expert-medium", s) for s in (0, 1)]
    for c in cells:
        cell_dir(tmp_path, c).mkdir(parents=True)
    (cell_dir(tmp_path, cells[0]) / "metrics.json").write_text(json.dumps(_metrics("pvp", 0)))
    db = tmp_path / "study.sqlite"
    assert unrecorded(tmp_path, cells, db) == [cells[0]]  # the unfinished one is not
    (entry,) = record_cells(db, tmp_path, unrecorded(tmp_path, cells, db), tmp_path / "absent.toml")
    assert json.loads((cell_dir(tmp_path, cells[0]) / RECORD_FILE).read_text()) == entry
    assert unrecorded(tmp_path, cells, db) == []
    with sqlite3.connect(db) as con:
        assert con.execute("SELECT COUNT(*) FROM participants").fetchone()[0] == 1
        assert con.execute("SELECT status FROM blocks").fetchone()[0] == "completed"


def test_flag_defaults_are_the_config_defaults():
    p = argparse.ArgumentParser()
    bench.add_arguments(p)
    a = p.parse_args(["--protocol", "x", "--conditions", "pvp", "--env-steps", "10", "--out", "o"])
    d = GridConfig()
    assert (a.jobs, a.cpus_per_cell, a.max_retries, a.ray_address) == (d.jobs, d.cpus_per_cell, d.max_retries,
                                                                        d.ray_address)


def test_the_display_counts_cells_without_a_terminal(capsys):
    shown = GridProgress(total=3, done=1)
    shown.update({"pvp__expert-medium__s0": (5, 10), "agsa__expert-medium__s0": None})
    shown.note("  ok     pvp__expert-medium__s0 (3 s)", done=True)
    shown.note("  FAILED agsa__expert-medium__s0: boom", failed=True)
    shown.update({})
    shown.close()
    assert (shown.done, shown.failed) == (2, 1)
    assert "FAILED agsa__expert-medium__s0: boom" in capsys.readouterr().out


def test_shipped_code_reads_a_protocol_inside_the_project_from_its_copy():
    from app.core.grid.ray_grid import ROOT, worker_settings

    inside = {**SETTINGS, "protocol": str(ROOT / "study_protocols" / "pilot.toml")}
    assert worker_settings(inside, GridConfig(ship_code=True))["protocol"] == "study_protocols/pilot.toml"
    assert worker_settings(inside, GridConfig())["protocol"] == inside["protocol"]  # same checkout everywhere
    outside = {**SETTINGS, "protocol": "/shared/p.toml"}
    assert worker_settings(outside, GridConfig(ship_code=True))["protocol"] == "/shared/p.toml"
