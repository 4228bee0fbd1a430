"""The comparison grid through Ray against the pool it replaced: wall time and Ray's overhead per cell.

    PYTHONPATH=. .venv/bin/python benchmarks/bench_grid_ray.py [--env-steps 300] [--jobs 2] [--out DIR]

The same 4 cells (agsa, pvp x seeds 0, 1; short episodes, horizon 40; one test episode) run twice
in this one process, in turn:

- **ray**: ``run_grid`` (app/core/grid/ray_grid.py), what ``main.py benchmark`` runs: a local Ray
  started for the grid with ``--jobs`` CPUs, a task per cell in a fresh worker process;
- **pool**: the pool ``main.py benchmark`` had before Ray, kept here only as the baseline
  (``old_pool``: a thread per slot, each cell a ``main.py simulate`` subprocess).

Both run each cell's simulate with the same arguments (``simulate_argv``), into separate folders.
Per cell, ``metrics.json``'s ``wall_seconds`` is the time inside the run itself (agsa/runner.py);
everything else a slot spends on a cell is the executor's overhead:

- ray: scheduling + worker start (task submitted -> worker running, first wave only, where no
  earlier cell holds the slot), the worker's imports and set-up (worker running -> run started),
  and the result's way back (run ended -> driver has it); plus once per grid: ``ray.init`` and
  ``ray.shutdown``;
- pool: process start, imports and exit (subprocess wall - run wall).

Not a test: the figures go into BENCHMARKS.md. The machine's other load counts in both paths alike
only if it stays steady during the run; the order (ray first) is printed with the numbers.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from statistics import mean

from app.core.commands.simulate import claim_out, run_argv, run_identity
from app.core.grid.cells import MAIN, Cell, cell_dir, load_metrics, pin_settings, simulate_command
from app.core.grid.config import GridConfig
from app.core.grid.ray_grid import run_grid

ROOT = MAIN.parent
CELLS = [Cell(c, "expert-medium", s) for s in (0, 1) for c in ("agsa", "pvp")]


def tiny_protocol(folder: Path) -> Path:
    text = (ROOT / "study_protocols" / "agsa_paper.toml").read_text().replace("horizon = 1000", "horizon = 40")
    path = folder / "tiny.toml"
    path.write_text(text)
    return path


def settings_for(protocol: Path, env_steps: int) -> dict:
    return {"protocol": str(protocol), "env_steps": env_steps, "test_episodes": 1, "eval_every": 0,
            "eval_episodes": None, "set": [], "checkpoint_every": None}


def prepare(out: Path, settings: dict) -> None:
    """What ``main.py benchmark`` does before running cells: pin the settings, claim every folder."""
    pin_settings(out, settings)
    base = run_identity(Path(settings["protocol"]), "", "", 0)
    for c in CELLS:
        claim_out(cell_dir(out, c), {**base, "condition": c.condition, "participant": c.participant, "seed": c.seed})


def old_pool(out: Path, settings: dict, jobs: int) -> dict[str, float]:
    """The pre-Ray executor of ``main.py benchmark`` (its ``run_cell`` and thread pool), for the baseline.

    Returns each cell's subprocess wall time.
    """
    env = dict(os.environ, OMP_NUM_THREADS="1", MKL_NUM_THREADS="1", PYTHONPATH=str(ROOT))

    def run_cell(cell: Cell) -> tuple[str, float]:
        folder = cell_dir(out, cell)
        cmd = simulate_command(cell, settings, folder)
        t0 = time.monotonic()
        with (folder / "log.txt").open("a") as fh:
            rc = subprocess.call(cmd, stdout=fh, stderr=subprocess.STDOUT, env=env, cwd=ROOT)
        if rc != 0 or load_metrics(folder) is None:
            raise RuntimeError(f"{cell.key} failed (rc {rc}); see {folder / 'log.txt'}")
        return cell.key, time.monotonic() - t0

    with ThreadPoolExecutor(max_workers=jobs) as pool:
        return dict(pool.map(run_cell, CELLS))


def run_walls(out: Path) -> dict[str, float]:
    return {c.key: float(load_metrics(cell_dir(out, c))["wall_seconds"]) for c in CELLS}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--env-steps", type=int, default=300)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--out", type=Path, default=None, help="keep the run folders here (default: a temp folder)")
    a = ap.parse_args()
    base = a.out or Path(tempfile.mkdtemp(prefix="bench_grid_"))
    base.mkdir(parents=True, exist_ok=True)
    settings = settings_for(tiny_protocol(base), a.env_steps)

    ray_out = base / "ray"
    prepare(ray_out, settings)
    t0 = time.monotonic()
    res = run_grid(CELLS, settings, ray_out, GridConfig(jobs=a.jobs, progress=False), run_argv)
    ray_wall = time.monotonic() - t0
    assert not res.failed and len(res.finished) == len(CELLS), res.failed

    pool_out = base / "pool"
    prepare(pool_out, settings)
    t0 = time.monotonic()
    pool_cells = old_pool(pool_out, settings, a.jobs)
    pool_wall = time.monotonic() - t0

    ray_runs, pool_runs = run_walls(ray_out), run_walls(pool_out)
    t = res.timings
    first_wave = [k for k, v in sorted(t.cells.items(), key=lambda kv: kv[1]["worker_started"])][: a.jobs]
    sched = [t.cells[k]["worker_started"] - t.cells[k]["submitted"] for k in first_wave]
    setup = [t.cells[k]["worker_seconds"] - ray_runs[k] for k in t.cells]
    back = [t.cells[k]["seen"] - (t.cells[k]["worker_started"] + t.cells[k]["worker_seconds"]) for k in t.cells]
    pool_over = [pool_cells[k] - pool_runs[k] for k in pool_cells]
    slot = {name: (wall * a.jobs - sum(runs.values())) / len(CELLS)
            for name, wall, runs in (("ray", ray_wall, ray_runs), ("pool", pool_wall, pool_runs))}
    per_cell_ray = mean(sched) + mean(setup) + mean(back)
    per_grid_ray = t.start_seconds + t.stop_seconds
    extra_per_cell = per_cell_ray - mean(pool_over)
    report = {
        "cells": len(CELLS), "env_steps": a.env_steps, "jobs": a.jobs, "order": "ray, then pool",
        "ray_wall_s": round(ray_wall, 2), "pool_wall_s": round(pool_wall, 2), "ratio_ray_over_pool": round(ray_wall / pool_wall, 3),
        "run_wall_mean_s": {"ray": round(mean(ray_runs.values()), 2), "pool": round(mean(pool_runs.values()), 2)},
        "ray_init_s": round(t.start_seconds, 2), "ray_shutdown_s": round(t.stop_seconds, 2),
        "ray_sched_and_worker_start_s": round(mean(sched), 2), "ray_worker_setup_s": round(mean(setup), 2),
        "ray_result_back_s": round(mean(back), 2), "ray_per_cell_overhead_s": round(per_cell_ray, 2),
        "pool_per_cell_overhead_s": round(mean(pool_over), 2),
        "slot_seconds_not_in_run_per_cell": {k: round(v, 2) for k, v in slot.items()},
    }
    # Projection, not a measurement: the fixed costs measured above, over a 5-minute run, with the
    # grid's fixed cost (init + shutdown) shared by the cells of one slot (4 cells / jobs here).
    for minutes in (5, 20):
        run_s = 60.0 * minutes
        cells_per_slot = len(CELLS) / a.jobs
        ray_share = (per_cell_ray + per_grid_ray / cells_per_slot) / run_s
        report[f"projected_ray_overhead_{minutes}min_cells_pct"] = round(100 * ray_share, 2)
        report[f"projected_ray_minus_pool_{minutes}min_cells_pct"] = round(
            100 * (extra_per_cell + per_grid_ray / cells_per_slot) / run_s, 2)
    print(json.dumps(report, indent=2))
    (base / "bench_grid_ray.json").write_text(json.dumps(report, indent=2) + "\n")
    print(f"run folders and bench_grid_ray.json in {base}")


if __name__ == "__main__":
    main()
