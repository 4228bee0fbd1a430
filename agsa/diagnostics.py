"""Instruments for a run's dynamics: is the gate selective, does the learner have something to learn?

Every headless run writes, per window of ``TRAIN_LOG_EVERY`` environment steps, one row of
DIR/train_log.csv with the figures below, every takeover to DIR/takeovers.csv (answer beside
the ground truth where the participant is simulated), and at the end DIR/diagnostics.png.
Read together they show a collapse (attention at the T/(T+1) ceiling, every D_l transition
penalised, stretches of one step, a standing learner) or a healthy run without ad-hoc scripts.

Window figures:
- ``window_attention_rate``: participant-controlled steps / steps;
- ``window_takeovers``; ``window_judged_needed`` (share of I(s_t) answers = 1) and
  ``window_truly_needed`` (share of ground truths = 1, simulated participants);
- ``window_penalised_share``: share of the D_l transitions written with r_pi = -1;
- ``mean_stretch``: mean length (agent steps) of the learner's stretches of control that ended in
  the window (a stretch ends at a takeover or an episode's end);
- ``learner_speed`` (m/s; MuJoCo: forward velocity) and ``learner_progress`` (route completion gained per
  100 agent steps; empty where the env has no route);
- ``agent_failures``: agent-controlled steps with a crash or leaving the road;
- ``gate_gap_mean`` / ``gate_gap_std`` / ``gate_gap_positive``: Q_g(s,1) - Q_g(s,0) over the agent
  steps (mean, std, share > 0);
- ``truth_reasons``: which of the judge's rules fired at the window's takeovers (JSON counts);
- ``window_decision_recall`` / ``window_decision_precision`` (option ``log_decision_truth``, simulated
  participants): of the agent steps where a takeover was allowed, the share of those whose proposal the
  participant's ground truth calls needed that were taken over, and the share of takeovers that were needed.
"""

from __future__ import annotations

import csv
import json
import math
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from agsa.events import (
    DecisionJudged,
    EpisodeEnded,
    EpisodeStarted,
    Event,
    SegmentFinished,
    StepRecord,
    TakeoverRequested,
)

WINDOW_FIELDS = [
    "window_attention_rate",
    "window_takeovers",
    "window_judged_needed",
    "window_truly_needed",
    "window_penalised_share",
    "mean_stretch",
    "learner_speed",
    "learner_progress",
    "agent_failures",
    "gate_gap_mean",
    "gate_gap_std",
    "gate_gap_positive",
    "mean_gate_tendency",
    "truth_reasons",
    "window_decision_recall",
    "window_decision_precision",
]

TAKEOVER_FIELDS = ["segment", "start_step", "length", "evaluation", "evaluation_truth", "truth_reasons", "preference"]


@dataclass
class _Window:
    steps: int = 0
    human: int = 0
    takeovers: int = 0
    answers: int = 0
    answers_yes: int = 0
    truths: int = 0
    truths_yes: int = 0
    stretches: list[int] = field(default_factory=list)
    agent_steps: int = 0
    speed_sum: float = 0.0
    speed_n: int = 0
    progress: float = 0.0
    progress_steps: int = 0
    failures: int = 0
    gaps: list[float] = field(default_factory=list)
    tendency_sum: float = 0.0
    reasons: Counter[str] = field(default_factory=Counter)
    judged_needed: int = 0
    judged_taken: int = 0
    judged_both: int = 0


