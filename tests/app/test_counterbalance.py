"""Counterbalancing: Williams squares are balanced; the same number always gives the same order."""

from __future__ import annotations

from collections import Counter
from itertools import pairwise

import pytest

from app.core.counterbalance import latin_square_order, square_size, williams_rows


@pytest.mark.parametrize("n", [1, 2, 3, 4, 5, 6])
def test_williams_rows_are_latin_and_carryover_balanced(n: int) -> None:
    rows = williams_rows(n)
    assert len(rows) == (2 * n if n % 2 and n > 1 else n)
    for row in rows:
        assert sorted(row) == list(range(n))
    for pos in range(n):  # every condition at every position equally often
        counts = Counter(row[pos] for row in rows)
        assert len(set(counts.values())) == 1 and len(counts) == n
    if n > 1:  # every ordered pair (a then b) equally often
        pairs = Counter(p for row in rows for p in pairwise(row))
        assert len(pairs) == n * (n - 1) and len(set(pairs.values())) == 1


def test_every_order_equally_often_over_full_squares(paper) -> None:
    k = square_size(len(paper.conditions))
    orders = Counter(tuple(paper.order_for(num)) for num in range(1, 3 * k + 1))
    assert len(orders) == k and set(orders.values()) == {3}


def test_same_number_same_order(paper, pilot) -> None:
    for num in (1, 2, 7, 123):
        assert paper.order_for(num) == paper.order_for(num)
        assert sorted(paper.order_for(num)) == sorted(paper.conditions)
    assert pilot.order_for(1) != pilot.order_for(2)
    with pytest.raises(ValueError):
        latin_square_order(["a", "b"], 0)


def test_fixed_scheme(tmp_path, pilot) -> None:
    from app.core.protocol import load_protocol

    text = pilot.text.replace('scheme = "latin-square"', 'scheme = "fixed"\nfixed = ["pvp", "agsa"]')
    p = tmp_path / "fixed.toml"
    p.write_text(text)
    proto = load_protocol(p)
    assert [proto.order_for(i) for i in (1, 2, 3)] == [["pvp", "agsa"]] * 3
