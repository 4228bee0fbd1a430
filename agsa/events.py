"""What the interaction loop emits: one frozen dataclass per kind of event.

``InteractionLoop`` (agsa/loop.py) returns these from every call and emits each on
``sig_event``; the block runner (agsa/block.py), the diagnostics, the recorder
(app/core/recorder.py) and the dashboard match on the types, never on names.
``Event`` is their union.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class EpisodeStarted:
    episode: int
    map_seed: int | None
    env_step: int


@dataclass(frozen=True)
class StepRecord:
    """Every executed control step."""

    env_step: int
    """Index of this step in the run (0-based)."""
    episode: int
    map_seed: int | None
    controller: str
    """'agent', 'human', or 'alert' (a slowed-alert coasting step, ``alert_step``; in no buffer)."""
    agent_action: np.ndarray
    """The learner's proposal at this state (its executed action when it drives)."""
    executed_action: np.ndarray
    gate_tendency: float
    gate_q0: float
    gate_q1: float
    cost: float
    reward: float
    """MetaDrive's reward: recorded, never used for training."""
    success: bool
    route_completion: float
    done: bool
    speed: float = math.nan
    """The car's speed after the step (m/s; NaN where the env does not report it)."""
    failure: bool = False
    """The step had a safety cost or ended the episode without success (``is_failure``)."""
    x: float = math.nan
    y: float = math.nan
    heading: float = math.nan
    """The car's pose after the step (world m, m, rad; NaN where the env does not report it), for replay."""


@dataclass(frozen=True)
class TakeoverRequested:
    env_step: int
    tendency: float
    takeover: int
    """Index of this takeover in the run."""


@dataclass(frozen=True)
class TakeoverWithdrawn:
    """The episode ended while the (slowed) alert waited: no segment, no questions."""

    takeover: int
    """Index of the withdrawn takeover (as in its TakeoverRequested)."""
    alert_steps: int
    """Steps the car coasted under the alert."""


@dataclass(frozen=True)
class SegmentFinished:
    segment: int
    start_step: int
    end_step: int
    """env_step after the segment's last step (exclusive)."""
    length: int
    evaluation: int | None
    """I(s_t); None when the condition does not ask it."""
    preference: float | None
    """p_t versus the previous segment; None for the first segment or when not asked."""
    evaluation_rt_s: float | None = None
    preference_rt_s: float | None = None
    evaluation_truth: int | None = None
    """The ground truth of I(s_t), where the participant is simulated (``true_evaluation``); never trained on."""
    truth_reasons: tuple[str, ...] = ()
    """Which of the judge's rules fired at s_t (simulated participants)."""


@dataclass(frozen=True)
class DecisionJudged:
    """A takeover decision beside the ground truth of "needed" for the proposed action (simulated participants,
    diagnostic option ``options.log_decision_truth``): one per agent step at which a takeover was allowed."""

    env_step: int
    took_over: bool
    """The decision taken (the gate's, or the participant's in a human-gated condition)."""
    needed: bool
    """The participant's judgement of the learner's proposal before its errors (``true_evaluation``)."""


@dataclass(frozen=True)
class EpisodeEnded:
    episode: int
    map_seed: int | None
    episodic_return: float
    episodic_cost: float
    success: bool
    route_completion: float
    length: int
    ended_in_takeover: bool
    human_steps: int
    takeovers: int


Event = (EpisodeStarted | StepRecord | TakeoverRequested | TakeoverWithdrawn | SegmentFinished | EpisodeEnded
         | DecisionJudged)
