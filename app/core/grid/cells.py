"""The grid's cells: what they are, whether they have finished, and the ``main.py simulate`` each one is.

Every cell is one ``main.py simulate`` run writing into ``OUT/cells/<cond>__<participant>__s<seed>/``
(run in a Ray worker process of its own: app/core/grid/ray_grid.py).
A cell whose ``metrics.json`` exists and parses has finished and is not rerun; with
``--checkpoint-every`` a cell interrupted mid-run resumes from its own ``checkpoint.pt``.
``OUT/grid.json`` pins the settings every cell shares; ``OUT/benchmark.lock`` holds the PID of the
one benchmark working in the folder.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from agsa.config import STORED_OVERRIDES_VERSION, ConfigError, flat_overrides
from agsa.errors import UserError
from app.core import cli_args
from app.core.processes import pid_alive

MAIN = Path(__file__).resolve().parents[3] / "main.py"
PROGRESS_FILE = "progress.json"
"""In a running cell's folder: its env steps so far (agsa/runner.py writes it, the grid display reads it)."""
WORKER_FILE = "worker.json"
"""In a cell's folder: pid, host and start time of the process running its current attempt."""
FAILED_FILE = "failed.json"
"""In a cell's folder: the error of its last attempt, when the grid gave up on it (shown in table.md)."""
SMALL_FILES = ("run.json", "metrics.json", "learning_curve.csv", "train_log.csv")
"""A finished run's (or cell's) small files: what is published under docs/results/ (experiments/publish_grid.py,
reference_curves.py); checkpoints, takeover logs and test episodes stay behind."""


@dataclass(frozen=True)
class Cell:
    """One run of the grid: a condition, a simulated participant, a seed."""

    condition: str
    participant: str
    seed: int

    @property
    def key(self) -> str:
        """The cell's folder name under ``OUT/cells/``."""
        return f"{self.condition}__{self.participant}__s{self.seed}"


def cell_dir(out: Path, cell: Cell) -> Path:
    return out / "cells" / cell.key


def _split(text: str, what: str) -> list[str]:
    items = [x.strip() for x in text.split(",") if x.strip()]
    if not items:
        raise UserError(f"--{what} is empty")
    if len(set(items)) != len(items):
        raise UserError(f"--{what} lists a value twice: {text}")
    return items


def parse_grid(args: argparse.Namespace) -> list[Cell]:
    """The cells of the grid, after checking every name the user gave."""
    from agsa.conditions import condition_names
    from agsa.participants.simulated import load_profiles

    conditions = _split(args.conditions, "conditions")
    # A protocol's own conditions (e.g. agsa-budget, a method with overrides) are cells too:
    # `simulate` resolves them against the same protocol.
    known = [*condition_names(), *(n for n in _protocol_conditions(args.protocol) if n not in condition_names())]
    bad = [c for c in conditions if c not in known]
    if bad:
        raise UserError(f"--conditions: unknown condition(s) {', '.join(bad)}; known: {', '.join(known)}")
    participants = [p.removeprefix("sim:") for p in _split(args.participants, "profiles")]
    profiles = load_profiles()
    bad = [p for p in participants if p not in profiles]
    if bad:
        raise UserError(f"--profiles: unknown profile(s) {', '.join(bad)}; known: {', '.join(sorted(profiles))}")
    try:
        seeds = [int(s) for s in _split(args.seeds, "seeds")]
    except ValueError:
        raise UserError(f"--seeds must be comma-separated integers, got '{cli_args.shorten(args.seeds)}'") from None
    bad_seeds = [s for s in seeds if not 0 <= s <= cli_args.MAX_SEED]
    if bad_seeds:
        raise UserError(f"--seeds must be from 0 to {cli_args.MAX_SEED}, got {bad_seeds[0]}")
    if args.env_steps < 1:
        raise UserError(f"--env-steps must be at least 1, got {args.env_steps}")
    # Seed-major: an interrupted grid has every condition at the first seed before any second seed.
    return [Cell(c, p, s) for s in seeds for c in conditions for p in participants]


def _protocol_conditions(protocol: str | Path) -> list[str]:
    """Condition names the protocol defines, or [] if it cannot be read (reported later)."""
    from app.core.protocol import load_protocol

    try:
        return list(load_protocol(Path(protocol)).conditions)
    except (UserError, OSError):
        return []


def grid_settings(args: argparse.Namespace, protocol_sha256: str | None = None) -> dict[str, Any]:
    """The settings every cell shares (what grid.json pins); ``protocol_sha256`` is the loaded protocol's
    (app/core/protocol.py ``Protocol.sha256``), which identifies it wherever the file lies."""
    return {
        "protocol": str(Path(args.protocol).resolve()),
        "protocol_sha256": protocol_sha256,
        "env_steps": int(args.env_steps),
        "test_episodes": args.test_episodes,
        "eval_every": args.eval_every,
        "eval_episodes": args.eval_episodes,
        "set": list(args.set),
        "set_version": STORED_OVERRIDES_VERSION,
        "checkpoint_every": args.checkpoint_every,
    }


def stored_sets(settings: dict[str, Any]) -> list[str]:
    """A grid.json's ``--set`` items in today's keys: a grid made before the grouped keys (no ``set_version``)
    may hold old ones (agsa/config.py LEGACY_KEYS), renamed here so the grid can still be resumed."""
    items = list(settings.get("set") or [])
    raw = {item.partition("=")[0]: item.partition("=")[2] for item in items}  # values stay as typed
    try:
        flat = flat_overrides(raw, legacy=(settings.get("set_version") or 1) < STORED_OVERRIDES_VERSION)
    except ConfigError as exc:
        raise UserError(f"grid.json: {exc}") from None
    return [f"{key}={value}" for key, value in flat.items()]


