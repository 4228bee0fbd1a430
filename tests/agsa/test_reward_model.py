"""r_psi recovers the true ranking of segments from noisy synthetic preferences (Eq. 2-3)."""

from __future__ import annotations

import numpy as np
import torch

from agsa.buffers import preference_buffer
from agsa.config import RewardModelConfig
from agsa.reward_model import RewardModel, bradley_terry_loss

OBS, ACT, T = 6, 2, 4


def true_reward(obs: np.ndarray, act: np.ndarray) -> np.ndarray:
    w_o = np.array([1.0, -0.5, 0.3, 0.0, 0.8, -1.0])
    w_a = np.array([0.6, -0.4])
    return np.tanh(obs @ w_o + act @ w_a)


def kendall_tau(a: np.ndarray, b: np.ndarray) -> float:
    i, j = np.triu_indices(len(a), k=1)
    return float(np.mean(np.sign(a[i] - a[j]) * np.sign(b[i] - b[j])))


def test_bradley_terry_loss_is_eq3():
    """On a hand-computed pair: P = sigmoid(R - R'), L = -(p log P + (1 - p) log(1 - P))."""
    torch.manual_seed(0)
    model = RewardModel(OBS, ACT, RewardModelConfig(hidden=(8,)))
    buf = preference_buffer(OBS, ACT, T, 4)
    rng = np.random.default_rng(0)
    o, a, o2, a2 = (rng.normal(size=(T, d)).astype(np.float32) for d in (OBS, ACT, OBS, ACT))
    m = np.ones(T, np.float32)
    m2 = np.array([1, 1, 0, 0], np.float32)
    buf.append(seg_obs=o, seg_actions=a, seg_mask=m, prev_obs=o2, prev_actions=a2, prev_mask=m2, prefs=0.5)
    batch = buf.all()
    loss, logit = bradley_terry_loss(model.net, batch)
    with torch.no_grad():
        r1 = model.net(torch.as_tensor(o), torch.as_tensor(a)).sum()
        r2 = model.net(torch.as_tensor(o2[:2]), torch.as_tensor(a2[:2])).sum()
    p_sigma = torch.exp(r1) / (torch.exp(r1) + torch.exp(r2))  # Eq. 2
    expected = -(0.5 * torch.log(1 - p_sigma) + 0.5 * torch.log(p_sigma))  # Eq. 3
    assert torch.allclose(logit[0], r1 - r2, atol=1e-5)
    assert torch.allclose(loss, expected, atol=1e-5)


def test_recovers_true_ranking_from_noisy_preferences():
    rng = np.random.default_rng(0)
    torch.manual_seed(0)
    cfg = RewardModelConfig(hidden=(64, 64), batch_size=64, lr=3e-3, weight_decay=1e-3)
    model = RewardModel(OBS, ACT, cfg)
    buf = preference_buffer(OBS, ACT, T, 2000)

    def segment() -> tuple[np.ndarray, np.ndarray]:
        return rng.normal(size=(T, OBS)).astype(np.float32), rng.uniform(-1, 1, (T, ACT)).astype(np.float32)

    mask = np.ones(T, np.float32)
    prev = segment()
    for _ in range(1500):
        cur = segment()
        diff = true_reward(*cur).sum() - true_reward(*prev).sum()
        p = 1.0 if diff > 0.3 else (0.0 if diff < -0.3 else 0.5)
        if rng.random() < 0.15:  # 15 % of answers replaced by another answer (expert-medium's noise)
            p = float(rng.choice([q for q in (0.0, 0.5, 1.0) if q != p]))
        buf.append(seg_obs=cur[0], seg_actions=cur[1], seg_mask=mask, prev_obs=prev[0], prev_actions=prev[1],
                   prev_mask=mask, prefs=p)
        prev = cur
    held_out = [segment() for _ in range(200)]
    true = np.array([true_reward(o, a).sum() for o, a in held_out])

    def predicted() -> np.ndarray:
        with torch.no_grad():
            return np.array([model.reward(torch.as_tensor(o), torch.as_tensor(a)).sum().item() for o, a in held_out])

    before = kendall_tau(true, predicted())
    for _ in range(600):
        model.update(buf, rng)
    tau = kendall_tau(true, predicted())
    assert abs(before) < 0.5, f"an untrained model should not rank well already (tau {before:.2f})"
    assert tau > 0.7, f"Kendall tau of predicted vs true segment returns {tau:.2f}"
