"""Learning curves of runs in a reference protocol (issue 22), finished or still running, against the reference's
released curve readings, into a results folder.

    PYTHONPATH=. .venv/bin/python experiments/reference_curves.py OUT RUN [RUN ...] [--commit C]

A finished run has learning_curve.csv; a running one has its curve in checkpoint.pt (``extra["curve"]``, the rows
written at each evaluation), read without loading its networks. Writes OUT/table.csv (one row per run and
evaluation, with the gate's figures over the 10,000 steps before it from the run's train_log.csv: the share of
takeovers the participant judged needed, the learner's mean stretch of control, the share of its D_l transitions
penalised), OUT/table.md, OUT/curves.png and a copy of each run's run.json and train_log.csv in OUT/RUN/, with an
unfinished run's evaluations as OUT/RUN/curve.csv, read from there when the run folder is such a copy (D4RL-normalised return of the learner alone against env steps, with
RLIF's released readings at 20K and 50K as marks; references.md: Hopper, random interventions, UTD 15, 40 % expert
about 35 / 57; Walker2d, value-based, UTD 1, 70 % expert about 36 / 84).
"""

from __future__ import annotations

import argparse
import csv
import json
import shutil
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import torch  # noqa: E402

from app.core.grid.cells import SMALL_FILES  # noqa: E402

REFERENCE = {"Hopper (RLIF, random interventions, UTD 15, 40 % expert)": {20_000: 35, 50_000: 57},
             "Walker2d (RLIF, value-based, UTD 1, 70 % expert)": {20_000: 36, 50_000: 84}}
"""Approximate readings of pd-perry/RLIF's plots/ (references.md)."""
CURVE_COPY = "curve.csv"
"""An unfinished run's evaluations, written beside its copied files: the checkpoint they come from is not
published, and a machine that ends takes it along."""
CURVE_FIELDS = ["env_step", "test_normalized_return", "human_attention_rate", "human_steps", "takeovers"]
FIELDS = ["run", "condition", "participant", "seed", "env_step", "normalized_return", "human_attention_rate",
          "participant_share", "takeovers", "judged_needed", "mean_stretch", "penalised_share", "finished"]


def train_log(run: Path) -> list[dict[str, str]]:
    """The run's train_log.csv rows (none if it has no log)."""
    path = run / "train_log.csv"
    if not path.exists():
        return []
    with path.open() as fh:
        return list(csv.DictReader(fh))


def window_figures(log: list[dict[str, str]], lo: int, hi: int) -> dict[str, float | str]:
    """Takeover-weighted share judged needed, stretch and penalised share over train_log rows in (lo, hi]."""
    rows = [r for r in log if lo < int(float(r["env_step"])) <= hi]
    if not log:
        return {"judged_needed": "", "mean_stretch": "", "penalised_share": ""}

    def weighted(key: str, weight: str) -> float | str:
        pairs = [(float(r[key]), float(r[weight] or 0)) for r in rows if r.get(key) not in (None, "")]
        total = sum(w for _, w in pairs)
        return round(sum(v * w for v, w in pairs) / total, 3) if total else ""

    return {"judged_needed": weighted("window_judged_needed", "window_takeovers"),
            "mean_stretch": weighted("mean_stretch", "window_takeovers"),
            "penalised_share": round(sum(float(r["window_penalised_share"] or 0) for r in rows) / len(rows), 3)
            if rows else ""}


