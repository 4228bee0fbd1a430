"""Table 4 of the paper (§4.2), computed in one place: one run's row, and the rows over runs.

Training: human involvement steps (and the attention rate, involvement / environment steps),
environment steps, total safety cost. Testing, the learning agent alone on the held-out maps:
episodic return, episodic safety cost, success rate; and route completion (not in the paper's
table; it separates methods whose success rate is the same). Human involvement counts every step
of a human-gated condition (the participant monitors all the time, as the paper counts PVP and
RLIF at 1.0) and the participant's control steps otherwise.

The runner (agsa/runner.py) writes a run's row into metrics.json; the grid
(app/core/grid/aggregate.py) reads run folders into rows, the report (app/core/report_data.py)
builds them from the study database, and ``main.py simulate`` prints one.

Spread: **mean ± sample standard deviation (ddof = 1)** over the runs of a row (seeds in the grid,
participants' blocks in the report). The runs are a small sample of the seeds or participants one
could have drawn, and the spread is read as that of the population: the population std (ddof = 0)
understates it, by a factor sqrt(2/3) ~ 0.82 with the paper's 3 seeds. It is also the convention of
Table 5 (questionnaires) in the report, so one report has one convention. A row of one run has no
spread: its std is NaN and it is rendered as the mean alone. Every rendering states this in its
caption (``std_caption``). The per-run test numbers in metrics.json, e.g. ``episodic_return_std``,
are spreads over one run's test episodes (agsa/evaluation.py ``EvalSummary``; no table shows them),
with the same convention.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass
from typing import Any, NamedTuple

STD_DDOF = 1
"""The one std convention of every Table 4 (and Table 5) and of the per-run test stds in metrics.json:
the sample std. See the module docstring."""

COLUMNS: list[tuple[str, str]] = [
    ("human_involvement_steps", "Human involvement steps"),
    ("attention_rate", "Attention rate"),
    ("env_steps", "Environment steps"),
    ("total_safety_cost", "Total safety cost"),
    ("test_return", "Test episodic return"),
    ("test_cost", "Test episodic safety cost"),
    ("test_success_rate", "Test success rate"),
]
"""The paper's Table 4 columns: (key of a RunRow, heading)."""

EXTRA: list[str] = ["test_route_completion", "participant_control_steps", "participant_alone_success_rate",
                    "participant_alone_return"]
"""Also summarised: test route completion, the participant's own control steps, and the participant
driving alone on the test maps (the grid's table.csv has them)."""


def std_caption(over: str) -> str:
    """The caption every rendering of a Table 4 (or 5) carries, e.g. ``std_caption("seeds")``."""
    return f"mean ± sample std (ddof = 1) over {over}; a row of one has no std (the mean alone)"


def human_involvement(env_steps: int, human_control_steps: int, human_gated: bool) -> int:
    """Table 4's 'human involvement steps': control steps, or every step when human-gated (monitoring)."""
    return int(env_steps if human_gated else human_control_steps)


@dataclass(frozen=True)
class RunRow:
    """The Table 4 quantities of one run (a grid cell, a study block). NaN where unknown."""

    human_involvement_steps: float
    attention_rate: float
    env_steps: float
    total_safety_cost: float
    test_return: float
    test_cost: float
    test_success_rate: float
    test_route_completion: float
    participant_control_steps: float
    participant_alone_success_rate: float = math.nan
    participant_alone_return: float = math.nan


def _f(x: Any) -> float:
    return math.nan if x is None else float(x)


def run_row(*, env_steps: float, human_control_steps: float, human_gated: bool, total_safety_cost: Any,
            test_return: Any, test_cost: Any, test_success_rate: Any, test_route_completion: Any = None,
            human_involvement_steps: Any = None, participant_alone: Mapping[str, Any] | None = None) -> RunRow:
    """One run's row; ``human_involvement_steps`` if already counted, else from the gating."""
    if human_involvement_steps is None:
        human_involvement_steps = human_involvement(int(env_steps), int(human_control_steps), human_gated)
    inv, env = float(human_involvement_steps), float(env_steps)
    alone = participant_alone or {}
    return RunRow(
        human_involvement_steps=inv,
        attention_rate=inv / env if env else math.nan,
        env_steps=env,
        total_safety_cost=_f(total_safety_cost),
        test_return=_f(test_return),
        test_cost=_f(test_cost),
        test_success_rate=_f(test_success_rate),
        test_route_completion=_f(test_route_completion),
        participant_control_steps=float(human_control_steps),
        participant_alone_success_rate=_f(alone.get("success_rate")),
        participant_alone_return=_f(alone.get("episodic_return")),
    )


def run_row_from_metrics(m: Mapping[str, Any], human_gated: bool) -> RunRow:
    """The row of one run's metrics.json (agsa/runner.py; folders of older versions read the same)."""
    train, test = m.get("train", {}), m.get("test", {})
    return run_row(
        env_steps=float(m.get("env_steps", 0)),
        human_control_steps=float(train.get("human_control_steps", 0)),
        human_gated=human_gated,
        human_involvement_steps=train.get("human_involvement_steps"),
        total_safety_cost=train.get("total_safety_cost"),
        test_return=test.get("episodic_return"),
        test_cost=test.get("episodic_cost"),
        test_success_rate=test.get("success_rate"),
        test_route_completion=test.get("route_completion"),
        participant_alone=m.get("participant_alone"),
    )


class Stat(NamedTuple):
    """Mean and sample std (ddof = 1; NaN with fewer than two values) of n finite values."""

    mean: float
    std: float
    n: int


def mean_std(xs: Iterable[float | None]) -> Stat:
    """Mean ± sample std of the finite values (None and NaN are left out)."""
    vals = [float(x) for x in xs if x is not None and math.isfinite(float(x))]
    n = len(vals)
    if n == 0:
        return Stat(math.nan, math.nan, 0)
    mu = sum(vals) / n
    if n <= STD_DDOF:
        return Stat(mu, math.nan, n)
    return Stat(mu, math.sqrt(sum((x - mu) ** 2 for x in vals) / (n - STD_DDOF)), n)


def summarise(runs: Sequence[RunRow]) -> dict[str, Stat]:
    """A Table 4 row over runs: every column of COLUMNS and EXTRA, mean ± sample std."""
    dicts = [asdict(r) for r in runs]
    return {key: mean_std([d[key] for d in dicts]) for key in [*(k for k, _ in COLUMNS), *EXTRA]}


def fmt(stat: Stat, digits: int = 2, empty: str = "-") -> str:
    """``mean ± std`` (the mean alone for a single run; ``empty`` for none)."""
    mu, sd, n = stat
    if n == 0 or math.isnan(mu):
        return empty
    if math.isnan(sd):
        return f"{mu:.{digits}f}"
    return f"{mu:.{digits}f} ± {sd:.{digits}f}"


def fmt_steps(x: float) -> str:
    """Step counts as the paper writes them: 7.9K, 20K, 840."""
    return f"{x / 1000:.1f}K" if x >= 1000 else f"{x:.0f}"


def run_summary(row: RunRow) -> str:
    """One run's row on one line (``main.py simulate``)."""
    return (
        f"human involvement {row.human_involvement_steps:.0f} steps (attention {row.attention_rate:.3f}), "
        f"env steps {row.env_steps:.0f}, training cost {row.total_safety_cost:.0f}; test: return "
        f"{row.test_return:.1f}, cost {row.test_cost:.2f}, success {row.test_success_rate:.2f}, "
        f"route completion {row.test_route_completion:.2f}"
    )
