"""Simulated MuJoCo participants (paper §4.1, Appendix C.1): a neural expert as the proxy human.

The expert is a SAC actor with its own twin critic, trained with the project's SAC on the task's
reward and saved where it first reached a level's D4RL-normalised score (``experts/``,
experiments/train_mujoco_expert.py). Ground truth, defined here and nowhere else for MuJoCo:

- *Acting*: the expert's mean action tanh(mu(s)), with the profile's noise and reaction delay.
- *Takeover needed* (I(s_t) = 1, and a human-gated takeover): the value comparison of Appendix C.1
  (RLIF, Luo et al. 2024),

      pi_g^human(s) = 1  iff  Q^pi(s, pi^human(s)) > Q^pi(s, pi_l(s)) + value_margin,

  with Q^pi the **expert's own SAC critic** (the minimum of its twin Q heads, the estimate SAC's
  actor maximises). That critic is the only value function of the expert policy there is: it was
  trained by SAC's soft policy evaluation of that very actor up to the checkpoint, so it is the
  paper's "value function of the expert policy". It is an imperfect judge on purpose, as in the
  paper (C.2: "value-gated intervention can be inaccurate"): trained on the expert's own replay
  data, it is least accurate exactly where a poor learner goes. pi^human(s) is the expert's mean
  action (its deterministic policy), so the expert's own action is never "needed" (equal values),
  and the comparison asks only what is compared at s_t: the learner's proposed (explored) action.
  ``value_margin`` = 0 is the paper's strict comparison.
- *Preference*: environment rewards of the two segments compared, as the paper does (§4.1, after
  Lee et al. 2021): p_t = 1 if R(sigma) - R(sigma') > tie margin, 0 if < -margin, else 0.5.

The profile's knobs are the driving profiles' where they mean the same thing (agsa/participants/
simulated.py): action noise, reaction delay, evaluation accuracy, preference noise and tie margin,
monitoring lapses (human-gated), fatigue. The paper's proxy humans have none of them (their
imperfection is the expert's level), so the shipped profiles set them to the perfect values.
"""

from __future__ import annotations

import tomllib
from collections.abc import Callable
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, Literal

import numpy as np
import torch

from agsa.config import ConfigError
from agsa.nets import GaussianActor, TwinCritic
from agsa.participants.base import DriveContext
from agsa.participants.imperfect import ImperfectParticipant
from agsa.participants.judgement import Judgement, ValueJudgement, make_judgement, sample_squashed_gaussian

MUJOCO_PROFILES_FILE = Path(__file__).with_name("mujoco_profiles.toml")
EXPERTS_DIR = Path(__file__).with_name("experts")
BLIND_SPOT_SEED = 0
"""Seed of the blind-spot participant's fixed direction v (the same for every run and profile of an action size)."""


