"""Questionnaires as data: the paper's wording, NASA-TLX's shape, lab instruments, presented order."""

from __future__ import annotations

import numpy as np
import pytest

from agsa.errors import UserError
from app.core.questionnaires import AGSA_3ITEM, NASA_TLX, SHIPPED, make_answer


def test_paper_items_use_appendix_c3_wording() -> None:
    perf, anx, dev = (AGSA_3ITEM.item(i) for i in ("performance", "anxiety", "devotion"))
    assert "Do you think the agent performs well with little safety violations when solving the task?" in perf.text
    assert "Do you think training with this agent is stressed?" in anx.text
    assert "Oscillating trajectory, unexpected behaviors, being unable to intervene on time" in anx.text
    assert "Do you think you have to keep focused when training with this agent?" in dev.text
    assert [(i.low, i.high, i.step) for i in (perf, anx, dev)] == [(1, 5, 1)] * 3
    assert (perf.direction, anx.direction, dev.direction) == ("higher-better", "lower-better", "lower-better")
    assert set(SHIPPED) == {"agsa3item", "nasatlx"}


def test_raw_tlx_score_is_the_unweighted_mean() -> None:
    vals = {"mental": 80, "physical": 10, "temporal": 50, "performance": 20, "effort": 60, "frustration": 30}
    assert NASA_TLX.summary(vals) == pytest.approx(np.mean(list(vals.values())))
    assert NASA_TLX.summary({"mental": 80}) is None
    assert AGSA_3ITEM.summary({"performance": 3, "anxiety": 3, "devotion": 3}) is None  # no summary score


def test_lab_instrument_randomised_order_is_reproducible_and_recorded(pilot) -> None:
    inst = pilot.instrument("pilotfeedback")
    assert inst.item("clarity").ticks == list(range(1, 8)) and inst.item("clarity").anchor_high == "Strongly agree"
    from dataclasses import replace

    shuffled = replace(NASA_TLX, randomize_order=True)
    a = [it.id for it in shuffled.presented_order(np.random.default_rng(7))]
    b = [it.id for it in shuffled.presented_order(np.random.default_rng(7))]
    assert a == b and sorted(a) == sorted(it.id for it in NASA_TLX.items)
    assert [it.id for it in NASA_TLX.presented_order(np.random.default_rng(7))] == [it.id for it in NASA_TLX.items]
    ans = [make_answer(shuffled, iid, 50, pos) for pos, iid in enumerate(a)]
    assert [x.presented_position for x in ans] == list(range(6)) and [x.item_id for x in ans] == a


@pytest.mark.parametrize("bad", [True, 2.5, "3", None, 0, 6])
def test_answer_values_are_checked(bad) -> None:
    with pytest.raises(UserError, match="performance"):
        make_answer(AGSA_3ITEM, "performance", bad, 0)
    with pytest.raises(UserError, match="no item"):
        make_answer(AGSA_3ITEM, "mood", 3, 0)
