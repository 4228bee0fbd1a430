"""How the grid runs on Ray: the one place its defaults live (``main.py benchmark`` flags read them)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class GridConfig:
    """Execution settings of one ``main.py benchmark`` run (what the cells compute is grid.json's)."""

    jobs: int | None = None
    """Cells at a time on a local Ray instance started for the grid (it gets ``jobs * cpus_per_cell``
    CPUs); None = the cores available. Ignored when joining a cluster, whose size decides."""
    cpus_per_cell: int = 1
    """CPUs Ray reserves for each cell (``num_cpus``); the cell's torch gets as many threads. One fits
    the paper's networks (256x256 MLPs, batch 256): a second thread buys little and halves the cells."""
    max_retries: int = 2
    """Times a cell whose worker process died (killed, out of memory, node lost) is started again;
    each retry resumes from the cell's last checkpoint. A Python error in a cell is not retried:
    the same seed fails the same way."""
    ray_address: str | None = None
    """A running Ray cluster to join (``--ray-address`` or ``RAY_ADDRESS``); None = start a local one."""
    ship_code: bool = False
    """Send the project folder to the cluster's nodes with the job (Ray ``runtime_env`` working_dir)
    instead of relying on the same checkout and venv at the same path on every node."""
    poll_seconds: float = 1.0
    """How often the driver looks at the cells (progress display, finished tasks)."""
    progress: bool = True
    """Show the live progress display (on a terminal; a log gets one line per finished cell)."""
