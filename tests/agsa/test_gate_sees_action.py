"""Option ``gate_sees_action`` (not in the paper): Q_g(s, a^pi, a_g). D_g carries the learner's proposal with the
state, and a gate trained on it tells a bad proposal from a good one at the same state, which a state-only
gate cannot."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from agsa.buffers import Buffers, pad_segment
from agsa.config import AGSAConfig, ConfigError, with_overrides
from agsa.gating import ValueGate, ValueGateLearner, gate_input_dim
from agsa.reward_model import RewardModel
from tests.agsa.helpers import ChainEnv, FixedPolicy, ScriptedGate, build, small_config


def test_d_g_holds_the_state_with_the_proposal_and_the_next_state_with_the_learners_mean_action():
    env = ChainEnv(length=8, danger=(), seed=0)
    cfg = with_overrides(small_config(), {"options": {"gate_sees_action": True}})
    trainer, loop, _ = build(env, cfg, policy=FixedPolicy(0.5))
    assert trainer.buffers.d_g.all().obs.shape[1:] == (env.obs_dim + env.act_dim,)
    while loop.stats.episodes_done < 1:
        loop.advance()
    d_g = trainer.buffers.d_g.all()
    assert len(d_g.obs) > 0 and d_g.obs.shape[1] == env.obs_dim + 1
    np.testing.assert_allclose(d_g.obs[:, -1], 0.5)  # the proposal at s_t
    np.testing.assert_allclose(d_g.next_obs[:, -1], 0.5)  # the learner's action at s' (FixedPolicy: 0.5)
    cells = [ChainEnv.cell(o[:-1]) for o in d_g.obs]
    assert cells == sorted(cells)  # the state part is s_t itself


def test_off_by_default_the_gate_sees_the_state_only():
    assert gate_input_dim(11, 3, AGSAConfig()) == 11
    assert gate_input_dim(11, 3, with_overrides(AGSAConfig(), {"options": {"gate_sees_action": True}})) == 14


def _decision_accuracy(sees_action: bool) -> float:
    """Train Q_g on one-step takeovers judged needed iff the proposal is negative, at random states."""
    obs_dim, act_dim, n = 3, 1, 4000
    cfg = with_overrides(AGSAConfig(), {
        "options": {"gate_sees_action": sees_action, "eval_centred": True},
        "ablations": {"use_pref_feedback": False},
        "gating": {"learning_starts": 1, "batch_size": 128, "lr": 1e-3},
    })
    rng = np.random.default_rng(0)
    torch.manual_seed(0)
    width = gate_input_dim(obs_dim, act_dim, cfg)
    buffers = Buffers(obs_dim, act_dim, 4, 16, n, 16, gate_obs_dim=width)
    states = rng.normal(size=(n, obs_dim)).astype(np.float32)
    proposals = rng.uniform(-1, 1, size=(n, act_dim)).astype(np.float32)
    for s, a in zip(states, proposals, strict=True):
        x = np.concatenate([s, a]) if sees_action else s
        o, acts, m = pad_segment(s[None], a[None], 4)
        for a_g in (0, 1):  # both gate actions at every state, each ending the episode (Q = r_g)
            buffers.d_g.append(obs=x, gate_actions=a_g, eval_feedback=float(a_g and a[0] < 0), seg_obs=o,
                               seg_actions=acts, seg_mask=m, next_obs=x, dones=1.0, steps=1.0, failures=0.0)
    learner = ValueGateLearner(width, cfg)
    reward_model = RewardModel(obs_dim, act_dim, cfg.reward_model)
    for _ in range(1500):
        learner.update(buffers, reward_model, rng)
    gate = ValueGate(width, cfg.gating, cfg.options, np.random.default_rng(1))
    gate.load_weights(learner.publish())
    test_s = rng.normal(size=(500, obs_dim)).astype(np.float32)
    test_a = rng.uniform(-1, 1, size=(500, act_dim)).astype(np.float32)
    right = [gate.decide(s, a, env_step=0).intervene == bool(a[0] < 0) for s, a in zip(test_s, test_a, strict=True)]
    return float(np.mean(right))


def test_a_gate_that_sees_the_proposal_asks_for_the_bad_ones_and_a_state_only_gate_cannot():
    assert _decision_accuracy(sees_action=True) > 0.9
    assert _decision_accuracy(sees_action=False) < 0.65


def _takeover_rows(contrast: bool):
    env = ChainEnv(length=12, danger=(2,), seed=0)  # the takeover at cell 2 is needed, the one at cell 9 not
    cfg = with_overrides(small_config(), {"options": {"gate_sees_action": True,
                                                      "gate_contrast_participant_action": contrast}})
    trainer, loop, _ = build(env, cfg, policy=FixedPolicy(0.5), gate=ScriptedGate({2, 9}))
    while loop.stats.episodes_done < 2:  # the second episode: the first's last segment has been answered
        loop.advance()
    d_g = trainer.buffers.d_g.all()
    taken = d_g.gate_actions == 1
    return loop.stats.takeovers, d_g, np.flatnonzero(taken)


def test_the_contrast_option_pairs_each_takeover_with_the_participants_own_action_answered_not_needed():
    takeovers, d_g, rows = _takeover_rows(contrast=True)
    assert takeovers >= 2 and len(rows) == 2 * takeovers
    for real, twin in zip(rows[::2], rows[1::2], strict=True):
        assert twin == real + 1
        np.testing.assert_allclose(d_g.obs[twin, :-1], d_g.obs[real, :-1])  # the same state s_t
        assert d_g.obs[real, -1] == 0.5 and d_g.obs[twin, -1] == 1.0  # the learner's proposal; the participant's action
        assert d_g.eval_feedback[twin] == 0.0  # answered "not needed"
        for key in ("next_obs", "seg_obs", "seg_actions", "seg_mask", "dones", "steps"):
            np.testing.assert_array_equal(getattr(d_g, key)[twin], getattr(d_g, key)[real])
    assert any(d_g.eval_feedback[r] == 1.0 for r in rows[::2])  # a takeover in the danger cells was judged needed
    # Off (the default): one row per takeover, the proposal's.
    takeovers, d_g, rows = _takeover_rows(contrast=False)
    assert len(rows) == takeovers and np.all(d_g.obs[rows, -1] == 0.5)


def test_the_contrast_option_needs_a_gate_that_sees_the_action():
    with pytest.raises(ConfigError, match="needs options.gate_sees_action"):
        with_overrides(AGSAConfig(), {"options": {"gate_contrast_participant_action": True}})
