"""Table 1's shape (Hopper, Walker2d, HalfCheetah) from finished `main.py simulate` runs, beside the paper's numbers.

    PYTHONPATH=. .venv/bin/python experiments/table1.py --out docs/results/hopper-s0 runs/hopper-*-s0
    PYTHONPATH=. .venv/bin/python experiments/table1.py --out docs/results/mujoco-table1 runs/*-ref-medium-*-s0

(experiments/hopper_table1.py, its old name, runs this.)

Reads each run folder's metrics.json, learning_curve.csv and train_log.csv and writes, into --out:
- table.md: the learner alone's final D4RL-normalised return per (domain, expert level, condition), our value
  beside Table 1's (mean ± std over 4 seeds there; here over the seeds run, or over the final
  evaluation's test episodes when there is one seed, which the table says), with the env steps,
  human steps and attention of each run;
- table.csv: the same cells, one line per (domain, expert level, condition) with its numbers unrounded and
  Table 1's beside them (what scripts/make_results.py reads for RESULTS.md);
- curves.png: normalised return of the learner alone over env steps and over human steps, and the
  gate's attention (participant steps / env steps per train_log window) over env steps;
- per run, its metrics.json, learning_curve.csv, train_log.csv, takeovers.csv and diagnostics.png
  (not the checkpoint).
Only measured numbers: a cell without a run stays empty. Not a test.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import shutil
from collections import defaultdict
from pathlib import Path

PAPER_METHODS = ("dagger", "ensemble-dagger", "failure-prediction", "bcva", "rlif", "agsa")
"""Table 1's columns, in its order."""


def _row(*cells: tuple[float, float]) -> dict[str, tuple[float, float]]:
    return dict(zip(PAPER_METHODS, cells, strict=True))


PAPER: dict[str, dict[str, dict[str, tuple[float, float]]]] = {
    # Table 1: (mean, std over 4 seeds) of the D4RL-normalised return, per domain and expert level.
    "Hopper": {
        "low": _row((19.54, 2.14), (11.91, 6.43), (33.27, 7.36), (-29.69, 0.59), (89.39, 9.76), (94.18, 3.54)),
        "medium": _row((38.70, 3.70), (10.30, 6.68), (50.02, 10.85), (-17.95, 21.13), (92.40, 2.82), (92.44, 3.83)),
        "high": _row((70.58, 9.74), (39.44, 1.04), (65.28, 12.32), (55.27, 18.56), (94.71, 1.04), (95.79, 0.90)),
    },
    "Walker2d": {
        "low": _row((12.37, 2.96), (-9.15, 3.30), (23.50, 5.34), (-19.11, 9.63), (115.24, 12.09), (114.16, 2.17)),
        "medium": _row((20.49, 3.15), (23.93, 12.33), (31.29, 8.07), (-14.53, 10.56), (69.50, 38.44),
                       (109.38, 2.29)),
        "high": _row((57.94, 8.69), (51.57, 1.22), (50.82, 3.28), (7.85, 45.88), (65.53, 35.63), (129.09, 2.98)),
    },
    "HalfCheetah": {
        "low": _row((18.19, 1.97), (11.42, 8.89), (11.53, 1.29), (47.45, 5.44), (20.54, 2.93), (83.01, 0.80)),
        "medium": _row((31.53, 2.32), (24.18, 0.35), (15.91, 5.44), (60.62, 7.40), (15.79, 2.38), (88.63, 0.20)),
        "high": _row((52.67, 5.77), (28.99, 0.67), (25.05, 4.67), (71.99, 1.48), (12.16, 3.62), (89.66, 0.69)),
    },
}
DOMAINS = tuple(PAPER)
LEVELS = ("low", "medium", "high")
COLUMNS = ["dagger", "ensemble-dagger", "failure-prediction", "bcva", "rlif", "agsa", "agsa-selective",
           "agsa-action-gate", "agsa-action-gate-mild"]