@dataclass(frozen=True)
class MujocoProfile:
    """One MuJoCo proxy human: which expert, and the seeded imperfections (mujoco_profiles.toml)."""

    name: str
    description: str
    expert: str
    """Expert file under agsa/participants/experts/ (or an absolute path)."""
    action_noise: float = 0.0
    """Std of Gaussian noise added to the expert's mean action."""
    reaction_delay: int = 0
    """Control steps between seeing a state and acting on it."""
    eval_accuracy: float = 1.0
    """Probability that I(s_t) is the value comparison's verdict."""
    preference_noise: float = 0.0
    """Probability that p_t is replaced by a random other answer."""
    preference_tie_margin: float = 0.0
    """Segment return difference at or below which the answer is 'about the same'."""
    monitoring_lapse: float = 0.0
    """Human-gated: probability of missing a takeover the value comparison calls for, at a step."""
    value_margin: float = 0.0
    """Q^pi(s, a^h) must exceed Q^pi(s, a^pi) by more than this for 'needed' (0 = the paper's comparison)."""
    fatigue_per_1k_steps: float = 0.0
    """Linear fatigue per 1000 environment steps: added to noise and lapse, subtracted from accuracy."""
    lapse_pattern: Literal["random", "blind-spot"] = "random"
    """Human-gated: how takeovers are missed beyond ``monitoring_lapse``'s coin. ``random``: only by that coin
    (independent of what the learner does). ``blind-spot``: also, always, when the learner's action errs to one
    side of the judge's mean action, (a_l - a_J(s)) . v > 0 for a fixed unit vector v (``BLIND_SPOT_SEED``): half
    the directions an action can err in (the share of needed takeovers it removes is not measured), missed as a
    function of (s, a) that a learner can find. Also what ``wants_takeover`` tells a failure-prediction gate or the
    ``gate_oracle`` option; the verdict I(s_t) is untouched. Not a human model; a
    control for "does it matter how a gate's misses fall?" (BENCHMARKS.md, the failure-prediction gate)."""
    false_alarm_pattern: Literal["none", "one-side"] = "none"
    """Human-gated: takeovers the judgement does not call for. ``none``: only the judgement's own (RLIF's coin:
    0.05 of the actions it does not call needed). ``one-side``: also, when the learner's action errs to the side
    of the judge's mean action that ``lapse_pattern = "blind-spot"`` marks ((a_l - a_J(s)) . v > 0), a takeover
    with the chance the judgement gives a needed action (RLIF's 0.95; 1 without a coin), needed or not: false
    alarms as a function of (s, a), which a learner can move away from. After ``monitoring_lapse``'s coin;
    excludes the blind spot (the same side). Not a human model; the blind spot's counterpart, a control for "does
    it matter how a gate's false alarms fall?" (BENCHMARKS.md, "Misses the learner can find stop RLIF")."""
    act: Literal["mean", "sample"] = "mean"
    """How the expert acts: its mean action tanh(mu(s)), or a sample of its policy (RLIF's reference:
    ``intervene_policy(observation, deterministic=False)``)."""
    judgement: dict[str, Any] = field(default_factory=dict)
    """The ``[NAME.judgement]`` table: ``name`` (agsa/participants/judgement.py JUDGEMENTS; default
    ``value``, the paper text, with ``value_margin``) and that judgement's settings."""

    def __post_init__(self) -> None:
        for f in ("eval_accuracy", "preference_noise", "monitoring_lapse"):
            v = getattr(self, f)
            if not 0.0 <= v <= 1.0:
                raise ConfigError(f"profile '{self.name}': {f} must be in [0, 1], got {v}")
        if self.reaction_delay < 0 or self.action_noise < 0 or self.value_margin < 0:
            raise ConfigError(f"profile '{self.name}': reaction_delay, action_noise and value_margin must be >= 0")
        if self.act not in ("mean", "sample"):
            raise ConfigError(f"profile '{self.name}': act must be 'mean' or 'sample', got {self.act!r}")
        if self.lapse_pattern not in ("random", "blind-spot"):
            raise ConfigError(f"profile '{self.name}': lapse_pattern must be 'random' or 'blind-spot', "
                              f"got {self.lapse_pattern!r}")
        if self.false_alarm_pattern not in ("none", "one-side"):
            raise ConfigError(f"profile '{self.name}': false_alarm_pattern must be 'none' or 'one-side', "
                              f"got {self.false_alarm_pattern!r}")
        if self.false_alarm_pattern == "one-side" and self.lapse_pattern == "blind-spot":
            raise ConfigError(f"profile '{self.name}': false_alarm_pattern = 'one-side' and lapse_pattern = "
                              "'blind-spot' mark the same side; use one of them")

    @property
    def expert_path(self) -> Path:
        p = Path(self.expert)
        return p if p.is_absolute() else EXPERTS_DIR / p


def load_mujoco_profiles(path: Path = MUJOCO_PROFILES_FILE) -> dict[str, MujocoProfile]:
    with path.open("rb") as fh:
        raw = tomllib.load(fh)
    known = {f.name for f in fields(MujocoProfile)} - {"name"}
    out = {}
    for name, table in raw.items():
        unknown = set(table) - known
        if unknown or "expert" not in table or "description" not in table:
            raise ConfigError(f"profile '{name}' in {path}: unknown keys {sorted(unknown)} "
                              "(and 'expert' and 'description' are required)")
        out[name] = MujocoProfile(name=name, **table)
    return out


