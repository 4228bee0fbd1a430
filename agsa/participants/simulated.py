"""Simulated participants: the PPO expert with seeded, named imperfections.

Ground truth, defined here and nowhere else:
- *Takeover needed* (I = 1): the profile's ``judgement`` table names a rule of
  agsa/participants/judgement.py with its settings: ``danger`` (default), what a person watching the road
  would call needed (agsa/participants/danger.py); ``egpo``, the expert's probability of the learner's
  action below a threshold, the expert's std floored; ``pvp-reference``, PVP's fake human. The EGPO rule
  calls almost every action of an untrained learner "needed" (BENCHMARKS.md, "The gate's incentives").
  The same judgement answers I(s_t), decides human-gated takeovers (``wants_takeover``) and labels
  failure prediction's data.
- *Preference*: the paper simulates preferences by comparing environment rewards. p_t = 1 if
  R(sigma) - R(sigma') > tie_margin, 0 if < -tie_margin, else 0.5, where R is the sum of
  MetaDrive's step reward over the segment.
The profile then corrupts these answers (agsa/participants/imperfect.py, shared with the MuJoCo
participant): evaluation correct with probability ``eval_accuracy``, preference replaced by a uniformly
drawn *other* answer with probability ``preference_noise``, reaction delay, action noise and monitoring
lapses. Fatigue grows linearly with environment steps and worsens noise, accuracy and lapses.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any, Literal

import numpy as np

from agsa.config import ConfigError
from agsa.participants.base import DriveContext
from agsa.participants.expert import expert_distribution
from agsa.participants.imperfect import ImperfectParticipant
from agsa.participants.judgement import JUDGEMENTS, Judgement, make_judgement

PROFILES_FILE = Path(__file__).with_name("profiles.toml")

OLD_JUDGEMENT_FIELDS = {"lookahead_s": "lookahead_s", "safety_margin_m": "safety_margin_m",
                        "stuck_window_s": "stuck_window_s", "stuck_speed_ms": "stuck_speed_ms",
                        "takeover_threshold": "threshold", "judgement_std_floor": "std_floor"}
"""Settings that were flat profile fields before each judgement got its own table (old name -> setting):
``--participant expert-medium,stuck_speed_ms=3`` still sets the judgement's ``stuck_speed_ms``."""


@dataclass(frozen=True)
class Profile:
    """One simulated participant's skill and reliability (see profiles.toml)."""

    name: str
    description: str
    action_noise: float
    """Std of Gaussian noise on the expert's action."""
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
    fatigue_per_1k_steps: float
    """Linear fatigue per 1000 environment steps."""
    judgement: dict[str, Any] = field(default_factory=lambda: {"name": "danger"})
    """The ``judgement`` table: ``name`` (danger, egpo, pvp-reference; agsa/participants/judgement.py) and
    that judgement's settings."""
    act: Literal["mean", "sample"] = "mean"
    """How the expert acts: its mean action, or a sample of its Gaussian (PVP's fake human)."""
    expert_std: tuple[float, ...] | None = None
    """The std of the expert's Gaussian per action axis (steering, throttle), fixed for every state; None:
    MetaDrive's expert's own state-dependent std. It is the Gaussian the participant samples from (``act =
    "sample"``) and the one the ``pvp-reference`` judgement scores the learner's action under. Why: PVP's fake
    human is its authors' own PPO expert, whose std is state-independent, sigma = (0.1365, 0.4583) (its
    log_std (-1.9915, -0.7803), metadriverse/pvp ``egpo/metadrive_pvp_20m_steps.zip``, pull-request refs,
    commit 933f9b1); MetaDrive's bundled expert steers with a median sigma of about 0.006, which makes the density
    rule take over any action not within about 0.03 of its steering (BENCHMARKS.md, "PVP's fake human")."""

    def __post_init__(self) -> None:
        for f in ("eval_accuracy", "preference_noise", "monitoring_lapse"):
            v = getattr(self, f)
            if not 0.0 <= v <= 1.0:
                raise ConfigError(f"profile '{self.name}': {f} must be in [0, 1], got {v}")
        if self.reaction_delay < 0 or self.action_noise < 0:
            raise ConfigError(f"profile '{self.name}': reaction_delay and action_noise must be >= 0")
        if self.act not in ("mean", "sample"):
            raise ConfigError(f"profile '{self.name}': act must be 'mean' or 'sample', got {self.act!r}")
        if self.expert_std is not None and (len(self.expert_std) != 2 or min(self.expert_std) <= 0):
            raise ConfigError(f"profile '{self.name}': expert_std must be two stds > 0 (steering, throttle), "
                              f"got {list(self.expert_std)}")
        # A bad judgement table fails when the profile is loaded, not at the first takeover.
        make_judgement(self.judgement, None, "metadrive", where=f"profile '{self.name}': ")