def curve(run: Path) -> tuple[list[dict], bool, dict]:
    ident = json.loads((run / "run.json").read_text())
    if (run / "learning_curve.csv").exists() and (run / "metrics.json").exists():
        with (run / "learning_curve.csv").open() as fh:
            return list(csv.DictReader(fh)), True, ident
    if (run / "checkpoint.pt").exists():
        payload = torch.load(run / "checkpoint.pt", map_location="cpu", weights_only=False)
        return list(payload.get("extra", {}).get("curve", [])), False, ident
    if (run / CURVE_COPY).exists():  # an unfinished run's curve as published (its checkpoint is not kept)
        with (run / CURVE_COPY).open() as fh:
            return list(csv.DictReader(fh)), False, ident
    print(f"{run}: no checkpoint yet, so no evaluation to show", file=sys.stderr)
    return [], False, ident


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", type=Path)
    ap.add_argument("runs", type=Path, nargs="+")
    ap.add_argument("--commit", default="")
    args = ap.parse_args()
    rows = []
    curves: dict[Path, list[dict]] = {}
    fig, ax = plt.subplots(figsize=(10, 4.2))
    for run in args.runs:
        points, finished, ident = curve(run)
        curves[run] = points
        xs, ys = [], []
        log = train_log(run)
        last = 0
        for p in points:
            if p.get("test_normalized_return") in (None, ""):
                continue
            x, y = int(float(p["env_step"])), float(p["test_normalized_return"])
            xs.append(x)
            ys.append(y)
            rows.append({"run": run.name, "condition": ident["condition"], "participant": ident["participant"],
                         "seed": ident["seed"], "env_step": x, "normalized_return": round(y, 2),
                         "human_attention_rate": round(float(p["human_attention_rate"]), 3),
                         # the share of control steps the participant drove (Table 4's attention counts every step
                         # of a human-gated run: the participant watches throughout)
                         "participant_share": round(float(p["human_steps"]) / max(1, x), 3),
                         "takeovers": int(float(p["takeovers"])), **window_figures(log, last, x),
                         "finished": finished})
            last = x
        # The folder's name: two runs of one condition, participant and seed differ in their --set items (TAG).
        ax.plot(xs, ys, marker="o", label=run.name + ("" if finished else " (unfinished)"))
    tasks = {str(r["participant"]).split("-")[0] for r in rows}  # hopper-medium-rlif -> hopper
    for (name, marks), style in zip(REFERENCE.items(), ("x", "+"), strict=True):
        if name.split()[0].lower() not in tasks:
            continue  # only the readings of the runs' own task
        ax.plot(list(marks), list(marks.values()), linestyle="none", marker=style, markersize=10, color="k",
                label=f"reference: {name}")
    ax.set_xlabel("env steps")
    ax.set_ylabel("D4RL-normalised return, learner alone")
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))  # beside the axes: no point hidden
    ax.grid(alpha=0.3)
    args.out.mkdir(parents=True, exist_ok=True)
    for run in args.runs:
        if run.resolve().parent != args.out.resolve():
            (args.out / run.name).mkdir(exist_ok=True)
            for name in SMALL_FILES:  # curve.csv: below
                if (run / name).exists():
                    shutil.copy2(run / name, args.out / run.name / name)
        if (run / "learning_curve.csv").exists():  # finished since it was last published: its curve.csv is stale
            (args.out / run.name / CURVE_COPY).unlink(missing_ok=True)
        else:  # unfinished: keep the curve read from its checkpoint
            points = curves[run]  # read once above (a running run's checkpoint is large)
            with (args.out / run.name / CURVE_COPY).open("w", newline="") as fh:
                w = csv.DictWriter(fh, fieldnames=CURVE_FIELDS, extrasaction="ignore")
                w.writeheader()
                w.writerows(points)
    fig.tight_layout()
    fig.savefig(args.out / "curves.png", dpi=120)
    with (args.out / "table.csv").open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=FIELDS)
        w.writeheader()
        w.writerows(rows)
    lines = ["| run | env step | normalised return | human attention (Table 4) | participant's share of steps | "
             "takeovers | judged needed | learner's stretch | D_l penalised | finished |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    lines += [f"| {r['run']} | {r['env_step']} | {r['normalized_return']:.2f} | {r['human_attention_rate']:.2f} | "
              f"{r['participant_share']:.2f} | {r['takeovers']} | {r['judged_needed']} | {r['mean_stretch']} | "
              f"{r['penalised_share']} | {r['finished']} |" for r in rows]
    head = f"Commit {args.commit}. " if args.commit else ""
    (args.out / "table.md").write_text(head + "`experiments/reference_curves.py`; figure: curves.png.\n\n"
                                       + "\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
