"""Questionnaires as data: the shipped instruments and a lab's own Likert instruments.

Two instruments ship with the app:

* ``agsa-3item`` — the paper's user-study items (Appendix C.3): Performance (higher is
  better), Anxiety and Devotion (lower is better), each answered on 1-5. The wording is
  the paper's, kept verbatim apart from the anchors we add to the two ends of each
  scale (the paper gives only "Choices: 1, 2, 3, 4, 5").
* ``nasa-tlx`` — raw NASA-TLX: six subscales, 21 ticks stored as 0, 5, ..., 100,
  Performance anchored Good (0) to Poor (100), i.e. reversed with respect to the
  other five; the raw score is the unweighted mean of the six.

Every answer is stored with the instrument's version, the anchor labels the
participant saw and the position the item was presented at (jsPsych records the
presented order; so do we), so a later change of wording cannot silently mix data.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from agsa.errors import UserError

Direction = Literal["higher-better", "lower-better", "neutral"]


@dataclass(frozen=True)
class Item:
    """One rating item of an instrument."""

    id: str
    """Stable item identifier (column name in the export)."""
    text: str
    """The question exactly as shown to the participant."""
    low: int
    """Smallest value of the scale (stored as is)."""
    high: int
    """Largest value of the scale."""
    step: int = 1
    """Distance between two adjacent ticks (NASA-TLX: 5, giving 21 ticks on 0-100)."""
    anchor_low: str = ""
    """Label at the low end of the scale, as shown."""
    anchor_high: str = ""
    """Label at the high end of the scale, as shown."""
    direction: Direction = "neutral"
    """Which end is the desirable one, for tables in the report (Table 5: arrows)."""

    @property
    def ticks(self) -> list[int]:
        return list(range(self.low, self.high + 1, self.step))

    def check(self, value: int) -> int:
        """Return ``value`` as int if it is one of the scale's ticks, else raise UserError."""
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
            raise UserError(f"answer to '{self.id}' must be an integer tick, got {value!r}")
        v = int(value)
        if v not in self.ticks:
            raise UserError(f"answer to '{self.id}' must be one of {self.low}..{self.high} step {self.step}, got {v}")
        return v


@dataclass(frozen=True)
class Instrument:
    """A questionnaire: a versioned list of items shown together."""

    id: str
    """Identifier, also the phenotype file name in the export (``phenotype/<id>.tsv``)."""
    version: str
    """Bumped whenever wording, anchors or scale change."""
    title: str
    instructions: str
    items: tuple[Item, ...]
    randomize_order: bool = False
    """Present the items in a per-participant random order (the order is recorded)."""
    score: Literal["none", "mean"] = "none"
    """How a summary score is computed (NASA-TLX raw: the unweighted mean)."""
    source: str = ""
    """Where the wording comes from."""

    def item(self, item_id: str) -> Item:
        for it in self.items:
            if it.id == item_id:
                return it
        raise UserError(f"instrument '{self.id}' has no item '{item_id}'")

    def presented_order(self, rng: np.random.Generator | None) -> list[Item]:
        """The items in the order to present them; random only if the instrument asks and an rng is given."""
        items = list(self.items)
        if self.randomize_order and rng is not None:
            perm = rng.permutation(len(items))
            items = [items[i] for i in perm]
        return items

    def summary(self, values: dict[str, int]) -> float | None:
        """The instrument's summary score from item values (None if it has none or answers are missing)."""
        if self.score == "none" or any(it.id not in values for it in self.items):
            return None
        return float(np.mean([values[it.id] for it in self.items]))


@dataclass(frozen=True)
class Answer:
    """A participant's answer to one item, with everything needed to interpret it later."""

    instrument_id: str
    instrument_version: str
    item_id: str
    item_text: str
    value: int
    presented_position: int
    """0-based position at which the item was shown."""
    anchor_low: str
    anchor_high: str
    response_time_s: float | None = None
    extra: dict[str, str] = field(default_factory=dict)


def make_answer(inst: Instrument, item_id: str, value: int, position: int, rt_s: float | None = None) -> Answer:
    """Validate ``value`` against the item's scale and build the record to store."""
    it = inst.item(item_id)
    return Answer(
        instrument_id=inst.id,
        instrument_version=inst.version,
        item_id=it.id,
        item_text=it.text,
        value=it.check(value),
        presented_position=int(position),
        anchor_low=it.anchor_low,
        anchor_high=it.anchor_high,
        response_time_s=None if rt_s is None else float(rt_s),
    )


AGSA_3ITEM = Instrument(
    id="agsa3item",
    version="1",
    title="Your experience with this agent",
    instructions="Please answer each question about the block you have just finished.",
    source="AGSA paper, Appendix C.3 (wording verbatim; end labels added)",
    items=(
        Item(
            id="performance",
            text=(
                "Performance: Do you think the agent performs well with little safety violations "
                "when solving the task? The higher score the better."
            ),
            low=1,
            high=5,
            anchor_low="1 - performs badly",
            anchor_high="5 - performs well",
            direction="higher-better",
        ),
        Item(
            id="anxiety",
            text=(
                "Anxiety: Do you think training with this agent is stressed? The higher score the more "
                "fatigue and stress. A lower score means you are more relaxed. Anxiety might come from "
                "many sources: Oscillating trajectory, unexpected behaviors, being unable to intervene "
                "on time, etc."
            ),
            low=1,
            high=5,
            anchor_low="1 - relaxed",
            anchor_high="5 - stressed",
            direction="lower-better",
        ),
        Item(
            id="devotion",
            text=(
                "Devotion: Do you think you have to keep focused when training with this agent? The "
                "higher score the more concentrated. A lower score means you do not need to take "
                "special care of the training agent."
            ),
            low=1,
            high=5,
            anchor_low="1 - no special care needed",
            anchor_high="5 - had to stay focused",
            direction="lower-better",
        ),
    ),
)

NASA_TLX = Instrument(
    id="nasatlx",
    version="1",
    title="NASA Task Load Index (raw)",
    instructions=(
        "Rate the block you have just finished on each scale. Click the tick that matches your "
        "experience; there are 21 ticks on each scale."
    ),
    source="Hart & Staveland (1988); raw TLX (unweighted mean)",
    score="mean",
    items=(
        Item("mental", "Mental Demand: How mentally demanding was the task?", 0, 100, 5, "Very Low", "Very High",
             "lower-better"),
        Item("physical", "Physical Demand: How physically demanding was the task?", 0, 100, 5, "Very Low",
             "Very High", "lower-better"),
        Item("temporal", "Temporal Demand: How hurried or rushed was the pace of the task?", 0, 100, 5,
             "Very Low", "Very High", "lower-better"),
        # Performance is the one reversed scale: its left end is the good end.
        Item("performance", "Performance: How successful were you in accomplishing what you were asked to do?",
             0, 100, 5, "Perfect (Good)", "Failure (Poor)", "lower-better"),
        Item("effort", "Effort: How hard did you have to work to accomplish your level of performance?", 0, 100,
             5, "Very Low", "Very High", "lower-better"),
        Item("frustration", "Frustration: How insecure, discouraged, irritated, stressed, and annoyed were you?",
             0, 100, 5, "Very Low", "Very High", "lower-better"),
    ),
)

SHIPPED: dict[str, Instrument] = {AGSA_3ITEM.id: AGSA_3ITEM, NASA_TLX.id: NASA_TLX}
"""Instruments every protocol may name without defining them."""
