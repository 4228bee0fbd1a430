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
  the held-out maps: episodic return, episodic safety cost, success rate; mean +- std over seeds.
  Human involvement counts every step of a human-gated condition (the participant monitors all the
  time, as the paper counts PVP and RLIF at 1.0) and the participant's control steps otherwise.
- ``learning_curves.png``: per condition, test success rate, test return and attention rate against
  environment steps (each run's ``learning_curve.csv``; mean +- std over seeds).
"""

from __future__ import annotations

import argparse
import csv
import json
import logging
import math
import os
import subprocess
import sys
import time
from collections.abc import Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from agsa.errors import UserError
from app.core import cli_args

log = logging.getLogger("app.benchmark")
MAIN = Path(__file__).resolve().parents[3] / "main.py"

# Table 4 of the paper (MetaDrive, real participants, 20K steps, 3 seeds): printed beside our numbers.
PAPER_TABLE4: dict[str, dict[str, str]] = {
    "bc": {"human": "30K (1.0)", "env": "-", "cost": "-", "ret": "113.32 ± 10.21", "tcost": "2.17 ± 0.65",
           "succ": "0.07 ± 0.02"},
    "ensemble-dagger": {"human": "17.3K (0.865)", "env": "20K", "cost": "55 ± 3.09", "ret": "38.44 ± 3.98",
                        "tcost": "8.38 ± 1.73", "succ": "0.00 ± 0.00"},
    "failure-prediction": {"human": "9.4K (0.47)", "env": "20K", "cost": "66 ± 5.72", "ret": "71.37 ± 15.24",
                           "tcost": "1.92 ± 0.34", "succ": "0.00 ± 0.00"},
    "pvp": {"human": "20K (1.0)", "env": "20K", "cost": "64 ± 2.05", "ret": "174.71 ± 8.41",
            "tcost": "6.05 ± 0.85", "succ": "0.17 ± 0.01"},
    "rlif": {"human": "20K (1.0)", "env": "20K", "cost": "63 ± 1.25", "ret": "169.54 ± 6.39",
             "tcost": "3.90 ± 1.22", "succ": "0.19 ± 0.02"},
    "agsa": {"human": "7.9K (0.395)", "env": "20K", "cost": "51 ± 2.94", "ret": "263.56 ± 8.22",
             "tcost": "5.78 ± 1.63", "succ": "0.40 ± 0.02"},
}

COLUMNS = [
    ("human_involvement_steps", "Human involvement steps"),
    ("attention_rate", "Attention rate"),
    ("env_steps", "Environment steps"),
    ("total_safety_cost", "Total safety cost"),
    ("test_return", "Test episodic return"),
    ("test_cost", "Test episodic safety cost"),
    ("test_success_rate", "Test success rate"),
]
EXTRA = ["test_route_completion", "participant_control_steps", "participant_alone_success_rate",
         "participant_alone_return"]
"""Also in table.csv: test route completion (not in Table 4; it separates methods that all fail), the
participant's own control steps, and the participant driving alone on the test maps."""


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
                   help="AGSAConfig override passed to every cell's simulate, e.g. updates_per_step=0.5 (repeatable)")
    p.add_argument("--jobs", type=cli_args.int_in(1, 256), default=None, help="parallel runs (default: the cores available)")
    p.add_argument("--out", required=True, type=Path, help="output folder (resumable)")
    p.add_argument("--dry-run", action="store_true", help="list the cells and their state, run nothing")


@dataclass(frozen=True)
class Cell:
    condition: str
    participant: str
    seed: int

    @property
    def key(self) -> str:
        return f"{self.condition}__{self.participant}__s{self.seed}"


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
    participants = [p.removeprefix("sim:") for p in _split(args.participants, "participants")]
    profiles = load_profiles()
    bad = [p for p in participants if p not in profiles]
    if bad:
        raise UserError(f"--participants: unknown profile(s) {', '.join(bad)}; known: {', '.join(sorted(profiles))}")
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