LABELS = {"dagger": "DAgger", "ensemble-dagger": "EnsembleDAgger", "failure-prediction": "Failure Prediction",
          "bcva": "BCVA", "rlif": "RLIF", "agsa": "AGSA (paper-literal)", "agsa-selective": "AGSA-selective (ours)",
          "agsa-action-gate": "AGSA action gate (ours)", "agsa-action-gate-mild": "AGSA action gate, mild (ours)"}
DYNAMICS = {
    "window_attention_rate": "participant-controlled share",
    "window_judged_needed": "judged needed (I = 1)",
    "window_penalised_share": "D_l share with r_pi = -1",
    "mean_stretch": "learner stretch (agent steps)",
    "learner_speed": "learner forward velocity (m/s)",
    "agent_failures": "falls under the learner / window",
    "gate_gap_mean": "Q_g(s,1) - Q_g(s,0)",
    "gate_gap_positive": "share Q_g gap > 0",
}
"""train_log.csv columns summarised per run (agsa/diagnostics.py)."""
LAST_WINDOWS = 8
COPIED = ["metrics.json", "learning_curve.csv", "train_log.csv", "takeovers.csv", "diagnostics.png", "run.json"]


def domain_of(m: dict) -> str:
    """'Hopper-v5' (metrics.json's env_config) -> 'Hopper'."""
    return str(m["env_config"]["gym_id"]).split("-")[0]


def level_of(participant: str) -> str:
    """'hopper-medium' -> 'medium'; the reference protocol's 'hopper-medium-rlif' -> 'medium'."""
    return participant.removeprefix("sim:").removesuffix("-rlif").rsplit("-", 1)[-1]


def condition_of(d: Path, m: dict) -> str:
    """The protocol's condition name (``agsa-action-gate``), not the method that ran it (``agsa-selective``):
    metrics.json's ``protocol_condition``, or for runs made before it was written, run.json's ``condition``."""
    if "protocol_condition" in m:
        return str(m["protocol_condition"])
    run = d / "run.json"
    return str(json.loads(run.read_text()).get("condition", m["condition"])) if run.exists() else str(m["condition"])


def read_csv(path: Path) -> list[dict[str, str]]:
    if not path.exists():
        return []
    with path.open(newline="") as fh:
        return list(csv.DictReader(fh))


def resumed_rows(rows: list[dict[str, str]]) -> list[dict[str, str]]:
    """train_log.csv of a run resumed from a checkpoint: the rows written after the checkpoint by the
    interrupted process are written again by the resumed one; keep the later ones."""
    out: list[dict[str, str]] = []
    for r in rows:
        while out and float(out[-1]["env_step"]) >= float(r["env_step"]):
            out.pop()
        out.append(r)
    return out


def steps_per_second(d: Path) -> float:
    """Env steps per wall second over the whole run, from train_log.csv's clock (``wall_seconds`` restarts
    in a resumed process; metrics.json's figure divides all steps by the last process's time only)."""
    rows = read_csv(d / "train_log.csv")
    if not rows:
        return math.nan
    total, last = 0.0, 0.0
    for r in rows:
        w = float(r["wall_seconds"])
        if w < last:  # a new process
            total += last
        last = w
    return float(rows[-1]["env_step"]) / (total + last)


def window_mean(rows: list[dict[str, str]], key: str) -> float:
    xs = [fnum(r.get(key)) for r in rows]
    xs = [x for x in xs if x == x]
    return sum(xs) / len(xs) if xs else math.nan


