"""``main.py benchmark``: the comparison grid of conditions x participants x seeds (paper Table 4).

    python main.py benchmark --protocol study_protocols/agsa_paper.toml \\
        --conditions agsa,pvp,rlif,ensemble-dagger,failure-prediction \\
        --profiles expert-medium --seeds 0,1,2 --env-steps 20000 --out out/bench

Every cell is one ``main.py simulate`` run, a Ray task in a fresh worker process, writing into
``OUT/cells/<cond>__<participant>__s<seed>/`` (app/core/grid/ray_grid.py). Without ``--ray-address``
(or ``RAY_ADDRESS``) a local Ray is started for the grid with ``--jobs`` cells at a time (default: the
cores available); with one, the cells run on that cluster, and OUT must be a path every node sees.
The grid is resumable: a cell whose ``metrics.json`` exists and parses is not rerun, so an
interrupted benchmark continues where it stopped; with ``--checkpoint-every`` a cell that was
interrupted mid-run resumes from its own ``checkpoint.pt``, and so does a cell whose worker died
(retried up to ``--max-retries`` times). A cell that keeps failing is listed in table.md with its
error; the others go on. The study database (``--db``, default OUT/study.sqlite) is written by this
process only, one simulated participant per finished cell. ``OUT/grid.json`` pins the settings every cell shares (protocol, env steps, evaluation, ``--set``);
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
import sqlite3
import sys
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
    simulate_command,
    unfinished,
)
from app.core.grid.config import GridConfig
from app.core.grid.record import record_cells, unrecorded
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
    p.add_argument("--profiles", "--participants", dest="participants", default="expert-medium",
                   help="comma-separated simulated participant profiles (--participants is the old name, kept for one release)")
    p.add_argument("--seeds", default="0,1,2", help="comma-separated seeds (one run per seed)")
    p.add_argument("--env-steps", type=cli_args.block_steps, required=True, help="environment steps per run (paper: 20000)")
    p.add_argument("--test-episodes", type=cli_args.episodes, default=None, help="test episodes per run (default: the protocol's)")
    p.add_argument("--eval-every", type=cli_args.steps_or_zero, default=None, help="env steps between learning-curve evaluations")
    p.add_argument("--eval-episodes", type=cli_args.episodes, default=None, help="test episodes per learning-curve evaluation")
    p.add_argument("--checkpoint-every", type=cli_args.steps_or_zero, default=None,
                   help="env steps between cell checkpoints; an interrupted cell then resumes from its checkpoint.pt")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="AGSAConfig override passed to every cell's simulate, e.g. schedule.updates_per_step=0.5 (repeatable)")
    d = GridConfig()
    p.add_argument("--jobs", type=cli_args.int_in(1, 256), default=d.jobs,
                   help="cells at a time on the local Ray started for the grid (default: the cores available)")
    p.add_argument("--cpus-per-cell", type=cli_args.int_in(1, 256), default=d.cpus_per_cell,
                   help=f"CPUs Ray reserves per cell, and its torch threads (default {d.cpus_per_cell})")
    p.add_argument("--max-retries", type=cli_args.int_in(0, 100), default=d.max_retries,
                   help=f"restarts of a cell whose worker died, each from its last checkpoint (default {d.max_retries})")
    p.add_argument("--ray-address", default=d.ray_address,
                   help="join this Ray cluster (default: $RAY_ADDRESS, else start a local Ray)")
    p.add_argument("--ship-code", action="store_true",
                   help="send the project folder to the cluster's nodes (Ray runtime_env working_dir)")
    p.add_argument("--no-progress", action="store_true", help="no live progress display")
    p.add_argument("--db", type=Path, default=None,
                   help="study database the driver records finished cells in (default OUT/study.sqlite; 'none' to skip)")
    p.add_argument("--out", required=True, type=Path, help="output folder (resumable; on a cluster, on shared storage)")
    p.add_argument("--dry-run", action="store_true", help="list the cells and their state, run nothing")


def run(args: argparse.Namespace) -> int:
    from app.core.protocol import load_protocol

    if not Path(args.protocol).exists():
        raise UserError(f"--protocol: file not found: {args.protocol}")
    # Validated before anything is written, --dry-run too (issue 25: grid.json came first, and a dry run
    # accepted a malformed protocol); every cell's simulate would refuse it one by one.
    protocol_sha256 = load_protocol(args.protocol).sha256
    cells = parse_grid(args)
    settings = grid_settings(args, protocol_sha256)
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
    cfg = GridConfig(jobs=args.jobs, cpus_per_cell=args.cpus_per_cell, max_retries=args.max_retries,
                     ray_address=args.ray_address, ship_code=args.ship_code, progress=not args.no_progress)
    db = out / "study.sqlite" if args.db is None else (None if str(args.db).lower() == "none" else args.db)
    protocol = Path(settings["protocol"])

    def record(cells_done: list[Cell]) -> None:
        if db is None:
            return
        try:
            record_cells(db, out, cells_done, protocol)
        except (sqlite3.Error, OSError) as exc:
            # The cell's folder is the result; an unrecorded cell is recorded by the next run.
            log.error("could not record %s in %s: %s", ", ".join(c.key for c in cells_done), db, exc)

    from app.core.commands.simulate import run_argv
    from app.core.grid.ray_grid import run_grid

    with lock(out):
        if db is not None:
            # Created (or its schema upgraded, which logs) before the progress display draws; and the
            # cells that finished while no driver was there to record them.
            from app.core.storage import StudyStore

            StudyStore(db).close()
            record(unrecorded(out, cells, db))
        result = run_grid(todo, settings, out, cfg, run_argv, on_finished=lambda c: record([c]))
    write_outputs(out, cells)
    print(f"wrote {out / 'table.md'}, {out / 'table.csv'}, {out / 'learning_curves.png'}")
    if result.interrupted:
        print(("terminated (SIGTERM)" if result.terminated else "interrupted")
              + ": the cells still running were stopped; run the same command again to resume them", file=sys.stderr)
        return 143 if result.terminated else 130
    if result.failed:
        print(f"{len(result.failed)} cell(s) failed (table.md lists them; their log.txt has the details): "
              + ", ".join(c.key for c in result.failed), file=sys.stderr)
        return 1
    return 0
