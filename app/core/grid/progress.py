"""The grid's one progress display: cells done / running / failed, and a bar per running cell.

A running cell's env steps come from its ``progress.json`` (agsa/runner.py rewrites it about once
a second in the cell's folder under ``--out``, which every node sees), so the display works the
same for cells on this machine and on other nodes. The time left of a cell is tqdm's: the steps
since the display first saw the cell over the time since, applied to the steps still to go.
On a terminal the bars redraw in place; in a log (no terminal) only one line per finished or
failed cell is written.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

from tqdm import tqdm

from app.core.grid.cells import PROGRESS_FILE


def read_steps(folder: Path) -> tuple[int, int] | None:
    """(env steps done, env steps of the run) of a running cell, or None before its first report."""
    try:
        p = json.loads((folder / PROGRESS_FILE).read_text())
        return int(p["env_step"]), int(p["env_steps"])
    except (FileNotFoundError, json.JSONDecodeError, KeyError, TypeError, ValueError):
        return None


STARTING = "{desc}: starting (worker up, simulator loading) {elapsed}"
"""A running cell's line before its first progress.json."""


class GridProgress:
    """Draws the grid's state; the driver calls ``update`` every poll and ``note`` per finished cell."""

    def __init__(self, total: int, done: int, enabled: bool = True) -> None:
        self.live = enabled and sys.stderr.isatty()
        self.total, self.done, self.failed = total, done, 0
        self._bars: dict[str, Any] = {}
        self._main = tqdm(total=total, initial=done, desc="cells", unit="cell", position=0, disable=not self.live,
                          dynamic_ncols=True, bar_format="{desc} |{bar}| {n_fmt}/{total_fmt} done{postfix}")
        self._refresh_main(0)

    def _refresh_main(self, running: int) -> None:
        self._main.set_postfix_str(f"running {running}, failed {self.failed}", refresh=False)
        self._main.n = self.done
        self._main.refresh()

    def update(self, running: dict[str, tuple[int, int] | None]) -> None:
        """``running``: cell key -> (env steps done, of) or None while it starts."""
        for key in [k for k in self._bars if k not in running]:
            self._bars.pop(key).close()
        for key, steps in running.items():
            bar = self._bars.get(key)
            if bar is None:
                used = {b.pos for b in self._bars.values()}
                pos = next(i for i in range(1, len(self._bars) + 2) if i not in used and -i not in used)
                # initial = the steps the cell already had (a resumed cell): the rate counts this run only.
                bar = tqdm(total=steps[1] if steps else None, initial=steps[0] if steps else 0, desc=key,
                           unit="step", position=pos, leave=False, disable=not self.live, dynamic_ncols=True,
                           bar_format=None if steps else STARTING)
                self._bars[key] = bar
            if steps is not None:
                if bar.total is None:  # first report of a cell that was starting: start its clock now
                    bar.bar_format = None
                    bar.reset(total=steps[1])
                    bar.initial = steps[0]
                bar.n = steps[0]
                bar.refresh()
        self._refresh_main(len(running))

    def note(self, line: str, *, done: bool = False, failed: bool = False) -> None:
        """A finished (or failed) cell: one line above the bars, and the counts."""
        self.done += done
        self.failed += failed
        if self.live:
            tqdm.write(line, file=sys.stdout)
        else:
            print(line, flush=True)

    def close(self) -> None:
        for bar in self._bars.values():
            bar.close()
        self._bars.clear()
        self._main.close()
