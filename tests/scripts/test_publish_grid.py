"""experiments/publish_grid.py: a grid's finished cells' small files land under DEST as they end (not the unfinished,
not those published elsewhere, not twice), and DEST's folders read as grids for combine_grids.py."""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

from tests.scripts import ROOT, load_script

pg = load_script("experiments/publish_grid.py")
cg = load_script("experiments/combine_grids.py")

PUBLISHED = ROOT / "docs/results/table4-grid/table4-20k"
"""Cells of the real grid, published by this script's first use (their run.json, metrics.json, curves)."""


def _grid(root: Path) -> Path:
    grid = root / "table4-20k"
    for name in ("rlif__expert-medium__s0", "bcva__expert-medium__s0", "agsa__expert-medium__s0"):
        shutil.copytree(PUBLISHED / "cells" / name, grid / "cells" / name)
    shutil.copy2(PUBLISHED / "grid.json", grid / "grid.json")
    (grid / "cells" / "rlif__expert-medium__s0" / "checkpoint.pt").write_bytes(b"\0" * 1000)  # stays behind
    running = grid / "cells" / "agsa__expert-medium__s1"
    running.mkdir()
    (running / "metrics.json").write_text('{"condition": "ag')  # being written: not finished
    (running / "progress.json").write_text(json.dumps({"env_step": 9083, "env_steps": 20000}))
    return grid


def test_finished_cells_are_published_once_and_read_as_a_grid(tmp_path: Path, monkeypatch) -> None:
    root, dest, elsewhere = tmp_path / "grid", tmp_path / "docs", tmp_path / "elsewhere"
    _grid(root)
    shutil.copytree(PUBLISHED / "cells" / "agsa__expert-medium__s0", elsewhere / "agsa__expert-medium__s0")
    first = pg.publish(root, dest, [elsewhere])
    assert first == ["table4-20k/bcva__expert-medium__s0", "table4-20k/rlif__expert-medium__s0"]
    cell = dest / "table4-20k" / "cells" / "rlif__expert-medium__s0"
    assert sorted(p.name for p in cell.iterdir()) == sorted(pg.SMALL_FILES)
    assert (cell / "metrics.json").read_bytes() == (PUBLISHED / "cells" / cell.name / "metrics.json").read_bytes()
    assert not (dest / "table4-20k" / "cells" / "agsa__expert-medium__s1").exists()
    assert pg.publish(root, dest, [elsewhere]) == []  # nothing new: nothing copied again

    (root / "table4-20k" / "cells" / "agsa__expert-medium__s1" / "metrics.json").write_text(
        (PUBLISHED / "cells" / "agsa__expert-medium__s0" / "metrics.json").read_text())  # the cell has ended
    assert pg.publish(root, dest, [elsewhere]) == ["table4-20k/agsa__expert-medium__s1"]

    monkeypatch.setattr(sys, "argv", ["combine_grids.py", str(tmp_path / "combined"), str(dest / "table4-20k")])
    assert cg.main() == 0
    table = (tmp_path / "combined" / "table.md").read_text()
    assert "bcva" in table and "rlif" in table


def test_a_missing_root_is_one_line_and_exit_2(tmp_path: Path, monkeypatch, capsys) -> None:
    monkeypatch.setattr(sys, "argv", ["publish_grid.py", str(tmp_path / "nope"), str(tmp_path / "dest")])
    assert pg.main() == 2
    assert capsys.readouterr().err.strip() == f"no such folder: {tmp_path / 'nope'}"