def fnum(x: str | None) -> float:
    return float(x) if x not in (None, "") else math.nan


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("runs", nargs="+", type=Path, help="run folders of main.py simulate (with metrics.json)")
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    runs = []
    for d in args.runs:
        if not (d / "metrics.json").exists():
            print(f"skipped {d}: no metrics.json (unfinished)")
            continue
        m = json.loads((d / "metrics.json").read_text())
        m["protocol_condition"] = condition_of(d, m)  # read once; the tables and plot below use it
        runs.append((d, m))
        dest = args.out / d.name
        if dest.resolve() == d.resolve():
            continue  # a run already published in this folder: its files are there
        dest.mkdir(exist_ok=True)
        for name in COPIED:
            if (d / name).exists():
                shutil.copy(d / name, dest / name)

    cells: dict[tuple[str, str, str], list[dict]] = defaultdict(list)
    for d, m in runs:
        cells[(domain_of(m), level_of(m["participant"]), m["protocol_condition"])].append({"dir": d, "m": m})

    write_csv(cells, args.out / "table.csv")
    # The paper's methods always; our conditions only where a run has them.
    columns = [c for c in COLUMNS if c in PAPER_METHODS or any(c == cc for _, _, cc in cells)]
    lines = ["| Domain | Expert level | " + " | ".join(LABELS[c] for c in columns) + " |",
             "|---|---|" + "---|" * len(columns)]
    for domain, level in ((dm, lv) for dm in DOMAINS for lv in LEVELS):
        if not any(dm == domain and lv == level for dm, lv, _ in cells):
            continue
        row = [domain, level.capitalize()]
        for c in columns:
            ours = cells.get((domain, level, c), [])
            paper = PAPER[domain][level].get(c)
            p = f"{paper[0]:.2f} ± {paper[1]:.2f}" if paper else "—"
            if not ours:
                row.append(f"— (paper {p})")
                continue
            scores = [r["m"]["test"]["normalized_return"] for r in ours]
            if len(scores) == 1:
                t = ours[0]["m"]["test"]
                o = f"**{scores[0]:.2f}** ± {t['normalized_return_std']:.2f}†"
            else:
                mean = sum(scores) / len(scores)
                std = math.sqrt(sum((s - mean) ** 2 for s in scores) / len(scores))
                o = f"**{mean:.2f}** ± {std:.2f} ({len(scores)} seeds)"
            row.append(f"{o} (paper {p})")
        lines.append("| " + " | ".join(row) + " |")

    details = ["| run | condition | expert | seed | env steps | human control steps (share) | human involvement "
               "(Table 4: human-gated = every step) | takeovers | final normalised return (test episodes) | "
               "expert alone | steps/s |", "|---|" + "---|" * 10]
    for d, m in runs:
        t, pa, tr = m["test"], m["participant_alone"], m["train"]
        details.append(
            f"| {d.name} | {m['protocol_condition']} | {m['participant']} | {m['seed']} | {m['env_steps']} | "
            f"{tr['human_control_steps']} ({tr['human_control_steps'] / max(1, m['env_steps']):.3f}) | "
            f"{tr['human_attention_rate']:.3f} | {tr['takeovers']} | "
            f"{t['normalized_return']:.2f} ± {t['normalized_return_std']:.2f} ({t['episodes']}) | "
            f"{pa['normalized_return']:.2f} ± {pa['normalized_return_std']:.2f} | "
            f"{steps_per_second(d):.1f} |")
    dyn = ["| run | " + " | ".join(DYNAMICS.values()) + " |", "|---|" + "---|" * len(DYNAMICS)]
    for d, _m in runs:
        log = resumed_rows(read_csv(d / "train_log.csv"))
        cells_ = []
        for key in DYNAMICS:
            first, last = window_mean(log[:LAST_WINDOWS], key), window_mean(log[-LAST_WINDOWS:], key)
            cells_.append(f"{first:.2f} → {last:.2f}" if first == first else "—")
        dyn.append(f"| {d.name} | " + " | ".join(cells_) + " |")
    domains = [dm for dm in DOMAINS if any(d == dm for d, _, _ in cells)]
    text = (f"# Table 1 ({', '.join(domains)}) in this harness\n\n"
            "D4RL-normalised return of the learning agent alone (deterministic, no gate, no participant) at the end "
            "of each run, our value first, Table 1's beside it (mean ± std over 4 seeds there).\n"
            "† one seed: the ± is the std over the final evaluation's test episodes, not over seeds.\n\n"
            + "\n".join(lines) + "\n\n## Runs\n\n" + "\n".join(details) + "\n\n## Dynamics (train_log.csv)\n\n"
            f"Means over the first and the last {LAST_WINDOWS} windows of 250 env steps (first 2k → last 2k); "
            "agsa/diagnostics.py defines each figure.\n\n" + "\n".join(dyn) + "\n")
    (args.out / "table.md").write_text(text)
    print(text)
    plot(runs, args.out / "curves.png")


