"""Condition orders from the participant's number: Williams Latin squares or a fixed order.

The order is a pure function of the participant number (as in OpenSesame, where
the subject number drives counterbalancing), so the same number always gets the
same order and a lab can reproduce an assignment by hand. Numbers start at 1.

A Williams design is a Latin square in which every condition also follows every
other condition equally often (first-order carry-over balance). For an even number
of conditions ``n`` that takes ``n`` rows; for odd ``n`` the square and its mirror
image (``2n`` rows) are needed. Participants ``1..rows`` each get a different row,
so over any multiple of ``rows`` participants every order appears equally often.
"""

from __future__ import annotations

from collections.abc import Sequence


def williams_rows(n: int) -> list[list[int]]:
    """Rows of a Williams design over condition indices ``0..n-1``."""
    if n < 1:
        raise ValueError("need at least one condition")
    # First row 0, 1, n-1, 2, n-2, ...; every other row shifts it by one (mod n).
    first = [0]
    lo, hi = 1, n - 1
    take_lo = True
    while len(first) < n:
        if take_lo:
            first.append(lo)
            lo += 1
        else:
            first.append(hi)
            hi -= 1
        take_lo = not take_lo
    rows = [[(c + r) % n for c in first] for r in range(n)]
    if n % 2 == 1 and n > 1:
        rows += [list(reversed(row)) for row in rows]
    return rows


def latin_square_order(conditions: Sequence[str], participant_number: int) -> list[str]:
    """The Williams-design order of ``conditions`` for a participant (number >= 1)."""
    if participant_number < 1:
        raise ValueError(f"participant number must be >= 1, got {participant_number}")
    rows = williams_rows(len(conditions))
    row = rows[(participant_number - 1) % len(rows)]
    return [conditions[i] for i in row]


def square_size(n_conditions: int) -> int:
    """How many participants complete one full square (every order once)."""
    return len(williams_rows(n_conditions))