def _grid_settings(args: argparse.Namespace) -> dict[str, Any]:
    return {
        "protocol": str(Path(args.protocol).resolve()),
        "env_steps": int(args.env_steps),
        "test_episodes": args.test_episodes,
        "eval_every": args.eval_every,
        "eval_episodes": args.eval_episodes,
        "set": list(args.set),
        "checkpoint_every": args.checkpoint_every,
    }


def _pin_settings(out: Path, settings: dict[str, Any]) -> None:
    """Refuse to mix results of different settings in one folder."""
    path = out / "grid.json"
    if path.exists():
        old = json.loads(path.read_text())
        # Empty and absent mean the same (a folder made before a setting existed).
        diff = {k: (old.get(k), v) for k, v in settings.items() if (old.get(k) or None) != (v or None)}
        if diff:
            what = "; ".join(f"{k}: {a!r} there, {b!r} now" for k, (a, b) in diff.items())
            raise UserError(f"{path} was made with other settings ({what}); use another --out")
        return
    out.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(settings, indent=2) + "\n")


@contextmanager
def _lock(out: Path) -> Iterator[None]:
    """One benchmark per folder: a second one would run the same unfinished cells twice."""
    path = out / "benchmark.lock"
    pid = path.read_text().strip() if path.exists() else ""
    if pid.isdigit() and not _alive(int(pid)):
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


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def load_metrics(cell_dir: Path) -> dict[str, Any] | None:
    """A finished cell's metrics, or None if the cell has not finished (missing or partial file)."""
    path = cell_dir / "metrics.json"
    try:
        return json.loads(path.read_text())
    except (FileNotFoundError, json.JSONDecodeError):
        return None


def simulate_command(cell: Cell, settings: dict[str, Any], cell_dir: Path) -> list[str]:
    cmd = [
        sys.executable, str(MAIN), "simulate",
        "--protocol", settings["protocol"],
        "--condition", cell.condition,
        "--participant", cell.participant,
        "--seed", str(cell.seed),
        "--env-steps", str(settings["env_steps"]),
        "--out", str(cell_dir),
        "--no-progress",
        # The participant alone scores the same under every condition: once per participant x seed.
        "--participant-alone-cache", str(cell_dir.parent.parent / "participant_alone" / f"{cell.participant}__s{cell.seed}.json"),
    ]
    if settings["test_episodes"] is not None:
        cmd += ["--test-episodes", str(settings["test_episodes"])]
    if settings["eval_every"] is not None:
        cmd += ["--eval-every", str(settings["eval_every"])]
    if settings["eval_episodes"] is not None:
        cmd += ["--eval-episodes", str(settings["eval_episodes"])]
    for item in settings.get("set", []):
        cmd += ["--set", item]
    if settings.get("checkpoint_every"):
        cmd += ["--checkpoint-every", str(settings["checkpoint_every"])]
        # An interrupted cell continues from its last checkpoint instead of starting over.
        if (cell_dir / "checkpoint.pt").exists():
            cmd += ["--resume", str(cell_dir / "checkpoint.pt")]
    return cmd


def run_cell(cell: Cell, settings: dict[str, Any], out: Path) -> tuple[Cell, bool, float]:
    """One simulate subprocess; its output goes to the cell's log.txt. Returns (cell, ok, seconds)."""
    cell_dir = out / "cells" / cell.key
    cell_dir.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ, OMP_NUM_THREADS="1", MKL_NUM_THREADS="1", PYTHONPATH=str(MAIN.parent))
    t0 = time.monotonic()
    with (cell_dir / "log.txt").open("a") as fh:
        fh.write(f"$ {' '.join(simulate_command(cell, settings, cell_dir))}\n")
        fh.flush()
        rc = subprocess.call(
            simulate_command(cell, settings, cell_dir), stdout=fh, stderr=subprocess.STDOUT, env=env, cwd=MAIN.parent
        )
    ok = rc == 0 and load_metrics(cell_dir) is not None
    return cell, ok, time.monotonic() - t0


