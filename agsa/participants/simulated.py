"""Simulated participants: the PPO expert with seeded, named imperfections.

Ground truth, defined here and nowhere else:
- *Takeover needed* (I = 1), by the profile's ``judgement``:
  ``"danger"`` (default): what a person watching the road would call needed — about to leave the
  road or collide under the learner's proposed action, facing the wrong way, or stuck
  (agsa/participants/danger.py, with the profile's look-ahead and margin);
  ``"egpo"``: the expert's probability of the learning agent's action is below
  ``takeover_threshold`` (EGPO / PVP4Real's fake human: below 1 - 0.95), with the probability
  taken as the two-sided Gaussian tail mass (``expert.action_tail_probability``) and the expert's
  std floored at ``judgement_std_floor`` (its steering std is ~0.006, which would flag any
  deviation a person could not even see). The EGPO rule calls almost every action of an
  untrained learner "needed" (BENCHMARKS.md, "The gate's incentives").
  The same judgement answers I(s_t), decides human-gated takeovers (``wants_takeover``) and
  labels failure prediction's data.
- *Preference*: the paper simulates preferences by comparing environment rewards. p_t = 1 if
  R(sigma) - R(sigma') > tie_margin, 0 if < -tie_margin, else 0.5, where R is the sum of
  MetaDrive's step reward over the segment.
The profile then corrupts these answers: evaluation correct with probability ``eval_accuracy``,
preference replaced by a uniformly drawn *other* answer with probability ``preference_noise``.
Fatigue grows linearly with environment steps and worsens noise, accuracy and lapses.
"""

from __future__ import annotations

import tomllib
from collections import deque
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from agsa.config import ConfigError
from agsa.participants.base import DriveContext, GroundTruth
from agsa.participants.danger import DangerJudge
from agsa.participants.expert import action_tail_probability, expert_distribution
from agsa.participants.imperfect import ImperfectParticipant

PROFILES_FILE = Path(__file__).with_name("profiles.toml")
JUDGEMENTS = ("danger", "egpo")


@dataclass(frozen=True)
class Profile:
    """One simulated participant's skill and reliability (see profiles.toml)."""

    name: str
    description: str
    action_noise: float
    """Std of Gaussian noise on the expert's mean action."""
    reaction_delay: int
    """Control steps between seeing a state and acting on it."""
    eval_accuracy: float
    """Probability that I(s_t) is the ground truth."""
    preference_noise: float
    """Probability that p_t is replaced by a random other answer."""
    preference_tie_margin: float
    """Segment return difference below which the answer is 'about the same'."""
    monitoring_lapse: float
    """Human-gated: probability of missing a needed takeover at a step."""
    takeover_threshold: float
    """Tail probability of the agent's action under the expert below which a takeover is needed."""
    judgement_std_floor: float
    """Lower bound on the expert's std when judging an action: people cannot see tiny deviations."""
    fatigue_per_1k_steps: float
    """Linear fatigue per 1000 environment steps."""
    judgement: str = "danger"
    """How 'takeover needed' is decided: 'danger' (a person watching the road) or 'egpo'."""
    lookahead_s: float = 1.5
    """danger: how far ahead the participant extrapolates the car's motion (s)."""
    safety_margin_m: float = 0.2
    """danger: clearance from the road's edge and other objects the participant insists on (m)."""
    stuck_window_s: float = 3.0
    """danger: how long the car must stand before the participant calls it stuck (s)."""
    stuck_speed_ms: float = 1.0
    """danger: mean speed over that window (m/s) below which the car is not progressing. 1 m/s = standing;
    a higher value also calls a crawling car stuck (the issue's "stuck / not progressing along the route")."""

    def __post_init__(self) -> None:
        if self.judgement not in JUDGEMENTS:
            raise ConfigError(f"profile '{self.name}': judgement must be one of {JUDGEMENTS}, got {self.judgement!r}")
        if self.lookahead_s <= 0 or self.safety_margin_m < 0 or self.stuck_window_s <= 0 or self.stuck_speed_ms <= 0:
            raise ConfigError(f"profile '{self.name}': lookahead_s, stuck_window_s and stuck_speed_ms must be > 0, "
                              "safety_margin_m >= 0")
        for f in ("eval_accuracy", "preference_noise", "monitoring_lapse", "takeover_threshold"):
            v = getattr(self, f)
            if not 0.0 <= v <= 1.0:
                raise ConfigError(f"profile '{self.name}': {f} must be in [0, 1], got {v}")
        if self.reaction_delay < 0 or self.action_noise < 0:
            raise ConfigError(f"profile '{self.name}': reaction_delay and action_noise must be >= 0")


def load_profiles(path: Path = PROFILES_FILE) -> dict[str, Profile]:
    if not path.exists():
        raise ConfigError(f"participant profile file not found: {path}")
    with path.open("rb") as fh:
        raw = tomllib.load(fh)
    names = {f.name for f in fields(Profile)} - {"name"}
    optional = {"judgement", "lookahead_s", "safety_margin_m", "stuck_window_s", "stuck_speed_ms"}
    profiles = {}
    for name, table in raw.items():
        unknown = set(table) - names
        missing = names - set(table) - optional
        if unknown or missing:
            raise ConfigError(
                f"profile '{name}' in {path}: unknown keys {sorted(unknown)}, missing keys {sorted(missing)}"
            )
        profiles[name] = Profile(name=name, **table)
    return profiles


