"""Publish a grid's finished cells as they end: their small files under docs/results/, so a machine that is gone
does not take them along (the fifteenth session lost 17 cells that way).

For every GRID_ROOT/<grid>/cells/<cell>/ whose metrics.json exists and parses (the grid's own test of "finished",
app/core/grid/cells.py), copies its SMALL_FILES (run.json, metrics.json, learning_curve.csv, train_log.csv) to
DEST/<grid>/cells/<cell>/, and the grid's grid.json to DEST/<grid>/, so experiments/combine_grids.py can read DEST's
folders as grids. Checkpoints, takeover logs and test episodes stay behind (they are large, or rebuilt by a rerun).
A cell already in DEST, or in a folder given with --except-in (cells published elsewhere), is left alone; rerun it
as often as you like.

    PYTHONPATH=. .venv/bin/python experiments/publish_grid.py /work/grid docs/results/table4-grid \\
        [--except-in docs/results/table4-pvp-ref/cells]
"""

from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path

from app.core.grid.cells import SMALL_FILES, load_metrics


def publish(root: Path, dest: Path, except_in: list[Path]) -> list[str]:
    """Copy the finished cells not yet published; returns their '<grid>/<cell>' names."""
    done: list[str] = []
    grids: set[Path] = set()
    for cell in sorted(root.glob("*/cells/*")):
        grid = cell.parent.parent
        if not cell.is_dir() or load_metrics(cell) is None:
            continue
        if any((other / cell.name / "metrics.json").exists() for other in except_in):
            continue
        target = dest / grid.name / "cells" / cell.name
        if (target / "metrics.json").exists():
            continue
        target.mkdir(parents=True, exist_ok=True)
        for name in SMALL_FILES:
            if (cell / name).exists():
                shutil.copy2(cell / name, target / name)
        done.append(f"{grid.name}/{cell.name}")
        grids.add(grid)
    for grid in grids:  # once per grid with a new cell (a grid rerun with other settings must not keep the old)
        if (grid / "grid.json").exists():
            shutil.copy2(grid / "grid.json", dest / grid.name / "grid.json")
    return done


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("root", type=Path, help="the folder holding the grid folders (run_table4_grid.sh's OUTDIR)")
    ap.add_argument("dest", type=Path)
    ap.add_argument("--except-in", type=Path, action="append", default=[],
                    help="a folder of cells published elsewhere: those are not copied again")
    args = ap.parse_args()
    if not args.root.is_dir():
        print(f"no such folder: {args.root}", file=sys.stderr)
        return 2
    for name in publish(args.root, args.dest, args.except_in):
        print(f"published {name}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