@dataclass
class Expert:
    """A trained SAC expert: its actor (the proxy human's policy) and its critic (its Q^pi)."""

    env_id: str
    actor: GaussianActor
    qf: TwinCritic
    meta: dict[str, Any]
    """Provenance: env steps, evaluation returns and score at the checkpoint, the command that made it."""

    @torch.no_grad()
    def action(self, obs: np.ndarray) -> np.ndarray:
        """The expert's mean action tanh(mu(s)), float32."""
        return self.actor.deterministic(torch.as_tensor(obs, dtype=torch.float32).reshape(1, -1))[0].numpy()

    @torch.no_grad()
    def sample_action(self, obs: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """A sample tanh(mu + sigma eps) of the expert's policy, eps drawn from ``rng``, float32."""
        mean, log_std = self.actor(torch.as_tensor(obs, dtype=torch.float32).reshape(1, -1))
        return sample_squashed_gaussian(mean[0].numpy(), log_std[0].numpy(), rng)

    @torch.no_grad()
    def q_value(self, obs: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """min(Q_1, Q_2)(s, a) of the expert's critic for each row of `actions` (n, act_dim) -> (n,)."""
        a = torch.as_tensor(np.atleast_2d(actions), dtype=torch.float32).clamp(-1.0, 1.0)
        s = torch.as_tensor(obs, dtype=torch.float32).reshape(1, -1).expand(a.shape[0], -1)
        q1, q2 = self.qf(s, a)
        return torch.min(q1, q2).squeeze(1).numpy()


def load_expert(path: Path) -> Expert:
    """An expert file of experiments/train_mujoco_expert.py (actor, critic, hidden widths, provenance)."""
    if not Path(path).is_file():
        raise ConfigError(f"expert file not found: {path}")
    payload = torch.load(path, map_location="cpu", weights_only=True)
    hidden = tuple(payload["hidden"])
    obs_dim = payload["actor"]["net.0.weight"].shape[1]
    act_dim = payload["actor"][f"net.{2 * len(hidden)}.weight"].shape[0] // 2
    actor, qf = GaussianActor(obs_dim, act_dim, hidden), TwinCritic(obs_dim, act_dim, hidden)
    actor.load_state_dict(payload["actor"])
    qf.load_state_dict(payload["qf"])
    actor.eval()
    qf.eval()
    meta = {k: v for k, v in payload.items() if k not in ("actor", "qf")}
    return Expert(str(payload["env_id"]), actor, qf, meta)


class MujocoParticipant(ImperfectParticipant):
    """A Participant acting with a MuJoCo expert and judging by its critic (module doc)."""

    def __init__(self, profile: MujocoProfile, seed: int = 0, expert: Expert | None = None,
                 load: Callable[[str], Expert] | None = None) -> None:
        super().__init__(seed)
        self.profile = profile
        self.name = f"sim:{profile.name}"
        self.expert = expert if expert is not None else load_expert(profile.expert_path)
        self.env_id = self.expert.env_id
        """The task the expert was trained on; the runner refuses any other environment."""
        # A fifth stream, spawned after the base class's four, so their draws stay what they were.
        self._judge_rng = np.random.default_rng(np.random.SeedSequence(seed).spawn(5)[4])
        self._load = load or (lambda f: load_expert(_expert_file(f)))
        settings = {"name": "value", **profile.judgement}
        if settings["name"] == "value":
            settings.setdefault("margin", profile.value_margin)  # the paper-text rule's setting, top level
        self.judgement: Judgement = make_judgement(settings, self, "mujoco", where=f"profile '{profile.name}': ")
        self._blind_direction: np.ndarray | None = None
        """The blind-spot participant's fixed direction v (``lapse_pattern``), configuration, not state."""

    @property
    def judge_rng(self) -> np.random.Generator:
        """The judgement's own stream (RLIF's reference action is a sample of the judge's policy)."""
        return self._judge_rng

    def load_expert(self, name: str) -> Expert:
        """An expert file by name (a fixed judge), under agsa/participants/experts/ unless absolute."""
        return self._load(name)

    def wants_takeover(self, ctx: DriveContext) -> bool:
        """The base rule (lapse coin, then the judgement's decision), after the profile's blind spot or one-sided
        false alarms if it has them."""
        if self.profile.lapse_pattern == "blind-spot" and self.in_blind_spot(ctx.obs, ctx.agent_action):
            return False
        if self.profile.false_alarm_pattern == "one-side" and self.in_blind_spot(ctx.obs, ctx.agent_action):
            if self.lapses(ctx):
                return False
            return bool(self._mon_rng.random() < getattr(self.judgement, "intervene_prob", 1.0))
        return super().wants_takeover(ctx)

    def in_blind_spot(self, obs: np.ndarray, agent_action: np.ndarray) -> bool:
        """(a_l - a_J(s)) . v > 0: the learner's action errs to the marked side of the judge's mean action, where
        a blind-spot participant never takes over (``lapse_pattern``) and a one-sided one always may
        (``false_alarm_pattern``)."""
        judge = getattr(self.judgement, "judge_expert", self.expert)
        a = np.asarray(agent_action, np.float32).reshape(-1)
        if self._blind_direction is None:  # drawn once, at the first decision (the action size is known there)
            v = np.random.default_rng(BLIND_SPOT_SEED).normal(size=a.shape[0])
            self._blind_direction = v / np.linalg.norm(v)
        return float(np.dot(a - judge.action(obs), self._blind_direction)) > 0.0

    # -- ground truth ---------------------------------------------------------------------
    def value_gap(self, obs: np.ndarray, agent_action: np.ndarray) -> float:
        """Q^pi(s, pi^human(s)) - Q^pi(s, pi_l(s)) with the expert's critic (the paper-text comparison)."""
        return ValueJudgement(self.expert).gap(obs, agent_action)

    def prior_policy(self) -> Callable[[np.ndarray], np.ndarray]:
        """The reference expert for prior data (option ``prior_expert_episodes``): the fixed judge where the
        judgement has one (RLIF's reference), else this participant's expert, by its mean action.

        The reference loads D4RL's expert trajectories (returns near D4RL's expert score, 100 normalised).
        Our high expert scores 96 by its mean action and about 60 by samples of its policy (measured:
        10 sampled episodes, mean return 1,948), so the mean is the closer stand-in for that data."""
        expert = getattr(self.judgement, "judge_expert", self.expert)
        return expert.action

    def intended_action(self, ctx: DriveContext) -> np.ndarray:
        """The expert's mean action, or a sample of its policy (profile ``act``)."""
        if self.profile.act == "sample":
            return self.expert.sample_action(ctx.obs, self._act_rng).astype(np.float64)
        return self.expert.action(ctx.obs).astype(np.float64)

    # -- checkpoints: ImperfectParticipant's, with the judge's stream fifth ---------------------
    RNG_NAMES = (*ImperfectParticipant.RNG_NAMES, "_judge_rng")


def _expert_file(name: str) -> Path:
    p = Path(name)
    return p if p.is_absolute() else EXPERTS_DIR / p