CSV_FIELDS = ["domain", "level", "condition", "label", "seeds", "env_steps", "normalized_return",
              "normalized_return_std", "std_over", "human_control_share", "attention_rate", "paper_normalized_return",
              "paper_normalized_return_std"]
"""table.csv's columns: one line per (domain, expert level, condition) that has a run."""


def write_csv(cells: dict[tuple[str, str, str], list[dict]], path: Path) -> None:
    """table.md's Table 1 cells, unrounded: the seeds' mean and population std as table.md shows them
    (or, for one seed, the std over its final test episodes, ``std_over`` says which)."""
    with path.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=CSV_FIELDS)
        w.writeheader()
        for domain, level, c in ((dm, lv, c) for dm in DOMAINS for lv in LEVELS for c in COLUMNS):
            ours = cells.get((domain, level, c), [])
            if not ours:
                continue
            ms = [r["m"] for r in ours]
            scores = [m["test"]["normalized_return"] for m in ms]
            mean = sum(scores) / len(scores)
            if len(scores) == 1:
                std, over = ms[0]["test"]["normalized_return_std"], "test episodes"
            else:
                std, over = math.sqrt(sum((s - mean) ** 2 for s in scores) / len(scores)), "seeds"
            paper = PAPER[domain][level].get(c)
            w.writerow({
                "domain": domain, "level": level, "condition": c, "label": LABELS[c], "seeds": len(ms),
                "env_steps": "/".join(str(n) for n in sorted({m["env_steps"] for m in ms})),
                "normalized_return": mean, "normalized_return_std": std, "std_over": over,
                "human_control_share": sum(m["train"]["human_control_steps"] / max(1, m["env_steps"])
                                           for m in ms) / len(ms),
                "attention_rate": sum(m["train"]["human_attention_rate"] for m in ms) / len(ms),
                "paper_normalized_return": paper[0] if paper else "",
                "paper_normalized_return_std": paper[1] if paper else "",
            })


def plot(runs: list[tuple[Path, dict]], out_png: Path) -> None:
    """One row of three panels per domain (their scores are not comparable across domains)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    domains = [dm for dm in DOMAINS if any(domain_of(m) == dm for _, m in runs)] or ["(none)"]
    fig, grid = plt.subplots(len(domains), 3, figsize=(15, 4.2 * len(domains)), squeeze=False)
    colours: dict[str, str] = {}  # one colour per condition in every row, one line style per seed
    for d, m in runs:
        axes = grid[domains.index(domain_of(m))]
        label = f"{m['protocol_condition']} / {level_of(m['participant'])} / s{m['seed']}"
        colour = colours.setdefault(m["protocol_condition"], f"C{len(colours)}")
        style = {"color": colour, "linestyle": ("-", "--", ":", "-.")[int(m["seed"]) % 4]}
        curve = read_csv(d / "learning_curve.csv")
        x = [fnum(r["env_step"]) for r in curve]
        h = [fnum(r["human_steps"]) for r in curve]
        y = [fnum(r.get("test_normalized_return")) for r in curve]
        axes[0].plot(x, y, marker="o", markersize=3, label=label, **style)
        axes[1].plot(h, y, marker="o", markersize=3, label=label, **style)
        log = resumed_rows(read_csv(d / "train_log.csv"))
        axes[2].plot([fnum(r["env_step"]) for r in log], [fnum(r["window_attention_rate"]) for r in log], label=label,
                     linewidth=0.8, **style)
    for domain, axes in zip(domains, grid):
        axes[0].set_xlabel("env steps")
        axes[1].set_xlabel("human (participant) steps")
        for ax in axes[:2]:
            ax.set_ylabel(f"{domain}: normalised return, learner alone")
            ax.axhline(100.0, color="k", linewidth=0.5, linestyle=":")
        axes[2].set_xlabel("env steps")
        axes[2].set_ylabel("participant-controlled share (per window)")
        axes[2].set_ylim(-0.02, 1.02)
        if axes[0].lines:
            axes[0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out_png, dpi=90)
    plt.close(fig)


if __name__ == "__main__":
    main()
