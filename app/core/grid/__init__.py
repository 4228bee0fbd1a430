"""The comparison grid of ``main.py benchmark`` (paper Table 4): conditions x participants x seeds.

- ``cells.py``: the cells, their state (finished = a readable metrics.json), their execution as
  ``main.py simulate`` subprocesses, the settings pinned in grid.json, and the PID lock;
- ``aggregate.py``: run folders (metrics.json, learning_curve.csv) into rows, through agsa/table4.py;
- ``render.py``: table.md, table.csv and learning_curves.png, with the paper's reference numbers.

The command itself (flags, the order of work) is app/core/commands/benchmark.py.
"""
