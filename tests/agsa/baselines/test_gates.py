"""The baseline gates and learners on synthetic data (torch only, no simulator)."""

import numpy as np
import torch

from agsa.baselines.ensemble import EnsembleGate, EnsembleLearner, action_variance
from agsa.baselines.failure_prediction import (
    FailurePredictionGate,
    FailurePredictionGateLearner,
    ReconstructionImitationLearner,
)
from agsa.baselines.imitation import ImitationLearner
from agsa.baselines.switching import RandomSwitchGate
from agsa.config import LearnerConfig

SMALL = LearnerConfig(hidden=(64, 64), batch_size=64, lr=1e-3, buffer_size=5000)


def test_action_variance_is_mean_per_dimension_variance():
    acts = np.array([[0.0, 1.0], [0.2, 1.0], [0.4, 1.0]])
    assert action_variance(acts) == np.var([0.0, 0.2, 0.4]) / 2
    assert action_variance(np.ones((5, 2))) == 0.0


def _fit_ensemble(seed: int, n: int = 600) -> EnsembleLearner:
    """Members trained on states near the origin where the target action is a known function."""
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    ens = EnsembleLearner(4, 2, SMALL, size=5, seed=seed)
    for _ in range(n):
        s = rng.normal(0, 0.3, size=4).astype(np.float32)
        ens.add(s, np.tanh(np.array([s[0] + s[1], s[2] - s[3]], np.float32) * 0.5))
    for _ in range(400):
        ens.update()
    return ens


def test_ensemble_gate_fires_when_members_disagree_not_when_they_agree():
    ens = _fit_ensemble(0)
    gate = EnsembleGate.for_dims(4, 2, SMALL, size=5, threshold=0.01)
    gate.load_weights(ens.publish())
    rng = np.random.default_rng(1)
    familiar = [rng.normal(0, 0.3, size=4).astype(np.float32) for _ in range(20)]
    novel = [rng.normal(0, 1.0, size=4).astype(np.float32) + 8.0 for _ in range(20)]
    fired_familiar = sum(gate.decide(s, ens.act(s), 0).intervene for s in familiar)
    fired_novel = sum(gate.decide(s, ens.act(s), 0).intervene for s in novel)
    assert fired_familiar <= 2, [ens.variance(s) for s in familiar]
    assert fired_novel >= 18, [ens.variance(s) for s in novel]
    d = gate.decide(novel[0], ens.act(novel[0]), 0)
    assert d.tendency > 0.5 and d.intervene


def test_ensemble_gate_uses_published_weights():
    ens = _fit_ensemble(0, n=200)
    gate = EnsembleGate.for_dims(4, 2, SMALL, size=5, threshold=0.01)
    s = np.full(4, 8.0, np.float32)
    gate.load_weights(ens.publish())
    assert np.allclose(gate.member_actions(s), ens.member_actions(s))


def test_failure_prediction_gate_learns_a_synthetic_takeover_rule():
    """Rule: the participant takes over when the agent steers against the lane offset obs[0]."""
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    learner = FailurePredictionGateLearner(3, 2, SMALL, seed=0)

    def rule(s, a):
        return bool(s[0] * a[0] > 0.1)

    for _ in range(3000):
        s = rng.uniform(-1, 1, size=3).astype(np.float32)
        a = rng.uniform(-1, 1, size=2).astype(np.float32)
        learner.add_label(s, a, rule(s, a))
    gate = FailurePredictionGate(3, 2, SMALL.hidden, threshold=0.5)
    for _ in range(800):
        stats = learner.update(rng)
    assert 0.1 < stats["fp_label_rate"] < 0.5
    gate.load_weights(learner.publish())
    test = [(rng.uniform(-1, 1, size=3).astype(np.float32), rng.uniform(-1, 1, size=2).astype(np.float32))
            for _ in range(500)]
    acc = np.mean([gate.decide(s, a, 0).intervene == rule(s, a) for s, a in test])
    assert acc > 0.9, acc


def test_failure_prediction_learner_imitates_and_reconstructs():
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    learner = ReconstructionImitationLearner(4, 2, SMALL, latent=32, recon_weight=1.0, seed=0)
    A = rng.normal(size=(4, 4)).astype(np.float32) * 0.3
    for i in range(1000):
        s = rng.normal(0, 0.5, size=4).astype(np.float32)
        a = np.tanh(s[:2]).astype(np.float32)
        learner.add(s, a, next_obs=s @ A + np.pad(a, (0, 2)), human=i % 2 == 0)
    first = learner.update()
    for _ in range(600):
        last = learner.update()
    assert first is not None and last is not None
    assert last.bc_loss < 0.2 * first.bc_loss
    assert last.recon_loss < 0.3 * first.recon_loss
    s = np.array([0.3, -0.3, 0, 0], np.float32)
    assert np.allclose(learner.act(s), np.tanh(s[:2]), atol=0.15)


def test_bc_learner_only_imitates_participant_samples():
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    bc = ImitationLearner(2, 1, SMALL, seed=0)
    for _ in range(500):
        s = rng.normal(size=2).astype(np.float32)
        bc.add(s, np.array([0.5], np.float32), human=True)
        bc.add(s, np.array([-0.9], np.float32), human=False)  # agent samples must be ignored
    for _ in range(300):
        bc.update()
    assert abs(float(bc.act(np.zeros(2, np.float32))[0]) - 0.5) < 0.1


def test_random_switch_gate_fires_at_its_rate_and_is_seeded():
    g1 = RandomSwitchGate(0.25, np.random.default_rng(3))
    g2 = RandomSwitchGate(0.25, np.random.default_rng(3))
    d1 = [g1.decide(np.zeros(2), np.zeros(2), t).intervene for t in range(4000)]
    d2 = [g2.decide(np.zeros(2), np.zeros(2), t).intervene for t in range(4000)]
    assert d1 == d2
    assert 0.22 < np.mean(d1) < 0.28