def _same_protocol(old: dict[str, Any], new: dict[str, Any]) -> bool:
    """The same protocol is the same file contents, wherever it lies: a grid is resumed from another worktree
    (another path) with an identical protocol. A grid.json from before the digest was kept compares with the
    file still at its path (hashed as ``Protocol.sha256`` hashes a protocol's bytes)."""
    if old.get("protocol") == new.get("protocol"):
        return True
    before = old.get("protocol_sha256")
    if before is None and old.get("protocol"):
        try:
            before = hashlib.sha256(Path(old["protocol"]).read_bytes()).hexdigest()
        except OSError:
            return False
    return before is not None and before == new.get("protocol_sha256")


def pin_settings(out: Path, settings: dict[str, Any]) -> None:
    """Refuse to mix results of different settings in one folder."""
    path = out / "grid.json"
    if path.exists():
        old = json.loads(path.read_text())
        old = {**old, "set": stored_sets(old), "set_version": settings.get("set_version")}
        # Empty and absent mean the same (a folder made before a setting existed).
        diff = {k: (old.get(k), v) for k, v in settings.items()
                if k not in ("protocol", "protocol_sha256") and (old.get(k) or None) != (v or None)}
        what = [f"{k}: {a!r} there, {b!r} now" for k, (a, b) in diff.items()]
        if not _same_protocol(old, settings):
            what.insert(0, f"protocol: {old.get('protocol')!r} there, {settings.get('protocol')!r} now, "
                           "not the same file contents")
        if what:
            raise UserError(f"{path} was made with other settings ({'; '.join(what)}); use another --out")
        return
    out.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(settings, indent=2) + "\n")


def load_settings(out: Path) -> dict[str, Any] | None:
    """The settings grid.json pinned, or None before the first run."""
    path = out / "grid.json"
    return json.loads(path.read_text()) if path.exists() else None


@contextmanager
def lock(out: Path) -> Iterator[None]:
    """One benchmark per folder: a second one would run the same unfinished cells twice."""
    path = out / "benchmark.lock"
    pid = path.read_text().strip() if path.exists() else ""
    if pid.isdigit() and not pid_alive(int(pid)):
        path.unlink(missing_ok=True)  # left behind by a benchmark that was killed
    try:
        fd = os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
    except FileExistsError:
        raise UserError(
            f"{out} is in use by another benchmark (pid {pid or '?'}); remove {path} if it is not running"
        ) from None
    with os.fdopen(fd, "w") as fh:
        fh.write(str(os.getpid()))
    try:
        yield
    finally:
        path.unlink(missing_ok=True)


def load_metrics(cell_dir: Path) -> dict[str, Any] | None:
    """A finished cell's metrics, or None if the cell has not finished (missing or partial file)."""
    path = cell_dir / "metrics.json"
    try:
        return json.loads(path.read_text())
    except (FileNotFoundError, json.JSONDecodeError):
        return None


def unfinished(out: Path, cells: list[Cell]) -> list[Cell]:
    """The cells still to run."""
    return [c for c in cells if load_metrics(cell_dir(out, c)) is None]


def simulate_argv(cell: Cell, settings: dict[str, Any], cell_dir: Path) -> list[str]:
    """The arguments of one cell's ``main.py simulate`` (after ``simulate``), decided when the cell starts.

    Whether to ``--resume`` is read from the folder at that moment, so a cell retried after its
    worker died continues from the checkpoint that worker left. The cell writes no study database
    (``--db none``): the grid's driver records finished cells (app/core/grid/record.py).
    """
    argv = [
        "--protocol", settings["protocol"],
        "--condition", cell.condition,
        "--profile", cell.participant,
        "--seed", str(cell.seed),
        "--env-steps", str(settings["env_steps"]),
        "--out", str(cell_dir),
        "--no-progress",
        "--db", "none",
        "--progress-file", str(cell_dir / PROGRESS_FILE),
        # The participant alone scores the same under every condition: once per participant x seed.
        "--participant-alone-cache", str(cell_dir.parent.parent / "participant_alone" / f"{cell.participant}__s{cell.seed}.json"),
    ]
    if settings["test_episodes"] is not None:
        argv += ["--test-episodes", str(settings["test_episodes"])]
    if settings["eval_every"] is not None:
        argv += ["--eval-every", str(settings["eval_every"])]
    if settings["eval_episodes"] is not None:
        argv += ["--eval-episodes", str(settings["eval_episodes"])]
    for item in settings.get("set", []):
        argv += ["--set", item]
    if settings.get("checkpoint_every"):
        argv += ["--checkpoint-every", str(settings["checkpoint_every"])]
        # An interrupted cell continues from its last checkpoint instead of starting over.
        if (cell_dir / "checkpoint.pt").exists():
            argv += ["--resume", str(cell_dir / "checkpoint.pt")]
    return argv


def simulate_command(cell: Cell, settings: dict[str, Any], cell_dir: Path) -> list[str]:
    """The whole ``main.py simulate`` command line of one cell (to run it by hand, as its log.txt shows)."""
    return [sys.executable, str(MAIN), "simulate", *simulate_argv(cell, settings, cell_dir)]


def load_failure(cell_dir: Path) -> dict[str, Any] | None:
    """Why the cell's last run failed (written by the driver), or None."""
    try:
        return json.loads((cell_dir / FAILED_FILE).read_text())
    except (FileNotFoundError, json.JSONDecodeError):
        return None
