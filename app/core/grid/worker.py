"""One cell, run inside the Ray worker process that Ray started for it (app/core/grid/ray_grid.py).

The cell is ``main.py simulate`` called in-process rather than as a child process: the Ray task is
declared with ``max_calls=1``, so every cell (and every retry) gets a fresh worker process, which
MetaDrive needs (its engine is a process-wide singleton), and the worker *is* the cell, so a worker
that dies takes the cell with it (no orphaned simulator) and Ray's retry starts it again. This
module imports no Ray: it is the plain function the task runs.
"""

from __future__ import annotations

import json
import logging
import os
import socket
import sys
import time
import traceback
from collections.abc import Callable
from pathlib import Path
from typing import Any

from app.core.grid.cells import WORKER_FILE, Cell, cell_dir, load_metrics, simulate_argv


def run_cell(cell: Cell, settings: dict[str, Any], out: str, torch_threads: int,
             simulate: Callable[[list[str]], None]) -> dict[str, Any]:
    """Run one cell to its metrics.json; returns a short summary for the driver.

    ``simulate`` is ``main.py simulate`` in-process (app.core.commands.simulate.run_argv; passed in,
    as the grid sits below the commands). Everything the cell prints (ours and the simulator's C++
    logging) goes to the cell's log.txt, so the driver's terminal holds only the grid's display.
    Raises if the cell did not finish.
    """
    folder = cell_dir(Path(out), cell)
    folder.mkdir(parents=True, exist_ok=True)
    # Before anything slow: the driver shows the cell as running from here, and this pid is the
    # one to kill to test a lost worker (tests/app/grid/test_ray_grid.py).
    info = {"pid": os.getpid(), "host": socket.gethostname(), "started": time.time(), "niceness": os.nice(0)}
    tmp = folder / f".{WORKER_FILE}.tmp"
    tmp.write_text(json.dumps(info))
    os.replace(tmp, folder / WORKER_FILE)
    argv = simulate_argv(cell, settings, folder)
    log_fh = (folder / "log.txt").open("a", buffering=1)
    log_fh.write(f"$ main.py simulate {' '.join(argv)}  # Ray worker pid {info['pid']} on {info['host']}\n")
    sys.stdout.flush()
    sys.stderr.flush()
    # File descriptors, not sys.stdout: MetaDrive's engine writes to fd 1/2 directly. This process
    # runs nothing else (max_calls=1), so taking them over is safe.
    os.dup2(log_fh.fileno(), 1)
    os.dup2(log_fh.fileno(), 2)
    os.environ.update(OMP_NUM_THREADS=str(torch_threads), MKL_NUM_THREADS=str(torch_threads))
    t0 = time.monotonic()
    try:
        # As main.py sets logging up, onto this worker's stderr (the cell's log.txt).
        logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s", force=True)
        simulate([*argv, "--torch-threads", str(torch_threads)])
    except BaseException:
        traceback.print_exc()
        sys.stderr.flush()
        raise
    if load_metrics(folder) is None:
        raise RuntimeError(f"{cell.key}: simulate returned without a readable metrics.json")
    return {"cell": cell.key, "seconds": time.monotonic() - t0, **info}

