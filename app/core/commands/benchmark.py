"""``main.py benchmark``: the comparison grid of conditions x participants x seeds (paper Table 4).

    python main.py benchmark --protocol study_protocols/agsa_paper.toml \\
        --conditions agsa,pvp,rlif,ensemble-dagger,failure-prediction \\
        --participants expert-medium --seeds 0,1,2 --env-steps 20000 --out out/bench

Every cell is one ``main.py simulate`` subprocess writing into ``OUT/cells/<cond>__<participant>__s<seed>/``;
at most ``--jobs`` (default: the cores available) run at a time. The grid is resumable: a cell whose
``metrics.json`` exists and parses is not rerun, so an interrupted benchmark continues where it
stopped; with ``--checkpoint-every`` a cell that was interrupted mid-run resumes from its own
``checkpoint.pt``. ``OUT/grid.json`` pins the settings every cell shares (protocol, env steps, evaluation, ``--set``);
rerunning into the same folder with different settings is refused rather than mixing results.

Outputs, rewritten from all finished cells after every run:
- ``table.md`` and ``table.csv``: one row per condition and participant, in the shape of Table 4 --
  training: human involvement steps (attention rate), environment steps, total safety cost; testing on
  the held-out maps: episodic return, episodic safety cost, success rate; mean ± sample std (ddof = 1)
  over seeds, as agsa/table4.py computes every Table 4.
  Human involvement counts every step of a human-gated condition (the participant monitors all the
  time, as the paper counts PVP and RLIF at 1.0) and the participant's control steps otherwise.
- ``learning_curves.png``: per condition, test success rate, test return and attention rate against
  environment steps (each run's ``learning_curve.csv``; mean ± sample std over seeds).

The parts are in app/core/grid/ (cells, aggregation, rendering); this module is the command.
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from agsa.errors import UserError
from app.core import cli_args
from app.core.grid.aggregate import aggregate, load_curve
from app.core.grid.cells import (
    Cell,
    grid_settings,
    load_metrics,
    lock,
    parse_grid,
    pin_settings,
    run_cell,
    simulate_command,
    unfinished,
)
from app.core.grid.render import PAPER_TABLE4, write_outputs

__all__ = ["PAPER_TABLE4", "Cell", "add_arguments", "aggregate", "load_curve", "load_metrics", "parse_grid", "run",
           "simulate_command", "write_outputs"]

log = logging.getLogger("app.benchmark")

# The names these had when the grid was one module (tests and scripts use them).
_grid_settings = grid_settings
_pin_settings = pin_settings
_lock = lock


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--protocol", required=True, help="study protocol TOML (maps, conditions' settings)")
    p.add_argument("--conditions", required=True, help="comma-separated condition names, e.g. agsa,pvp,rlif")
    p.add_argument("--participants", default="expert-medium", help="comma-separated simulated participant profiles")
    p.add_argument("--seeds", default="0,1,2", help="comma-separated seeds (one run per seed)")
    p.add_argument("--env-steps", type=cli_args.block_steps, required=True, help="environment steps per run (paper: 20000)")
    p.add_argument("--test-episodes", type=cli_args.episodes, default=None, help="test episodes per run (default: the protocol's)")
    p.add_argument("--eval-every", type=cli_args.steps_or_zero, default=None, help="env steps between learning-curve evaluations")
    p.add_argument("--eval-episodes", type=cli_args.episodes, default=None, help="test episodes per learning-curve evaluation")
    p.add_argument("--checkpoint-every", type=cli_args.steps_or_zero, default=None,
                   help="env steps between cell checkpoints; an interrupted cell then resumes from its checkpoint.pt")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="AGSAConfig override passed to every cell's simulate, e.g. schedule.updates_per_step=0.5 (repeatable)")
    p.add_argument("--jobs", type=cli_args.int_in(1, 256), default=None, help="parallel runs (default: the cores available)")
    p.add_argument("--out", required=True, type=Path, help="output folder (resumable)")
    p.add_argument("--dry-run", action="store_true", help="list the cells and their state, run nothing")


def run(args: argparse.Namespace) -> int:
    cells = parse_grid(args)
    settings = grid_settings(args)
    if not Path(settings["protocol"]).exists():
        raise UserError(f"--protocol: file not found: {args.protocol}")
    out: Path = args.out
    todo = unfinished(out, cells)
    print(f"benchmark: {len(cells)} cells, {len(cells) - len(todo)} already finished, {len(todo)} to run")
    if args.dry_run:
        for c in cells:
            print(f"  {'todo' if c in todo else 'done'}  {c.key}")
        return 0
    pin_settings(out, settings)
    # Each cell's folder is claimed for its run (run.json) before its log is written there: simulate
    # refuses a non-empty --out holding anything but the same run.
    from app.core.commands.simulate import claim_out, run_identity

    base = run_identity(Path(settings["protocol"]), "", "", 0)
    for c in todo:
        claim_out(out / "cells" / c.key, {**base, "condition": c.condition, "participant": c.participant,
                                           "seed": c.seed}, resuming=True)
    jobs = max(1, min(args.jobs or os.cpu_count() or 1, len(todo) or 1))
    failed: list[Cell] = []
    with lock(out), ThreadPoolExecutor(max_workers=jobs) as pool:
        for cell, ok, secs in pool.map(lambda c: run_cell(c, settings, out), todo):
            status = "ok" if ok else "FAILED"
            print(f"  {status:6s} {cell.key} ({secs:.0f} s)", flush=True)
            if not ok:
                failed.append(cell)
    write_outputs(out, cells)
    print(f"wrote {out / 'table.md'}, {out / 'table.csv'}, {out / 'learning_curves.png'}")
    if failed:
        print(f"{len(failed)} cell(s) failed; see their log.txt: " + ", ".join(c.key for c in failed), file=sys.stderr)
        return 1
    return 0
