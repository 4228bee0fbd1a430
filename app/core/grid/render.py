"""The grid's outputs: table.md, table.csv and learning_curves.png, with the paper's Table 4 beside ours.

Every rendering states the spread convention of agsa/table4.py (mean ± sample std, ddof = 1).
"""

from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import Any

from agsa import table4
from agsa.table4 import Stat, fmt_steps
from app.core.grid.aggregate import aggregate, learning_curves
from app.core.grid.cells import Cell, cell_dir, load_failure, load_metrics, load_settings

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

CSV_KEYS = [*(k for k, _ in table4.COLUMNS), *table4.EXTRA]
"""table.csv's quantities, each with its ``_std`` beside it."""


def _cell(r: dict[str, Any], key: str, digits: int) -> str:
    return table4.fmt(Stat(r[key], r[key + "_std"], r["seeds"]), digits)


def write_table_md(path: Path, rows: list[dict[str, Any]], settings: dict[str, Any] | None,
                   failed: dict[str, str] | None = None) -> None:
    head = (
        "| Method | Participant | Seeds | Human involvement steps (rate) | Environment steps | Total safety cost "
        "| Test episodic return | Test episodic safety cost | Test success rate | Test route completion* |"
    )
    lines = ["# Comparison benchmark (shape of the paper's Table 4)", ""]
    run = (f"Protocol `{Path(settings['protocol']).name}`, {settings['env_steps']} environment steps per run; "
           if settings else "")
    lines += [run + table4.std_caption("seeds") + ".", ""]
    lines += ["## Measured", "", head, "|" + "---|" * 10]
    for r in rows:
        lines.append(
            f"| {r['condition']} | {r['participant']} | {r['seeds']} "
            f"| {fmt_steps(r['human_involvement_steps'])} ({r['attention_rate']:.3f}) "
            f"| {fmt_steps(r['env_steps'])} | {_cell(r, 'total_safety_cost', 1)} "
            f"| {_cell(r, 'test_return', 2)} | {_cell(r, 'test_cost', 2)} "
            f"| {_cell(r, 'test_success_rate', 2)} "
            f"| {_cell(r, 'test_route_completion', 2)} |"
        )
    lines += ["", "*Not in the paper's Table 4: the fraction of the route driven, which separates methods "
              "whose success rate is the same."]
    lines += _participant_alone(rows) + _claim(rows) + _failed(failed or {})
    paper = [c for c in dict.fromkeys(r["condition"] for r in rows) if c in PAPER_TABLE4]
    if paper:
        lines += ["", "## The paper's Table 4 (real participants, 20K steps, 3 seeds)", "",
                  "| Method | Human involvement steps (rate) | Environment steps | Total safety cost "
                  "| Test episodic return | Test episodic safety cost | Test success rate |", "|" + "---|" * 7]
        for c in paper:
            p = PAPER_TABLE4[c]
            lines.append(f"| {c} | {p['human']} | {p['env']} | {p['cost']} | {p['ret']} | {p['tcost']} | {p['succ']} |")
    path.write_text("\n".join(lines) + "\n")


def _failed(failed: dict[str, str]) -> list[str]:
    """Cells the grid gave up on (their rows above lack those seeds); rerunning the command tries them again."""
    if not failed:
        return []
    out = ["", "## Failed cells", "", "Not in the rows above; the same command runs them again. "
           "Details in each cell's log.txt.", "", "| Cell | Error |", "|---|---|"]
    out += [f"| {key} | {err.replace('|', '/')} |" for key, err in failed.items()]
    return out


def failures(out: Path, cells: list[Cell]) -> dict[str, str]:
    """{cell key: error} of the cells whose last attempt failed and that have not finished since."""
    got = {}
    for c in cells:
        f = load_failure(cell_dir(out, c))
        if f is not None and load_metrics(cell_dir(out, c)) is None:
            got[c.key] = str(f.get("error", "?"))
    return got


def _participant_alone(rows: list[dict[str, Any]]) -> list[str]:
    """The simulated participant driving alone on the same test maps (every cell scores it; mean over cells)."""
    by_part: dict[str, list[dict[str, Any]]] = {}
    for r in rows:
        by_part.setdefault(r["participant"], []).append(r)
    out = ["", "Participant alone on the same test maps (no learner):"]
    for part, rs in by_part.items():
        succ = table4.mean_std([r["participant_alone_success_rate"] for r in rs]).mean
        ret = table4.mean_std([r["participant_alone_return"] for r in rs]).mean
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
                f"fewest human steps: {low} ({fmt_steps(fewest)})."]
    return out


def write_table_csv(path: Path, rows: list[dict[str, Any]]) -> None:
    """One line per row; every quantity with its ``_std`` (sample std, ddof = 1; nan for one seed)."""
    fields = ["condition", "participant", "seeds"]
    for key in CSV_KEYS:
        fields += [key, key + "_std"]
    with path.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=fields)
        w.writeheader()
        for r in rows:
            w.writerow({k: r[k] for k in fields})


CURVE_PANELS = [("test_success_rate", "test success rate"), ("test_episodic_return", "test episodic return"),
                ("human_attention_rate", "human attention rate (cumulative)")]


def write_learning_curves(path: Path, out: Path, cells: list[Cell]) -> None:
    """Per condition (and participant), mean ± sample std over seeds of each panel's quantity vs env steps."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    groups = learning_curves(out, cells)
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
            mu = ys.mean(0)
            ax.plot(xs, mu, marker="o", ms=3, color=color, label=f"{label} (n={len(curves)})")
            if len(curves) > table4.STD_DDOF:  # one seed has no spread to draw
                sd = ys.std(0, ddof=table4.STD_DDOF)
                ax.fill_between(xs, mu - sd, mu + sd, color=color, alpha=0.18, linewidth=0)
    for ax, (_, title) in zip(axes, CURVE_PANELS):
        ax.set_xlabel("environment steps")
        ax.set_title(title)
        ax.grid(alpha=0.3)
    if groups:
        axes[0].legend(fontsize=8, loc="best")
    else:
        axes[0].text(0.5, 0.5, "no learning curves yet", ha="center", va="center", transform=axes[0].transAxes)
    fig.suptitle(f"Learning agent alone on the held-out maps ({table4.std_caption('seeds')})")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def write_outputs(out: Path, cells: list[Cell]) -> list[dict[str, Any]]:
    """table.md, table.csv and learning_curves.png from every finished cell; returns the rows."""
    rows = aggregate(out, cells)
    write_table_md(out / "table.md", rows, load_settings(out), failures(out, cells))
    write_table_csv(out / "table.csv", rows)
    write_learning_curves(out / "learning_curves.png", out, cells)
    return rows
