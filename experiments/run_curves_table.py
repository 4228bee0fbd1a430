"""MetaDrive runs side by side: their test-success curves, best and late evaluations, final score and training
figures, from finished ``main.py simulate`` folders (or grid cells). For diagnoses that change one setting of a
condition or participant (issue 26: PVP with the danger-judging participant, one imperfection removed at a time).

    PYTHONPATH=. .venv/bin/python experiments/run_curves_table.py --out docs/results/pvp-diag RUN [RUN ...]

A run's group is its participant spec (``expert-medium,fatigue_per_1k_steps=0``) and condition; groups get a mean
row over their seeds. "late" is the mean of the evaluations from ``--late-from`` env steps on, final excluded;
"drop" is best evaluation minus final. An evaluation's maps are the first N test maps (agsa/evaluation.py
evaluate_policy), so evaluations of 5 episodes see 5 of the final's 20 maps: compare runs with the same
``eval_episodes`` only (the table prints it). Writes table.md, table.csv and curves.png into --out.
"""

from __future__ import annotations

import argparse
import csv
import json
import statistics
from collections import defaultdict
from pathlib import Path

FIELDS = ["group", "seed", "eval_episodes", "evaluations", "best", "late", "final", "drop", "final_route_completion",
          "human_share", "takeovers", "takeover_length", "train_success", "train_cost", "participant_alone"]


def read_run(d: Path, late_from: int) -> dict:
    m = json.loads((d / "metrics.json").read_text())
    run = json.loads((d / "run.json").read_text()) if (d / "run.json").exists() else {}
    rows = list(csv.DictReader((d / "learning_curve.csv").open()))
    evals = [(int(float(r["env_step"])), float(r["test_success_rate"])) for r in rows[:-1]]
    late = [s for step, s in evals if step >= late_from]
    t, tr = m["test"], m["train"]
    best = max((s for _, s in evals), default=float("nan"))
    return {
        "group": f"{run.get('condition', m['condition'])} / {m['participant']}", "seed": m["seed"],
        "eval_episodes": m["run_config"]["eval_episodes"], "evaluations": " ".join(f"{s:.2f}" for _, s in evals),
        "best": best, "late": statistics.fmean(late) if late else float("nan"), "final": t["success_rate"],
        "drop": best - t["success_rate"], "final_route_completion": t["route_completion"],
        "human_share": tr["human_control_steps"] / max(1, m["env_steps"]), "takeovers": tr["takeovers"],
        "takeover_length": tr["human_control_steps"] / max(1, tr["takeovers"]), "train_success": tr["success_rate"],
        "train_cost": tr["total_safety_cost"], "participant_alone": m["participant_alone"]["success_rate"],
        "_curve": evals + [(m["env_steps"], t["success_rate"])],
    }


def fmt(v: object) -> str:
    return f"{v:.2f}" if isinstance(v, float) else str(v)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("runs", nargs="+", type=Path)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--late-from", type=int, default=10000, help="env step from which evaluations count as late")
    args = ap.parse_args()
    runs = []
    for d in args.runs:
        if (d / "metrics.json").exists():
            runs.append(read_run(d, args.late_from))
        else:
            print(f"skipped {d}: no metrics.json (unfinished)")
    args.out.mkdir(parents=True, exist_ok=True)
    groups: dict[str, list[dict]] = defaultdict(list)
    for r in runs:
        groups[r["group"]].append(r)

    with (args.out / "table.csv").open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=FIELDS, extrasaction="ignore")
        w.writeheader()
        w.writerows(runs)
    shown = [f for f in FIELDS if f != "group"]
    lines = ["| group | " + " | ".join(shown) + " |", "|---|" + "---|" * len(shown)]
    for g, rs in groups.items():
        for r in sorted(rs, key=lambda r: r["seed"]):
            lines.append(f"| {g} | " + " | ".join(fmt(r[f]) for f in shown) + " |")
        if len(rs) > 1:
            means = {f: statistics.fmean(r[f] for r in rs) for f in shown if isinstance(rs[0][f], (int, float))
                     and f not in ("seed", "eval_episodes")}
            lines.append(f"| **{g}: mean of {len(rs)}** | " + " | ".join(fmt(means[f]) if f in means else ""
                                                                       for f in shown) + " |")
    text = ("# Runs side by side\n\nTest success of the learner alone; evaluations on the first `eval_episodes` test "
            f"maps, the final on the run's test episodes; late = evaluations from {args.late_from} env steps on.\n\n"
            + "\n".join(lines) + "\n")
    (args.out / "table.md").write_text(text)
    print(text)
    plot(groups, args.out / "curves.png")


def plot(groups: dict[str, list[dict]], out_png: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(9, 4.5))
    for k, (g, rs) in enumerate(groups.items()):
        for r in rs:
            xs, ys = zip(*r["_curve"])
            ax.plot(xs, ys, color=f"C{k}", linestyle=("-", "--", ":", "-.")[int(r["seed"]) % 4], marker="o",
                    markersize=3, label=f"{g} / s{r['seed']}")
    ax.set_xlabel("env steps")
    ax.set_ylabel("test success, learner alone")
    ax.set_ylim(-0.02, 1.02)
    ax.legend(fontsize=6)
    fig.tight_layout()
    fig.savefig(out_png, dpi=90)
    plt.close(fig)


if __name__ == "__main__":
    main()