def run(args: argparse.Namespace) -> int:
    cells = parse_grid(args)
    settings = _grid_settings(args)
    if not Path(settings["protocol"]).exists():
        raise UserError(f"--protocol: file not found: {args.protocol}")
    out: Path = args.out
    todo = [c for c in cells if load_metrics(out / "cells" / c.key) is None]
    print(f"benchmark: {len(cells)} cells, {len(cells) - len(todo)} already finished, {len(todo)} to run")
    if args.dry_run:
        for c in cells:
            print(f"  {'todo' if c in todo else 'done'}  {c.key}")
        return 0
    _pin_settings(out, settings)
    # Each cell's folder is claimed for its run (run.json) before its log is written there: simulate
    # refuses a non-empty --out holding anything but the same run.
    from app.core.commands.simulate import claim_out, run_identity

    base = run_identity(Path(settings["protocol"]), "", "", 0)
    for c in todo:
        claim_out(out / "cells" / c.key, {**base, "condition": c.condition, "participant": c.participant,
                                           "seed": c.seed}, resuming=True)
    jobs = max(1, min(args.jobs or os.cpu_count() or 1, len(todo) or 1))
    failed: list[Cell] = []
    with _lock(out), ThreadPoolExecutor(max_workers=jobs) as pool:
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


# -- aggregation ------------------------------------------------------------------------------
def cell_row(m: dict[str, Any], human_gated: bool) -> dict[str, float]:
    """The Table 4 quantities of one run's metrics.json (agsa/runner.py)."""
    train, test = m.get("train", {}), m.get("test", {})
    env_steps = float(m.get("env_steps", 0))
    control = float(train.get("human_control_steps", 0))
    # The runner already counts monitoring for human-gated conditions; recompute if absent.
    involvement = float(train.get("human_involvement_steps", env_steps if human_gated else control))
    alone = m.get("participant_alone", {})
    return {
        "human_involvement_steps": involvement,
        "attention_rate": involvement / env_steps if env_steps else math.nan,
        "participant_control_steps": control,
        "env_steps": env_steps,
        "total_safety_cost": float(train.get("total_safety_cost", math.nan)),
        "test_return": float(test.get("episodic_return", math.nan)),
        "test_cost": float(test.get("episodic_cost", math.nan)),
        "test_success_rate": float(test.get("success_rate", math.nan)),
        "test_route_completion": float(test.get("route_completion", math.nan)),
        "participant_alone_success_rate": float(alone.get("success_rate", math.nan)),
        "participant_alone_return": float(alone.get("episodic_return", math.nan)),
    }


def _mean_std(xs: Sequence[float]) -> tuple[float, float]:
    vals = [x for x in xs if not math.isnan(x)]
    if not vals:
        return math.nan, math.nan
    mu = sum(vals) / len(vals)
    return mu, math.sqrt(sum((x - mu) ** 2 for x in vals) / len(vals))


def aggregate(out: Path, cells: list[Cell]) -> list[dict[str, Any]]:
    """One row per (condition, participant) over the seeds that finished."""
    from agsa.conditions import get_condition

    groups: dict[tuple[str, str], list[dict[str, float]]] = {}
    for c in cells:
        m = load_metrics(out / "cells" / c.key)
        if m is None:
            continue
        row = cell_row(m, get_condition(m.get("condition", c.condition)).human_gated)
        groups.setdefault((c.condition, c.participant), []).append(row)
    rows = []
    for (cond, part), runs in groups.items():
        row: dict[str, Any] = {"condition": cond, "participant": part, "seeds": len(runs)}
        for key in [*(k for k, _ in COLUMNS), *EXTRA]:
            row[key], row[key + "_std"] = _mean_std([r[key] for r in runs])
        rows.append(row)
    return rows


