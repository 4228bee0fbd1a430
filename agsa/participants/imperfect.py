"""What the simulated participants share: a profile's seeded imperfections (paper §4: imperfect people).

The driving participant (simulated.py) and the MuJoCo proxy human (mujoco.py) differ in how they act
and judge; both answer with the same errors: evaluations wrong with probability 1 - accuracy
(accuracy falling with fatigue), preferences replaced by another answer with ``preference_noise``.
Each kind of draw has its own RNG stream, so changing one imperfection leaves the others' draws alone.
"""

from __future__ import annotations

from collections import deque
from typing import Any

import numpy as np

from agsa.participants.base import DriveContext, Segment

PREFERENCE_ANSWERS = (0.0, 0.5, 1.0)


class ImperfectParticipant:
    """Seeded RNGs, fatigue and the noisy answers; subclasses give ``takeover_needed``, ``true_preference``
    and how they act. ``profile`` needs eval_accuracy, preference_noise and fatigue_per_1k_steps."""

    profile: Any

    def __init__(self, seed: int) -> None:
        act_ss, eval_ss, pref_ss, mon_ss = np.random.SeedSequence(seed).spawn(4)
        self._act_rng = np.random.default_rng(act_ss)
        self._eval_rng = np.random.default_rng(eval_ss)
        self._pref_rng = np.random.default_rng(pref_ss)
        self._mon_rng = np.random.default_rng(mon_ss)
        self._queue: deque[np.ndarray] = deque()
        """Actions seen but not yet applied (reaction delay)."""
        self._last_act_step = -10

    def takeover_needed(self, ctx: DriveContext) -> bool:
        raise NotImplementedError

    def true_preference(self, current: Segment, previous: Segment) -> float:
        raise NotImplementedError

    # -- imperfections ------------------------------------------------------------------
    def fatigue(self, env_step: int) -> float:
        return self.profile.fatigue_per_1k_steps * env_step / 1000.0

    def eval_accuracy(self, env_step: int) -> float:
        return float(np.clip(self.profile.eval_accuracy - self.fatigue(env_step), 0.5, 1.0))

    def evaluate(self, ctx: DriveContext) -> int:
        truth = self.takeover_needed(ctx)
        correct = self._eval_rng.random() < self.eval_accuracy(ctx.env_step)
        return int(truth if correct else not truth)

    def prefer(self, current: Segment, previous: Segment) -> float:
        truth = self.true_preference(current, previous)
        if self._pref_rng.random() < self.profile.preference_noise:
            others = [p for p in PREFERENCE_ANSWERS if p != truth]
            return float(others[self._pref_rng.integers(len(others))])
        return truth
