"""The old name of experiments/table1.py (Table 1's shape for every MuJoCo domain), kept for the commands in
docs/results/*/headline.toml and RESULTS.md that call it."""

from __future__ import annotations

import runpy
from pathlib import Path

if __name__ == "__main__":
    runpy.run_path(str(Path(__file__).with_name("table1.py")), run_name="__main__")