def _fmt(mu: float, sd: float, digits: int) -> str:
    if math.isnan(mu):
        return "-"
    return f"{mu:.{digits}f} ± {sd:.{digits}f}"


def _steps(x: float) -> str:
    return f"{x / 1000:.1f}K" if x >= 1000 else f"{x:.0f}"


def write_table_md(path: Path, rows: list[dict[str, Any]], settings: dict[str, Any] | None) -> None:
    head = (
        "| Method | Participant | Seeds | Human involvement steps (rate) | Environment steps | Total safety cost "
        "| Test episodic return | Test episodic safety cost | Test success rate | Test route completion* |"
    )
    lines = ["# Comparison benchmark (shape of the paper's Table 4)", ""]
    if settings:
        lines += [f"Protocol `{Path(settings['protocol']).name}`, {settings['env_steps']} environment steps per run; "
                  "mean ± std over seeds (population std).", ""]
    lines += ["## Measured", "", head, "|" + "---|" * 10]
    for r in rows:
        lines.append(
            f"| {r['condition']} | {r['participant']} | {r['seeds']} "
            f"| {_steps(r['human_involvement_steps'])} ({r['attention_rate']:.3f}) "
            f"| {_steps(r['env_steps'])} | {_fmt(r['total_safety_cost'], r['total_safety_cost_std'], 1)} "
            f"| {_fmt(r['test_return'], r['test_return_std'], 2)} | {_fmt(r['test_cost'], r['test_cost_std'], 2)} "
            f"| {_fmt(r['test_success_rate'], r['test_success_rate_std'], 2)} "
            f"| {_fmt(r['test_route_completion'], r['test_route_completion_std'], 2)} |"
        )
    lines += ["", "*Not in the paper's Table 4: the fraction of the route driven, which separates methods "
              "whose success rate is the same."]
    lines += _participant_alone(rows) + _claim(rows)
    paper = [c for c in dict.fromkeys(r["condition"] for r in rows) if c in PAPER_TABLE4]
    if paper:
        lines += ["", "## The paper's Table 4 (real participants, 20K steps, 3 seeds)", "",
                  "| Method | Human involvement steps (rate) | Environment steps | Total safety cost "
                  "| Test episodic return | Test episodic safety cost | Test success rate |", "|" + "---|" * 7]
        for c in paper:
            p = PAPER_TABLE4[c]
            lines.append(f"| {c} | {p['human']} | {p['env']} | {p['cost']} | {p['ret']} | {p['tcost']} | {p['succ']} |")
    path.write_text("\n".join(lines) + "\n")


def _participant_alone(rows: list[dict[str, Any]]) -> list[str]:
    """The simulated participant driving alone on the same test maps (every cell scores it; mean over cells)."""
    by_part: dict[str, list[dict[str, Any]]] = {}
    for r in rows:
        by_part.setdefault(r["participant"], []).append(r)
    out = ["", "Participant alone on the same test maps (no learner):"]
    for part, rs in by_part.items():
        succ = _mean_std([r["participant_alone_success_rate"] for r in rs])[0]
        ret = _mean_std([r["participant_alone_return"] for r in rs])[0]
        out.append(f"- {part}: success rate {succ:.2f}, episodic return {ret:.1f}")
    return out


def _claim(rows: list[dict[str, Any]]) -> list[str]:
    """The paper's claim, checked per participant: AGSA has the best test success with the fewest human steps."""
    out = []
    for part in dict.fromkeys(r["participant"] for r in rows):
        rs = [r for r in rows if r["participant"] == part and not math.isnan(r["test_success_rate"])]
        agsa = next((r for r in rs if r["condition"] == "agsa"), None)
        if agsa is None or len(rs) < 2:
            continue
        best = max(r["test_success_rate"] for r in rs)
        fewest = min(r["human_involvement_steps"] for r in rs)
        top = ", ".join(r["condition"] for r in rs if r["test_success_rate"] == best)
        low = ", ".join(r["condition"] for r in rs if r["human_involvement_steps"] == fewest)
        holds = agsa["test_success_rate"] == best and agsa["human_involvement_steps"] == fewest
        out += ["", f"Claim (AGSA: highest test success rate with the fewest human involvement steps), {part}: "
                f"{'holds' if holds else 'does not hold'} -- highest success: {top} ({best:.2f}); "
                f"fewest human steps: {low} ({_steps(fewest)})."]
    return out


