"""D4RL's normalised score (Fu et al., 2020), the unit of the paper's Table 1.

score = 100 * (return - random) / (expert - random), with D4RL's reference returns per
environment (``d4rl/infos.py``: REF_MIN_SCORE / REF_MAX_SCORE of the ``-v2`` locomotion tasks).
The same reference numbers are used for Gymnasium's ``-v5`` tasks: the dynamics and the reward
are those of D4RL's ``-v2`` (Gymnasium's changelog lists no change of Hopper's reward terms).
"""

from __future__ import annotations

from agsa.errors import ConfigError

REFERENCE_RETURNS: dict[str, tuple[float, float]] = {
    "Hopper": (-20.272305, 3234.3),
    "Walker2d": (1.629008, 4592.3),
    "HalfCheetah": (-280.178953, 12135.0),
}
"""(random policy's return, expert's return) by task family."""


def task_family(env_id: str) -> str:
    """'Hopper-v5' -> 'Hopper'."""
    return env_id.split("-", 1)[0]


def normalized_score(env_id: str, episode_return: float) -> float:
    """D4RL-normalised score in percent: 0 = random policy, 100 = D4RL's expert."""
    family = task_family(env_id)
    if family not in REFERENCE_RETURNS:
        raise ConfigError(f"no D4RL reference returns for {env_id!r}; known: {sorted(REFERENCE_RETURNS)}")
    low, high = REFERENCE_RETURNS[family]
    return 100.0 * (float(episode_return) - low) / (high - low)
