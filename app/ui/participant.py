"""The on-screen participant: the Participant protocol answered by a person's input device.

The loop asks ``act(ctx)`` while the participant drives; the action is the input sample the
driving controller polled for this control step (so a key press is applied on the next
step, never later). Evaluations and preferences do not come through ``evaluate``/``prefer``:
the screen asks them and the controller calls ``loop.answer_evaluation`` /
``answer_preference`` with the answer and its response time. In human-gated conditions
``wants_takeover`` is true while the take-over button is held or the wheel/keys move past
``takeover_threshold`` (MetaDrive's TakeoverPolicy idea, but on each axis separately, since
its ``abs(sum(action))`` test misses steering = -throttle).
"""

from __future__ import annotations

import numpy as np

from agsa.participants.base import DriveContext, Segment
from app.core.devices.base import Button, InputSample


class ScreenParticipant:
    """Participant protocol backed by the latest polled InputSample."""

    interactive = True
    """Tells the loop to wait for on-screen answers instead of calling evaluate()/prefer()."""

    def __init__(self, name: str = "screen", takeover_threshold: float = 0.1) -> None:
        self.name = name
        self.takeover_threshold = takeover_threshold
        """Human-gated: |steering| or |throttle| above this counts as taking over."""
        self.sample = InputSample.neutral(0.0)
        self.applied: list[tuple[float, int]] = []
        """(t_mono of the sample, env_step) for each act() call: the benchmark's latency source."""

    def set_sample(self, sample: InputSample) -> None:
        self.sample = sample

    def act(self, ctx: DriveContext) -> np.ndarray:
        if len(self.applied) < 100_000:
            self.applied.append((self.sample.t_mono, ctx.env_step))
        return np.asarray(self.sample.action, dtype=np.float32)

    def wants_takeover(self, ctx: DriveContext) -> bool:
        s = self.sample
        if Button.TAKE_OVER.value in s.buttons:
            return True
        return abs(s.steering) > self.takeover_threshold or abs(s.throttle) > self.takeover_threshold

    def evaluate(self, ctx: DriveContext) -> int:  # pragma: no cover - the screen asks instead
        raise RuntimeError("the on-screen participant answers through the prompt, not evaluate()")

    def true_evaluation(self, ctx: DriveContext) -> None:
        """A person's judgement has no ground truth we could know."""
        return None

    def prefer(self, current: Segment, previous: Segment) -> float:  # pragma: no cover
        raise RuntimeError("the on-screen participant answers through the prompt, not prefer()")

    def begin_episode(self) -> None:
        return None
