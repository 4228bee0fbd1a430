"""Test-time rollouts on the held-out maps: the learning agent (or a participant) alone.

The paper reports every test metric from the learning agent alone, with no gating
and no human (§4). The same function scores a simulated participant driving alone,
the baseline the issue asks the learner to beat.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass, field, fields

import numpy as np

from agsa.participants.base import DriveContext, Participant
from agsa.sim.env import DrivingEnv
from agsa.table4 import STD_DDOF

Policy = Callable[[np.ndarray], np.ndarray]


@dataclass(frozen=True)
class EpisodeStats:
    map_seed: int
    episodic_return: float
    episodic_cost: float
    success: bool
    route_completion: float
    length: int


@dataclass(frozen=True)
class EvalSummary:
    """Means and stds over one run's test episodes (Table 4, 'Testing').

    Each ``*_std`` is the **sample std (ddof = 1)** over the episodes, the project's one convention
    (agsa/table4.py ``STD_DDOF``): the episodes are a sample of the maps one could test on. With a single
    episode there is no spread and the std is None (null in metrics.json, NULL in the study database).
    """

    episodes: int
    episodic_return: float
    episodic_return_std: float | None
    episodic_cost: float
    episodic_cost_std: float | None
    success_rate: float
    success_rate_std: float | None
    route_completion: float
    route_completion_std: float | None
    per_episode: tuple[EpisodeStats, ...] = field(default=(), compare=False, repr=False)
    """The episodes themselves, in map order (test_episodes.csv); not part of ``as_dict``."""

    @staticmethod
    def of(stats: list[EpisodeStats]) -> EvalSummary:
        def ms(xs: list[float]) -> tuple[float, float | None]:
            if not xs:  # no test episodes: no mean (and no numpy "Mean of empty slice" warning)
                return float("nan"), None
            a = np.asarray(xs, dtype=np.float64)
            return float(a.mean()), float(a.std(ddof=STD_DDOF)) if a.size > STD_DDOF else None

        r, rs = ms([s.episodic_return for s in stats])
        c, cs = ms([s.episodic_cost for s in stats])
        k, ks = ms([float(s.success) for s in stats])
        rc, rcs = ms([s.route_completion for s in stats])
        return EvalSummary(len(stats), r, rs, c, cs, k, ks, rc, rcs, tuple(stats))

    def as_dict(self) -> dict[str, float]:
        """The summary's figures (metrics.json's "test", the participant-alone cache), without the episodes."""
        return {f.name: getattr(self, f.name) for f in fields(self) if f.name != "per_episode"}

    def episode_rows(self) -> list[dict[str, float]]:
        """One dict per episode (EpisodeStats' fields, success as 0/1), for test_episodes.csv."""
        return [asdict(e) | {"success": int(e.success)} for e in self.per_episode]


def run_episode(env: DrivingEnv, act: Callable[[np.ndarray, int], np.ndarray], map_seed: int) -> EpisodeStats:
    obs = env.reset(map_seed)
    ret = cost = 0.0
    t = 0
    while True:
        res = env.step(act(obs, t))
        ret += res.reward
        cost += res.cost
        t += 1
        obs = res.obs
        if res.done:
            return EpisodeStats(map_seed, ret, cost, res.success, res.route_completion, t)


def evaluate_policy(env: DrivingEnv, policy: Policy, episodes: int) -> EvalSummary:
    """Deterministic policy alone on the first `episodes` test maps (in seed order)."""
    env.use_split("test")
    seeds = [env.cfg.test_maps.start_seed + i % env.cfg.test_maps.num_scenarios for i in range(episodes)]
    return EvalSummary.of([run_episode(env, lambda o, _t: policy(o), s) for s in seeds])


def evaluate_participant(env: DrivingEnv, participant: Participant, episodes: int) -> EvalSummary:
    """The participant driving alone on the same test maps."""
    env.use_split("test")
    seeds = [env.cfg.test_maps.start_seed + i % env.cfg.test_maps.num_scenarios for i in range(episodes)]
    stats = []
    zero = np.zeros(env.act_dim, dtype=np.float32)
    for s in seeds:
        participant.begin_episode()
        stats.append(
            run_episode(env, lambda o, t: participant.act(DriveContext(env, o, zero, env_step=t)), s)
        )
    return EvalSummary.of(stats)
