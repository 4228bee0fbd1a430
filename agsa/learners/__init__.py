"""Learning agents pi_l: TD3 (the paper's MetaDrive choice) and SAC, selected by LearnerConfig.algo."""

from __future__ import annotations

import numpy as np
import torch

from agsa.config import ConfigError, LearnerConfig
from agsa.learners.base import ActingPolicy, Learner
from agsa.learners.sac import SAC, SACPolicy
from agsa.learners.td3 import TD3, TD3Policy


def build_learner(obs_dim: int, act_dim: int, cfg: LearnerConfig, generator: torch.Generator) -> Learner:
    """The training side of the configured algorithm."""
    if cfg.algo == "td3":
        return TD3(obs_dim, act_dim, cfg, generator)
    if cfg.algo == "sac":
        return SAC(obs_dim, act_dim, cfg, generator)
    raise ConfigError(f"learner.algo must be 'td3' or 'sac', got {cfg.algo!r}")


def build_policy(obs_dim: int, act_dim: int, cfg: LearnerConfig, rng: np.random.Generator) -> ActingPolicy:
    """The acting side of the configured algorithm."""
    if cfg.algo == "td3":
        return TD3Policy(obs_dim, act_dim, cfg, rng)
    if cfg.algo == "sac":
        return SACPolicy(obs_dim, act_dim, cfg, rng)
    raise ConfigError(f"learner.algo must be 'td3' or 'sac', got {cfg.algo!r}")


__all__ = ["SAC", "TD3", "ActingPolicy", "Learner", "SACPolicy", "TD3Policy", "build_learner", "build_policy"]