class RunDiagnostics:
    """Tallies a run's events into window rows (``row``) and takeover rows (``takeovers``)."""

    def __init__(self) -> None:
        self._w = _Window()
        self._stretch = 0
        self._last_rc: float | None = None
        self._pen0 = (0, 0)
        self.takeovers: list[dict[str, Any]] = []
        """Every finished takeover segment, for DIR/takeovers.csv."""

    def on_event(self, e: Event) -> None:
        w = self._w
        if isinstance(e, EpisodeStarted):
            self._stretch, self._last_rc = 0, 0.0
        elif isinstance(e, StepRecord):
            w.steps += 1
            if e.controller == "human":
                w.human += 1
            if e.controller == "agent":
                w.agent_steps += 1
                self._stretch += 1
                if e.speed == e.speed:  # not NaN
                    w.speed_sum += e.speed
                    w.speed_n += 1
                if self._last_rc is not None and e.route_completion == e.route_completion:
                    # NaN where the env has no route (MuJoCo): no progress figure rather than a false 0.
                    w.progress += max(0.0, e.route_completion - self._last_rc)
                    w.progress_steps += 1
                w.failures += int(e.failure)
                gap = e.gate_q1 - e.gate_q0
                if gap == gap:
                    w.gaps.append(gap)
                    w.tendency_sum += e.gate_tendency
            self._last_rc = e.route_completion
        elif isinstance(e, DecisionJudged):
            w.judged_needed += int(e.needed)
            w.judged_taken += int(e.took_over)
            w.judged_both += int(e.needed and e.took_over)
        elif isinstance(e, TakeoverRequested):
            w.takeovers += 1
            self._end_stretch()
        elif isinstance(e, EpisodeEnded):
            self._end_stretch()
        elif isinstance(e, SegmentFinished):
            if e.evaluation is not None:
                w.answers += 1
                w.answers_yes += int(e.evaluation)
            if e.evaluation_truth is not None:
                w.truths += 1
                w.truths_yes += int(e.evaluation_truth)
                w.reasons.update(e.truth_reasons)
            self.takeovers.append({
                "segment": e.segment,
                "start_step": e.start_step,
                "length": e.length,
                "evaluation": "" if e.evaluation is None else e.evaluation,
                "evaluation_truth": "" if e.evaluation_truth is None else e.evaluation_truth,
                "truth_reasons": "+".join(e.truth_reasons),
                "preference": "" if e.preference is None else e.preference,
            })

    def _end_stretch(self) -> None:
        if self._stretch > 0:
            self._w.stretches.append(self._stretch)
        self._stretch = 0

    def row(self, stats: Any) -> dict[str, Any]:
        """The current window's figures (``stats``: the loop's LoopStats); starts a new window."""
        w = self._w
        pen_written = stats.learner_transitions - self._pen0[0]
        pen_neg = stats.learner_penalised - self._pen0[1]
        self._pen0 = (stats.learner_transitions, stats.learner_penalised)
        gaps = w.gaps
        mean_gap = sum(gaps) / len(gaps) if gaps else math.nan
        std_gap = math.sqrt(sum((g - mean_gap) ** 2 for g in gaps) / len(gaps)) if gaps else math.nan
        row = {
            "window_attention_rate": _ratio(w.human, w.steps),
            "window_takeovers": w.takeovers,
            "window_judged_needed": _ratio(w.answers_yes, w.answers),
            "window_truly_needed": _ratio(w.truths_yes, w.truths),
            "window_penalised_share": _ratio(pen_neg, pen_written),
            "mean_stretch": sum(w.stretches) / len(w.stretches) if w.stretches else math.nan,
            "learner_speed": _ratio(w.speed_sum, w.speed_n),
            "learner_progress": _ratio(100.0 * w.progress, w.progress_steps),
            "agent_failures": w.failures,
            "gate_gap_mean": mean_gap,
            "gate_gap_std": std_gap,
            "gate_gap_positive": _ratio(sum(g > 0 for g in gaps), len(gaps)),
            "mean_gate_tendency": _ratio(w.tendency_sum, len(gaps)),
            "truth_reasons": json.dumps(dict(sorted(w.reasons.items()))) if w.reasons else "",
            "window_decision_recall": _ratio(w.judged_both, w.judged_needed),
            "window_decision_precision": _ratio(w.judged_both, w.judged_taken),
        }
        self._w = _Window()
        return {k: (round(v, 5) if isinstance(v, float) and v == v else ("" if isinstance(v, float) else v))
                for k, v in row.items()}

    def write_takeovers(self, path: Path, append: bool = False) -> None:
        with path.open("a" if append else "w", newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=TAKEOVER_FIELDS)
            if fh.tell() == 0:
                writer.writeheader()
            writer.writerows(self.takeovers)
        self.takeovers = []


def _ratio(a: float, b: float) -> float:
    return a / b if b else math.nan


def plot_diagnostics(train_log: Path, out_png: Path, title: str = "") -> None:
    """DIR/diagnostics.png from DIR/train_log.csv: attention and labels, D_l penalties and stretches,
    the learner's speed and progress, the gate's Q-gap."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    with train_log.open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    if not rows:
        return

    def col(name: str) -> list[float]:
        return [float(r[name]) if r.get(name) not in (None, "") else math.nan for r in rows]

    x = col("env_step")
    fig, axes = plt.subplots(2, 2, figsize=(11, 7), sharex=True)
    ax = axes[0][0]
    ax.plot(x, col("window_attention_rate"), label="attention (window)")
    ax.plot(x, col("window_judged_needed"), label="judged needed (answers)")
    ax.plot(x, col("window_truly_needed"), label="truly needed (ground truth)", linestyle="--")
    ax.set_ylim(-0.02, 1.02)
    ax.set_title("gate: attention and its labels")
    ax.legend(fontsize=8)
    ax = axes[0][1]
    ax.plot(x, col("window_penalised_share"), label="D_l share with r_pi = -1")
    ax.set_ylim(-0.02, 1.02)
    ax2 = ax.twinx()
    ax2.plot(x, col("mean_stretch"), color="tab:orange", label="mean stretch (agent steps)")
    ax2.set_yscale("log")
    ax.set_title("learner: penalties and stretches of control")
    ax.legend(loc="upper left", fontsize=8)
    ax2.legend(loc="upper right", fontsize=8)
    ax = axes[1][0]
    ax.plot(x, col("learner_speed"), label="learner speed (m/s)")
    ax.plot(x, col("learner_progress"), label="route progress per 100 agent steps")
    ax.set_title("learner: does it drive?")
    ax.set_xlabel("env steps")
    ax.legend(fontsize=8)
    ax = axes[1][1]
    m, s = col("gate_gap_mean"), col("gate_gap_std")
    ax.plot(x, m, label="Q_g(s,1) - Q_g(s,0), mean")
    ax.fill_between(x, [a - b for a, b in zip(m, s, strict=True)], [a + b for a, b in zip(m, s, strict=True)],
                    alpha=0.25, label="± std")
    ax.axhline(0.0, color="k", linewidth=0.5)
    ax.set_title("gate: value gap on the agent's steps")
    ax.set_xlabel("env steps")
    ax.legend(fontsize=8)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(out_png, dpi=90)
    plt.close(fig)