def load_profiles(path: Path = PROFILES_FILE) -> dict[str, Profile]:
    if not path.exists():
        raise ConfigError(f"participant profile file not found: {path}")
    with path.open("rb") as fh:
        raw = tomllib.load(fh)
    names = {f.name for f in fields(Profile)} - {"name"}
    optional = {"judgement", "act", "expert_std"}
    profiles = {}
    for name, table in raw.items():
        unknown = set(table) - names
        missing = names - set(table) - optional
        if unknown or missing:
            raise ConfigError(
                f"profile '{name}' in {path}: unknown keys {sorted(unknown)}, missing keys {sorted(missing)}"
            )
        if "expert_std" in table:
            table = {**table, "expert_std": tuple(float(v) for v in table["expert_std"])}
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
        self.judgement: Judgement = make_judgement(profile.judgement, self, "metadrive",
                                                   where=f"profile '{profile.name}': ")

    def expert_gaussian(self, vehicle: Any) -> tuple[np.ndarray, np.ndarray]:
        """Mean and std of the expert's Gaussian at the vehicle's state; the std fixed if the profile says so."""
        mean, std = expert_distribution(vehicle)
        if self.profile.expert_std is not None:
            std = np.asarray(self.profile.expert_std, np.float64)
        return mean, std

    def intended_action(self, ctx: DriveContext) -> np.ndarray:
        """The expert's mean action, or a sample of its Gaussian (profile ``act``)."""
        mean, std = self.expert_gaussian(ctx.env.vehicle)
        if self.profile.act == "sample":
            return mean + std * self._act_rng.standard_normal(mean.shape)
        return mean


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

    A profile's fields and its judgement's settings can be changed for one run after commas, e.g.
    'expert-medium,stuck_speed_ms=3' or 'hopper-medium-rlif,monitoring_lapse=0.5' (values are parsed as the
    field's type; an unknown field or a bad value raises ConfigError), so a study of one participant setting
    needs no edited profiles file.
    """
    from agsa.participants.mujoco import MujocoParticipant, load_mujoco_profiles

    name, *changes = spec.removeprefix("sim:").split(",")
    mujoco = load_mujoco_profiles()
    if name in mujoco:
        return MujocoParticipant(_profile_with(mujoco[name], changes) if changes else mujoco[name], seed=seed)
    profile = load_profile(name)
    if changes:
        profile = _profile_with(profile, changes)
    return SimulatedParticipant(profile, seed=seed)


def _profile_with(profile: Any, changes: list[str]) -> Any:
    """``profile`` (a driving ``Profile`` or a ``MujocoProfile``) with FIELD=VALUE changes: a profile field,
    ``judgement=NAME`` (that judgement with its default settings), or a setting of the profile's judgement
    (also by its old flat name). The changed profile is checked as a loaded one is (``__post_init__``)."""
    types = {f.name: f.type for f in fields(profile)}
    current = {f.name: getattr(profile, f.name) for f in fields(profile)}
    judgement = dict(profile.judgement)
    updates: dict[str, Any] = {}
    for change in changes:
        key, sep, raw = change.partition("=")
        key, raw = key.strip(), raw.strip()
        setting = OLD_JUDGEMENT_FIELDS.get(key, key)
        allowed = JUDGEMENTS[judgement["name"]][1] if judgement.get("name") in JUDGEMENTS else frozenset()
        if sep and key == "judgement":
            judgement = {"name": raw}
            continue
        if sep and setting in allowed:
            if isinstance(judgement.get(setting), str):  # a file name (rlif-reference's judge)
                judgement[setting] = raw
                continue
            try:
                judgement[setting] = float(raw)
            except ValueError as exc:
                raise ConfigError(f"participant setting '{change}': {exc}") from None
            continue
        if not sep or key not in types or key in ("name", "description", "judgement"):
            raise ConfigError(f"participant setting '{change}': expected FIELD=VALUE with FIELD one of "
                              f"{', '.join(sorted((set(types) - {'name', 'description'}) | set(allowed)))}")
        kind = type(current[key])
        try:
            if key == "expert_std":  # 'expert_std=0.1365/0.4583', or 'none' for the expert's own
                updates[key] = None if raw.lower() == "none" else tuple(float(v) for v in raw.split("/"))
            else:
                updates[key] = kind(raw) if kind is not bool else raw.lower() in ("1", "true", "yes")
        except ValueError as exc:
            raise ConfigError(f"participant setting '{change}': {exc}") from None
    return replace(profile, **updates, judgement=judgement)