def load_profile(name: str, path: Path = PROFILES_FILE) -> Profile:
    profiles = load_profiles(path)
    if name not in profiles:
        raise ConfigError(f"unknown participant profile '{name}'; known: {', '.join(sorted(profiles))}")
    return profiles[name]


class SimulatedParticipant(ImperfectParticipant):
    """A Participant driven by MetaDrive's PPO expert with the profile's imperfections."""

    def __init__(self, profile: Profile, seed: int = 0) -> None:
        super().__init__(seed)
        self.profile = profile
        self.name = f"sim:{profile.name}"
        self.danger = DangerJudge(
            lookahead_s=profile.lookahead_s, margin_m=profile.safety_margin_m, stuck_window_s=profile.stuck_window_s,
            stuck_speed_ms=profile.stuck_speed_ms,
        )

    # -- ground truth ---------------------------------------------------------------------
    def takeover_needed(self, ctx: DriveContext) -> bool:
        """Ground truth: the profile's judgement (module doc)."""
        if self.profile.judgement == "danger":
            return self.danger.judge(ctx.env, ctx.agent_action).needed
        mean, std = expert_distribution(ctx.env.vehicle)
        std = np.maximum(std, self.profile.judgement_std_floor)
        return action_tail_probability(ctx.agent_action, mean, std) < self.profile.takeover_threshold

    # -- Participant protocol (true_preference, begin_episode: ImperfectParticipant) --------------
    def act(self, ctx: DriveContext) -> np.ndarray:
        mean, _ = expert_distribution(ctx.env.vehicle)
        d = self.profile.reaction_delay
        if ctx.env_step - self._last_act_step > 1:
            # Taking the wheel: until the delayed view catches up, hands hold the car's current action.
            self._queue = deque([np.asarray(ctx.agent_action, dtype=np.float64)] * d, maxlen=d + 1)
        self._last_act_step = ctx.env_step
        self._queue.append(mean)
        seen = self._queue.popleft() if len(self._queue) > d else mean
        noise = self.profile.action_noise + self.fatigue(ctx.env_step)
        action = seen + self._act_rng.normal(0.0, noise, size=seen.shape)
        return np.clip(action, -1.0, 1.0).astype(np.float32)

    def true_evaluation(self, ctx: DriveContext) -> GroundTruth:
        """I(s_t) before the profile's errors, with its reasons: logged beside the answer."""
        if self.profile.judgement == "danger":
            verdict = self.danger.judge(ctx.env, ctx.agent_action)
            return GroundTruth(verdict.needed, verdict.reasons)
        return GroundTruth(self.takeover_needed(ctx), ("egpo",))

    def wants_takeover(self, ctx: DriveContext) -> bool:
        lapse = min(1.0, self.profile.monitoring_lapse + self.fatigue(ctx.env_step))
        if self._mon_rng.random() < lapse:
            return False
        return self.takeover_needed(ctx)


def participant_names() -> list[str]:
    """Every simulated participant profile: the driving ones (profiles.toml) and the MuJoCo experts."""
    from agsa.participants.mujoco import load_mujoco_profiles

    return sorted(load_profiles()) + sorted(load_mujoco_profiles())


def check_participant(spec: str) -> None:
    """ConfigError naming the known profiles if `spec` is none of them, or one of its settings is bad
    (fail fast, before a run starts)."""
    name = spec.removeprefix("sim:").split(",")[0]
    if name not in participant_names():
        raise ConfigError(f"unknown participant profile '{name}'; known: {', '.join(participant_names())}")
    make_participant(spec)


def make_participant(spec: str, seed: int = 0) -> Any:
    """Build a simulated participant from 'expert-medium' or 'sim:expert-medium' (MetaDrive's PPO expert),
    or a MuJoCo expert profile such as 'hopper-medium' (agsa/participants/mujoco_profiles.toml).

    A driving profile's fields can be changed for one run after commas, e.g. 'expert-medium,stuck_speed_ms=3'
    (values are parsed as the field's type; an unknown field or a bad value raises ConfigError), so a
    study of one participant setting needs no edited profiles file.
    """
    from agsa.participants.mujoco import MujocoParticipant, load_mujoco_profiles

    name, *changes = spec.removeprefix("sim:").split(",")
    mujoco = load_mujoco_profiles()
    if name in mujoco:
        if changes:
            raise ConfigError(f"participant '{spec}': settings after commas apply to driving profiles only")
        return MujocoParticipant(mujoco[name], seed=seed)
    profile = load_profile(name)
    if changes:
        profile = _profile_with(profile, changes)
    return SimulatedParticipant(profile, seed=seed)


def _profile_with(profile: Profile, changes: list[str]) -> Profile:
    types = {f.name: f.type for f in fields(Profile)}
    current = {f.name: getattr(profile, f.name) for f in fields(Profile)}
    updates: dict[str, Any] = {}
    for change in changes:
        key, sep, raw = change.partition("=")
        key = key.strip()
        if not sep or key not in types or key in ("name", "description"):
            raise ConfigError(f"participant setting '{change}': expected FIELD=VALUE with FIELD one of "
                              f"{', '.join(sorted(set(types) - {'name', 'description'}))}")
        kind = type(current[key])
        try:
            updates[key] = kind(raw.strip()) if kind is not bool else raw.strip().lower() in ("1", "true", "yes")
        except ValueError as exc:
            raise ConfigError(f"participant setting '{change}': {exc}") from None
    return replace(profile, **updates)
