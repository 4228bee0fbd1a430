"""The learner's sample-efficiency options: n-step returns over D_l and more learner updates per step."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from agsa.buffers import learner_buffer
from agsa.conditions import get_condition
from agsa.config import AGSAConfig, ConfigError, with_overrides
from agsa.trainer import Trainer

GAMMA = 0.9


def _stretch(buf, start: float, rewards: list[float], last_done: float) -> None:
    """One stretch of agent control: states start, start+1, ... (1-D obs), contiguous transitions."""
    for k, r in enumerate(rewards):
        done = last_done if k == len(rewards) - 1 else 0.0
        buf.append(obs=[start + k], actions=[0.0], rewards=r, next_obs=[start + k + 1], dones=done)


def _by_start(buf, n: int) -> dict[float, tuple[float, float, float, float]]:
    batch, disc = buf.sample_n_step(np.random.default_rng(0), 400, n, GAMMA)
    return {
        float(o[0]): (float(r), float(no[0]), float(d), float(g))
        for o, r, no, d, g in zip(batch.obs, batch.rewards, batch.next_obs, batch.dones, disc, strict=True)
    }


def test_n_step_sums_within_a_stretch_and_never_across_its_end() -> None:
    buf = learner_buffer(1, 1, 100)
    _stretch(buf, 0.0, [0.0, 0.0, -1.0], last_done=1.0)  # 0 -> 1 -> 2 -> 3, a takeover ends it
    _stretch(buf, 10.0, [0.0, 0.0, 0.0, 0.0], last_done=0.0)  # 10 -> ... -> 14, cut (obs 20 follows)
    _stretch(buf, 20.0, [-1.0], last_done=0.0)  # the newest entry: nothing after it
    got = _by_start(buf, 3)
    # From state 0: r 0 + 0.9 * 0 + 0.81 * (-1), ended at 3 (done), three entries summed.
    assert got[0.0] == pytest.approx((-0.81, 3.0, 1.0, GAMMA**3))
    assert got[1.0] == pytest.approx((-0.9, 3.0, 1.0, GAMMA**2))
    assert got[2.0] == pytest.approx((-1.0, 3.0, 1.0, GAMMA))
    # Within the second stretch: n entries at most, and its last entry does not continue into obs 20.
    assert got[10.0] == pytest.approx((0.0, 13.0, 0.0, GAMMA**3))
    assert got[12.0] == pytest.approx((0.0, 14.0, 0.0, GAMMA**2))
    assert got[13.0] == pytest.approx((0.0, 14.0, 0.0, GAMMA))
    assert got[20.0] == pytest.approx((-1.0, 21.0, 0.0, GAMMA))


def test_n_step_of_one_is_the_one_step_batch() -> None:
    buf = learner_buffer(1, 1, 100)
    _stretch(buf, 0.0, [0.0, -1.0, 0.0], last_done=0.0)
    one = buf.sample(np.random.default_rng(3), 50)
    n1, disc = buf.sample_n_step(np.random.default_rng(3), 50, 1, GAMMA)
    for a, b in zip(one, n1, strict=True):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_allclose(disc, GAMMA)


def test_n_step_does_not_wrap_past_the_ring_overwrite_point() -> None:
    buf = learner_buffer(1, 1, 4)
    _stretch(buf, 0.0, [0.0] * 6, last_done=0.0)  # holds 2..5 (states 2,3,4,5 -> 6); slot of 5 precedes 2's
    got = _by_start(buf, 4)
    assert got[5.0] == pytest.approx((0.0, 6.0, 0.0, GAMMA))  # the newest: its successor slot is the oldest
    assert got[2.0] == pytest.approx((0.0, 6.0, 0.0, GAMMA**4))


def _trainer(**options: object) -> Trainer:
    small = {"learning_starts": 8, "batch_size": 8}
    cfg = with_overrides(AGSAConfig(), {"options": dict(options), "learner": small})
    return Trainer(3, 2, cfg, get_condition("agsa"), seed=0)


def _fill(tr: Trainer, n: int = 40) -> None:
    rng = np.random.default_rng(1)
    for k in range(n):
        tr.buffers.d_l.append(
            obs=rng.normal(size=3), actions=rng.uniform(-1, 1, 2), rewards=-1.0 if k % 7 == 6 else 0.0,
            next_obs=rng.normal(size=3), dones=float(k % 7 == 6),
        )


def test_learner_updates_per_step_multiplies_the_learner_steps_only() -> None:
    one, four = _trainer(), _trainer(learner_updates_per_step=4)
    for tr in (one, four):
        _fill(tr)
        tr.train(3)
    assert one.learner.n_updates == 3 and four.learner.n_updates == 12
    assert one.updates == four.updates == 3  # the trainer's (and the gate's) updates are unchanged


def test_n_step_learner_trains_and_changes_the_critic() -> None:
    tr = _trainer(learner_n_step=5)
    _fill(tr)
    before = [p.clone() for p in tr.learner.qf.parameters()]
    tr.train(2)
    assert any(not torch.equal(a, b) for a, b in zip(before, tr.learner.qf.parameters(), strict=True))


def test_bad_learner_options_are_refused() -> None:
    with pytest.raises(ConfigError, match="learner_n_step"):
        _trainer(learner_n_step=0)
    cfg = with_overrides(AGSAConfig(), {"options": {"learner_n_step": 3}})
    with pytest.raises(ConfigError, match="relabels"):
        Trainer(3, 2, cfg, get_condition("agsa-rpsi-as-rpi"), seed=0)