def write_table_csv(path: Path, rows: list[dict[str, Any]]) -> None:
    fields = ["condition", "participant", "seeds"]
    for key in [*(k for k, _ in COLUMNS), *EXTRA]:
        fields += [key, key + "_std"]
    with path.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=fields)
        w.writeheader()
        for r in rows:
            w.writerow({k: r[k] for k in fields})


CURVE_PANELS = [("test_success_rate", "test success rate"), ("test_episodic_return", "test episodic return"),
                ("human_attention_rate", "human attention rate (cumulative)")]


def load_curve(cell_dir: Path) -> list[dict[str, float]]:
    """One run's learning_curve.csv (agsa/runner.py): a row per evaluation on the test maps."""
    path = cell_dir / "learning_curve.csv"
    if not path.exists():
        return []
    with path.open() as fh:
        rows = list(csv.DictReader(fh))
    out = []
    for r in rows:
        try:
            out.append({k: float(v) for k, v in r.items() if v not in ("", None)})
        except ValueError:
            continue
    return [r for r in out if "env_step" in r]


def write_learning_curves(path: Path, out: Path, cells: list[Cell]) -> None:
    """Per condition (and participant), mean +- std over seeds of each panel's quantity vs env steps."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    groups: dict[tuple[str, str], list[list[dict[str, float]]]] = {}
    for c in cells:
        if load_metrics(out / "cells" / c.key) is None:
            continue
        curve = load_curve(out / "cells" / c.key)
        if curve:
            groups.setdefault((c.condition, c.participant), []).append(curve)
    participants = {p for _, p in groups}
    fig, axes = plt.subplots(1, len(CURVE_PANELS), figsize=(5.2 * len(CURVE_PANELS), 4.2), dpi=100)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for i, ((cond, part), curves) in enumerate(groups.items()):
        label = cond if len(participants) <= 1 else f"{cond} ({part})"
        color = colors[i % len(colors)]
        # Seeds evaluate at nearly the same steps (at episode ends): interpolate onto the first seed's steps.
        xs = np.array([r["env_step"] for r in curves[0]])
        for ax, (key, _) in zip(axes, CURVE_PANELS):
            if not all(key in r for cv in curves for r in cv):
                continue
            ys = np.stack([np.interp(xs, [r["env_step"] for r in cv], [r[key] for r in cv]) for cv in curves])
            mu, sd = ys.mean(0), ys.std(0)
            ax.plot(xs, mu, marker="o", ms=3, color=color, label=f"{label} (n={len(curves)})")
            ax.fill_between(xs, mu - sd, mu + sd, color=color, alpha=0.18, linewidth=0)
    for ax, (_, title) in zip(axes, CURVE_PANELS):
        ax.set_xlabel("environment steps")
        ax.set_title(title)
        ax.grid(alpha=0.3)
    if groups:
        axes[0].legend(fontsize=8, loc="best")
    else:
        axes[0].text(0.5, 0.5, "no learning curves yet", ha="center", va="center", transform=axes[0].transAxes)
    fig.suptitle("Learning agent alone on the held-out maps (mean ± std over seeds)")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def write_outputs(out: Path, cells: list[Cell]) -> list[dict[str, Any]]:
    settings = json.loads((out / "grid.json").read_text()) if (out / "grid.json").exists() else None
    rows = aggregate(out, cells)
    write_table_md(out / "table.md", rows, settings)
    write_table_csv(out / "table.csv", rows)
    write_learning_curves(out / "learning_curves.png", out, cells)
    return rows
