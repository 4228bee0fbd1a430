"""MetaDrive's bundled PPO expert as a Gaussian policy N(mu(s), sigma(s)).

We call the package's own observation builder (``numpy_expert.expert`` with
``need_obs=True``) and redo its three-layer forward pass to get both the mean
and the log-std: the package returns only a sample drawn from numpy's global
RNG, and our participants must be seeded and must score the agent's action.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np


def expert_distribution(vehicle: Any) -> tuple[np.ndarray, np.ndarray]:
    """Mean and std of the expert's action distribution at the vehicle's current state."""
    from metadrive.examples.ppo_expert import numpy_expert as ne

    _, obs = ne.expert(vehicle, deterministic=True, need_obs=True)
    w = ne._expert_weights
    if not isinstance(w, dict):
        # np.load gives a lazy NpzFile that unzips an array on every lookup (~12 ms per expert call,
        # half of a participant step); a plain dict serves the package's expert() and ours alike.
        w = ne._expert_weights = {k: w[k] for k in w.files}
    x = np.tanh(obs @ w["default_policy/fc_1/kernel"] + w["default_policy/fc_1/bias"])
    x = np.tanh(x @ w["default_policy/fc_2/kernel"] + w["default_policy/fc_2/bias"])
    out = (x @ w["default_policy/fc_out/kernel"] + w["default_policy/fc_out/bias"]).reshape(-1)
    mean, log_std = np.split(out, 2)
    return mean.astype(np.float64), np.exp(log_std).astype(np.float64)


def action_tail_probability(action: np.ndarray, mean: np.ndarray, std: np.ndarray) -> float:
    """P(an expert sample lies at least as far from the mean as `action`, in every dimension).

    Per dimension this is the two-sided Gaussian tail 2(1 - Phi(|a - mu| / sigma)) = erfc(z / sqrt 2);
    dimensions are independent, so the product. The agent's action is judged against the
    expert's own clipped range: both are clipped to [-1, 1] first, as the env clips them.
    """
    a = np.clip(np.asarray(action, dtype=np.float64).reshape(-1), -1.0, 1.0)
    mu = np.clip(mean, -1.0, 1.0)
    z = np.abs(a - mu) / np.maximum(std, 1e-6)
    return float(np.prod([math.erfc(zi / math.sqrt(2.0)) for zi in z]))
