"""agsa/table4.py: one run's Table 4 row and the rows over runs (mean ± sample std, ddof = 1)."""

import math

import numpy as np
import pytest

from agsa import table4


def _metrics(env_steps: int, control: int, succ: float, **train) -> dict:
    return {"env_steps": env_steps, "train": {"human_control_steps": control, "total_safety_cost": 3.0, **train},
            "test": {"episodic_return": 10.0, "episodic_cost": 1.0, "success_rate": succ, "route_completion": 0.5}}


def test_human_involvement_counts_monitoring_when_human_gated():
    assert table4.human_involvement(100, 30, human_gated=True) == 100
    assert table4.human_involvement(100, 30, human_gated=False) == 30
    # Without the runner's count (an old metrics.json), the gating decides; with it, the count is used.
    assert table4.run_row_from_metrics(_metrics(100, 30, 0.0), human_gated=True).attention_rate == 1.0
    row = table4.run_row_from_metrics(_metrics(100, 30, 0.0, human_involvement_steps=40), human_gated=True)
    assert row.human_involvement_steps == 40 and row.participant_control_steps == 30
    assert math.isnan(row.participant_alone_return)


def test_spread_is_the_sample_std_and_one_run_has_none():
    runs = [table4.run_row_from_metrics(_metrics(100, c, s), False) for c, s in ((10, 0.0), (20, 0.5), (60, 1.0))]
    st = table4.summarise(runs)
    assert st["test_success_rate"].mean == 0.5
    assert st["test_success_rate"].std == pytest.approx(np.std([0.0, 0.5, 1.0], ddof=1))
    assert st["human_involvement_steps"].n == 3 and st["env_steps"].std == 0.0
    one = table4.summarise(runs[:1])["test_success_rate"]
    assert one.n == 1 and math.isnan(one.std) and table4.fmt(one) == "0.00"
    assert table4.fmt(table4.mean_std([None, float("nan")])) == "-"
    assert "ddof = 1" in table4.std_caption("seeds")
