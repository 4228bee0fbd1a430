"""The grid's study database, written only by the driver process.

Cells run ``simulate --db none``: on a cluster they run on other nodes, and SQLite on a network file
system is unsafe (its locks do not hold there). The driver records each finished cell from its
metrics.json as ``simulate`` records a run (a simulated participant, one session, one block with
the final evaluation and the checkpoint), without the per-step events: those stay in the cell's
train_log.csv and takeovers.csv. ``database.json`` in the cell's folder says where it was recorded,
so a cell is recorded once, and a cell that finished while the driver was gone is recorded on the
next run.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Any

from app.core.grid.cells import Cell, cell_dir, load_metrics

log = logging.getLogger("app.grid")

TEST_KEYS = ("episodes", "episodic_return", "episodic_return_std", "episodic_cost", "episodic_cost_std",
             "success_rate", "route_completion")
"""The final evaluation's fields the database's evaluation row is made of (app.core.recorder.close_record)."""

RECORD_FILE = "database.json"
"""In a finished cell's folder: the database, participant, session and block it was recorded as."""


def unrecorded(out: Path, cells: list[Cell], db: Path) -> list[Cell]:
    """Finished cells not yet recorded in ``db``."""
    todo = []
    for c in cells:
        folder = cell_dir(out, c)
        if load_metrics(folder) is None:
            continue
        try:
            there = json.loads((folder / RECORD_FILE).read_text())
        except (FileNotFoundError, json.JSONDecodeError):
            there = {}
        if there.get("path") != str(db.resolve()):
            todo.append(c)
    return todo


def record_cells(db: Path, out: Path, cells: list[Cell], protocol: Path) -> list[dict[str, Any]]:
    """Record these finished cells in ``db``; returns what each was recorded as."""
    from app.core.recorder import close_record, open_record
    from app.core.storage import StudyStore

    if not cells:
        return []
    done = []
    store = StudyStore(db)
    try:
        for c in cells:
            folder = cell_dir(out, c)
            m = load_metrics(folder)
            if m is None:
                continue
            missing = [k for k in ("condition", "participant", "seed", "env_steps", "train") if k not in m]
            missing += [f"test.{k}" for k in TEST_KEYS if k not in m.get("test", {})]
            if missing:  # not written by simulate (by hand, or an old version): it is in the table, not the database
                log.warning("%s: metrics.json lacks %s; not recorded in %s", c.key, ", ".join(missing), db)
                continue
            # metrics.json names the registry's method (a protocol's own condition runs one of them).
            ids = open_record(store, m["condition"], m["participant"], m["seed"], m["env_steps"], protocol,
                              author="benchmark")
            close_record(store, ids, m, folder / "checkpoint.pt")
            entry = {"path": str(db.resolve()), "cell": c.key, **ids}
            (folder / RECORD_FILE).write_text(json.dumps(entry, indent=2) + "\n")
            done.append(entry)
    finally:
        store.close()
    return done
