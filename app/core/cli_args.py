"""Ranges of the numeric command-line flags: every one has a range, checked when parsed.

A value outside it (or not a number) is a user error: ``main.py`` prints one line naming
the flag, its range and the value, and exits 2, before anything is written. 0 is allowed
where it means something (no practice block, no test episodes) and refused where it does
not (a block of 0 steps).
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable

MAX_SEED = 1_000_000
"""Seeds are 0..MAX_SEED (block seeds are derived as seed * 1000 + block index)."""
MAX_ENV_STEPS = 10_000_000
"""An upper bound on any step budget (the paper's blocks are 20,000 steps)."""
MAX_EPISODES = 10_000
MAX_ID = 2**31 - 1


def shorten(text: str, limit: int = 60) -> str:
    """At most ``limit`` characters of user input in a message (a 100 KB value is not echoed)."""
    return text if len(text) <= limit else f"{text[:limit]}... ({len(text)} characters)"


def int_in(lo: int, hi: int) -> Callable[[str], int]:
    """argparse type: an integer in [lo, hi]."""

    def parse(text: str) -> int:
        try:
            value = int(text, 10)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer from {lo} to {hi}, got {shorten(text)!r}") from None
        if not lo <= value <= hi:
            raise argparse.ArgumentTypeError(f"must be from {lo} to {hi}, got {value}")
        return value

    parse.__name__ = "integer"
    return parse


def float_in(lo: float, hi: float, lo_open: bool = False) -> Callable[[str], float]:
    """argparse type: a finite number in [lo, hi] (or (lo, hi] with ``lo_open``)."""

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number, got {shorten(text)!r}") from None
        low_ok = value > lo if lo_open else value >= lo
        if not math.isfinite(value) or not low_ok or value > hi:
            raise argparse.ArgumentTypeError(f"must be {'above' if lo_open else 'at least'} {lo} and at most {hi},"
                                             f" got {shorten(text)}")
        return value

    parse.__name__ = "number"
    return parse


seed = int_in(0, MAX_SEED)
block_steps = int_in(1, MAX_ENV_STEPS)
practice_steps = int_in(0, MAX_ENV_STEPS)
episodes = int_in(0, MAX_EPISODES)
steps_or_zero = int_in(0, MAX_ENV_STEPS)
row_id = int_in(1, MAX_ID)
