"""The comparison grid of ``main.py benchmark`` (paper Table 4): conditions x participants x seeds.

- ``cells.py``: the cells, their state (finished = a readable metrics.json), the ``main.py simulate``
  arguments of each, the settings pinned in grid.json, and the PID lock;
- ``config.py``: ``GridConfig``, how the grid runs (CPUs per cell, retries, cluster) with its defaults;
- ``ray_grid.py``: the cells as Ray tasks on a local Ray or a cluster (the only module importing Ray);
  ``worker.py``: one cell inside its Ray worker process; ``progress.py``: the one progress display;
- ``record.py``: the study database, written by the driver only;
- ``aggregate.py``: run folders (metrics.json, learning_curve.csv) into rows, through agsa/table4.py;
- ``render.py``: table.md, table.csv and learning_curves.png, with the paper's reference numbers.

The command itself (flags, the order of work) is app/core/commands/benchmark.py.
"""
