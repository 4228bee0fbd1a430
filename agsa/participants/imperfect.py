"""What the simulated participants share: a profile's seeded imperfections (paper §4: imperfect people).

The driving participant (simulated.py) and the MuJoCo proxy human (mujoco.py) differ only in their expert
(what action they mean to take, ``intended_action``) and in their judgement of "takeover needed" (a
``Judgement``, agsa/participants/judgement.py). Everything else is here, once: the reaction delay and the
action noise, monitoring lapses, evaluations wrong with probability 1 - accuracy (accuracy falling with
fatigue), preferences replaced by another answer with ``preference_noise``. Each kind of draw has its own
RNG stream, so changing one imperfection leaves the others' draws alone; a draw is made only where its
probability or size is above zero.
"""

from __future__ import annotations

from collections import deque
from typing import Any

import numpy as np

from agsa.participants.base import DriveContext, GroundTruth, Segment

PREFERENCE_ANSWERS = (0.0, 0.5, 1.0)


class ImperfectParticipant:
    """Seeded RNGs, fatigue, the noisy answers and the segment-reward preference; subclasses give
    ``takeover_needed`` and how they act. ``profile`` needs eval_accuracy, preference_noise,
    fatigue_per_1k_steps and preference_tie_margin."""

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

    judgement: Any
    """The profile's rule for "takeover needed" (agsa/participants/judgement.py)."""

    def intended_action(self, ctx: DriveContext) -> np.ndarray:
        """The action the participant means to take at ``ctx`` (float64), before delay and noise."""
        raise NotImplementedError

    # -- ground truth: the judgement ---------------------------------------------------------
    def takeover_needed(self, ctx: DriveContext) -> bool:
        return self.judgement.judge(ctx).needed

    def true_evaluation(self, ctx: DriveContext) -> GroundTruth:
        """I(s_t) before the profile's errors, with the judgement's reasons: logged beside the answer."""
        return self.judgement.judge(ctx)

    # -- the Participant protocol's acts and decisions -------------------------------------
    def act(self, ctx: DriveContext) -> np.ndarray:
        """The intended action through the reaction delay, plus the profile's noise, clipped to [-1, 1]."""
        intended = self.intended_action(ctx)
        d = self.profile.reaction_delay
        if ctx.env_step - self._last_act_step > 1:
            # Taking over: until the delayed view catches up, the actuators hold the learner's action.
            self._queue = deque([np.asarray(ctx.agent_action, dtype=np.float64)] * d, maxlen=d + 1)
        self._last_act_step = ctx.env_step
        self._queue.append(intended)
        seen = self._queue.popleft() if len(self._queue) > d else intended
        noise = self.profile.action_noise + self.fatigue(ctx.env_step)
        action = seen + self._act_rng.normal(0.0, noise, size=seen.shape) if noise > 0 else seen
        return np.clip(action, -1.0, 1.0).astype(np.float32)

    def wants_takeover(self, ctx: DriveContext) -> bool:
        """Human-gated: the judgement's takeover decision, unless the participant's attention lapses."""
        if self.lapses(ctx):
            return False
        return self.judgement.takeover(ctx, self._mon_rng)

    def lapses(self, ctx: DriveContext) -> bool:
        """The monitoring-lapse coin (``monitoring_lapse`` plus fatigue) on the monitoring stream."""
        lapse = min(1.0, self.profile.monitoring_lapse + self.fatigue(ctx.env_step))
        return lapse > 0 and bool(self._mon_rng.random() < lapse)

    def true_preference(self, current: Segment, previous: Segment) -> float:
        """Ground truth: the segment with the larger environment return is better; within the profile's
        ``preference_tie_margin`` they are equal (0.5). The same rule for both kinds of participant."""
        diff = float(np.sum(current.env_rewards) - np.sum(previous.env_rewards))
        m = self.profile.preference_tie_margin
        return 1.0 if diff > m else (0.0 if diff < -m else 0.5)

    def begin_episode(self) -> None:
        """A new episode: no action is still on its way to the car."""
        self._queue.clear()
        self._last_act_step = -10

    # -- checkpoints (the loop saves a simulated participant's state between episodes) -----------
    RNG_NAMES: tuple[str, ...] = ("_act_rng", "_eval_rng", "_pref_rng", "_mon_rng")
    """The draws' streams, in the order state_dict() lists them (a subclass may add streams at the end)."""

    def state_dict(self) -> dict[str, Any]:
        """The RNG streams and the reaction-delay queue: what changes as the participant acts. The profile
        and the judgement are configuration, rebuilt from the run's spec. (Pickling ``__dict__`` instead
        took the judgement's bound methods along, which unpickle onto an empty copy of the participant.)"""
        return {"rngs": [getattr(self, n).bit_generator.state for n in self.RNG_NAMES],
                "queue": [a.tolist() for a in self._queue], "last_act_step": self._last_act_step}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        # A checkpoint from before a stream was added has fewer; the newer ones then start from the seed.
        for n, s in zip(self.RNG_NAMES, state["rngs"], strict=False):
            getattr(self, n).bit_generator.state = s
        self.begin_episode()
        if "queue" in state:  # older checkpoints were taken between episodes, with nothing queued
            self._queue.extend(np.asarray(a, np.float64) for a in state["queue"])
            self._last_act_step = int(state["last_act_step"])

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
