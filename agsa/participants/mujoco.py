"""Simulated MuJoCo participants (paper §4.1, Appendix C.1): a neural expert as the proxy human.

The expert is a SAC actor with its own twin critic, trained with the project's SAC on the task's
reward and saved where it first reached a level's D4RL-normalised score (``experts/``,
benchmarks/train_mujoco_expert.py). Ground truth, defined here and nowhere else for MuJoCo:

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
from collections import deque
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np
import torch

from agsa.config import ConfigError
from agsa.nets import GaussianActor, TwinCritic
from agsa.participants.base import DriveContext, GroundTruth
from agsa.participants.imperfect import ImperfectParticipant

MUJOCO_PROFILES_FILE = Path(__file__).with_name("mujoco_profiles.toml")
EXPERTS_DIR = Path(__file__).with_name("experts")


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

    def __post_init__(self) -> None:
        for f in ("eval_accuracy", "preference_noise", "monitoring_lapse"):
            v = getattr(self, f)
            if not 0.0 <= v <= 1.0:
                raise ConfigError(f"profile '{self.name}': {f} must be in [0, 1], got {v}")
        if self.reaction_delay < 0 or self.action_noise < 0 or self.value_margin < 0:
            raise ConfigError(f"profile '{self.name}': reaction_delay, action_noise and value_margin must be >= 0")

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
    def q_value(self, obs: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """min(Q_1, Q_2)(s, a) of the expert's critic for each row of `actions` (n, act_dim) -> (n,)."""
        a = torch.as_tensor(np.atleast_2d(actions), dtype=torch.float32).clamp(-1.0, 1.0)
        s = torch.as_tensor(obs, dtype=torch.float32).reshape(1, -1).expand(a.shape[0], -1)
        q1, q2 = self.qf(s, a)
        return torch.min(q1, q2).squeeze(1).numpy()


def load_expert(path: Path) -> Expert:
    """An expert file of benchmarks/train_mujoco_expert.py (actor, critic, hidden widths, provenance)."""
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

    def __init__(self, profile: MujocoProfile, seed: int = 0, expert: Expert | None = None) -> None:
        super().__init__(seed)
        self.profile = profile
        self.name = f"sim:{profile.name}"
        self.expert = expert if expert is not None else load_expert(profile.expert_path)
        self.env_id = self.expert.env_id
        """The task the expert was trained on; the runner refuses any other environment."""

    # -- ground truth ---------------------------------------------------------------------
    def value_gap(self, obs: np.ndarray, agent_action: np.ndarray) -> float:
        """Q^pi(s, pi^human(s)) - Q^pi(s, pi_l(s)) with the expert's critic."""
        # Two batch-of-one passes, not one batch of two: rows of one batch may take different SIMD paths
        # (measured: 1.5e-5 apart for identical rows), and the expert's own action must compare equal.
        q_h = self.expert.q_value(obs, self.expert.action(obs)[None])[0]
        q_l = self.expert.q_value(obs, np.asarray(agent_action, np.float32)[None])[0]
        return float(q_h - q_l)

    def takeover_needed(self, ctx: DriveContext) -> bool:
        """Appendix C.1: the expert's action is worth more than the learner's under the expert's Q^pi."""
        return self.value_gap(ctx.obs, ctx.agent_action) > self.profile.value_margin

    # -- Participant protocol (true_preference, begin_episode: ImperfectParticipant) --------------
    def act(self, ctx: DriveContext) -> np.ndarray:
        mean = self.expert.action(ctx.obs).astype(np.float64)
        d = self.profile.reaction_delay
        if ctx.env_step - self._last_act_step > 1:
            # Taking over: until the delayed view catches up, the actuators hold the learner's action.
            self._queue = deque([np.asarray(ctx.agent_action, dtype=np.float64)] * d, maxlen=d + 1)
        self._last_act_step = ctx.env_step
        self._queue.append(mean)
        seen = self._queue.popleft() if len(self._queue) > d else mean
        noise = self.profile.action_noise + self.fatigue(ctx.env_step)
        action = seen + self._act_rng.normal(0.0, noise, size=seen.shape) if noise > 0 else seen
        return np.clip(action, -1.0, 1.0).astype(np.float32)

    def true_evaluation(self, ctx: DriveContext) -> GroundTruth:
        """The value comparison before the profile's errors (logged beside the answer)."""
        return GroundTruth(self.takeover_needed(ctx), ("value",))

    def wants_takeover(self, ctx: DriveContext) -> bool:
        """Human-gated (RLIF): the same value comparison, with the profile's monitoring lapses."""
        lapse = min(1.0, self.profile.monitoring_lapse + self.fatigue(ctx.env_step))
        if lapse > 0 and self._mon_rng.random() < lapse:
            return False
        return self.takeover_needed(ctx)

    # -- checkpoints (the loop saves a simulated participant's RNGs between episodes) -----------
    def state_dict(self) -> dict[str, Any]:
        rngs = (self._act_rng, self._eval_rng, self._pref_rng, self._mon_rng)
        return {"rngs": [r.bit_generator.state for r in rngs]}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        for r, s in zip((self._act_rng, self._eval_rng, self._pref_rng, self._mon_rng), state["rngs"], strict=True):
            r.bit_generator.state = s
        self.begin_episode()
