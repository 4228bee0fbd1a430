"""The baseline gates and learners on synthetic data (torch only, no simulator)."""

import numpy as np
import torch

from agsa.baselines.common import DemoBuffer
from agsa.baselines.ensemble import EnsembleGate, EnsembleLearner, action_variance
from agsa.baselines.failure_prediction import (
    FailurePredictionGate,
    FailurePredictionGateLearner,
    ReconstructionImitationLearner,
    ReconstructionPolicy,
)
from agsa.baselines.imitation import BCPolicy, DeterministicPolicy, ImitationLearner
from agsa.baselines.switching import RandomSwitchGate
from agsa.config import LearnerConfig

SMALL = LearnerConfig(hidden=(64, 64), batch_size=64, lr=1e-3, buffer_size=5000)


def test_action_variance_is_mean_per_dimension_variance():
    acts = np.array([[0.0, 1.0], [0.2, 1.0], [0.4, 1.0]])
    assert action_variance(acts) == np.var([0.0, 0.2, 0.4]) / 2
    assert action_variance(np.ones((5, 2))) == 0.0


def _fit_ensemble(seed: int, n: int = 400) -> EnsembleLearner:
    """Members trained on states near the origin where the target action is a known function."""
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    ens = EnsembleLearner(4, 2, SMALL, size=5)
    demos = DemoBuffer(4, 2, n)
    for _ in range(n):
        s = rng.normal(0, 0.3, size=4).astype(np.float32)
        demos.add(s, np.tanh(np.array([s[0] + s[1], s[2] - s[3]], np.float32) * 0.5))
    for _ in range(200):
        ens.update_batches([demos.sample(SMALL.batch_size, rng) for _ in ens.members])
    return ens


def test_ensemble_gate_fires_when_members_disagree_not_when_they_agree():
    ens = _fit_ensemble(0)
    gate = EnsembleGate(4, 2, SMALL.hidden, size=5, threshold=0.01)
    gate.load_weights(ens.publish())
    rng = np.random.default_rng(1)
    familiar = [rng.normal(0, 0.3, size=4).astype(np.float32) for _ in range(20)]
    novel = [rng.normal(0, 1.0, size=4).astype(np.float32) + 8.0 for _ in range(20)]
    var_f = [action_variance(gate.member_actions(s)) for s in familiar]
    var_n = [action_variance(gate.member_actions(s)) for s in novel]
    fired_familiar = sum(gate.decide(s, np.zeros(2), 0).intervene for s in familiar)
    fired_novel = sum(gate.decide(s, np.zeros(2), 0).intervene for s in novel)
    assert fired_familiar <= 2, var_f
    assert fired_novel >= 18, var_n
    d = gate.decide(novel[0], np.zeros(2), 0)
    assert d.intervene and d.tendency > 0.5
    assert not gate.decide(familiar[int(np.argmin(var_f))], np.zeros(2), 0).intervene


def test_ensemble_gate_hands_over_until_warm_and_reads_published_weights():
    ens = _fit_ensemble(0, n=100)
    gate = EnsembleGate(4, 2, SMALL.hidden, size=5, threshold=0.01, warmup=256)
    s = np.zeros(4, np.float32)
    ens.samples_seen = 100
    gate.load_weights(ens.publish())
    assert np.allclose(gate.member_actions(s), ens.member_actions(s))
    assert gate.decide(s, np.zeros(2), 0).intervene  # not warm yet: hand over everywhere
    ens.samples_seen = 300
    gate.load_weights(ens.publish())
    assert not gate.decide(s, np.zeros(2), 0).intervene  # warm, and the members agree near the data


def test_failure_prediction_gate_learns_a_synthetic_takeover_rule():
    """Rule: the participant takes over when the agent steers against the lane offset obs[0]."""
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    learner = FailurePredictionGateLearner(3, 2, SMALL)

    def rule(s, a):
        return bool(s[0] * a[0] > 0.1)

    obs = rng.uniform(-1, 1, size=(3000, 3)).astype(np.float32)
    act = rng.uniform(-1, 1, size=(3000, 2)).astype(np.float32)
    labels = np.array([rule(s, a) for s, a in zip(obs, act)], np.float32)
    gate = FailurePredictionGate(3, 2, SMALL.hidden, threshold=0.5)
    for _ in range(800):
        idx = rng.integers(0, len(obs), size=SMALL.batch_size)
        stats = learner.update_batch(torch.from_numpy(obs[idx]), torch.from_numpy(act[idx]), torch.from_numpy(labels[idx]))
    assert 0.1 < stats["fp_label_rate"] < 0.5
    gate.load_weights(learner.publish())
    test = [(rng.uniform(-1, 1, size=3).astype(np.float32), rng.uniform(-1, 1, size=2).astype(np.float32))
            for _ in range(500)]
    acc = np.mean([gate.decide(s, a, 0).intervene == rule(s, a) for s, a in test])
    assert acc > 0.9, acc


def test_failure_prediction_learner_imitates_and_reconstructs():
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    learner = ReconstructionImitationLearner(4, 2, SMALL, latent=32, recon_weight=1.0)
    data = DemoBuffer(4, 2, 1000)
    A = rng.normal(size=(4, 4)).astype(np.float32) * 0.3
    for i in range(1000):
        s = rng.normal(0, 0.5, size=4).astype(np.float32)
        a = np.tanh(s[:2]).astype(np.float32)
        data.add(s, a, next_obs=s @ A + np.pad(a, (0, 2)), human=i % 2 == 0)

    def step():
        demos = data.sample(SMALL.batch_size, rng, only_human=True)
        return learner.update_batch(demos, data.sample(SMALL.batch_size, rng))

    first = step()
    for _ in range(350):
        last = step()
    assert last["bc_loss"] < 0.2 * first["bc_loss"]
    assert last["recon_loss"] < 0.3 * first["recon_loss"]
    policy = ReconstructionPolicy(4, 2, SMALL.hidden, 32)
    acting = DeterministicPolicy(policy)
    acting.load_weights(learner.publish())
    s = np.array([0.3, -0.3, 0, 0], np.float32)
    assert np.allclose(acting.act(s), np.tanh(s[:2]), atol=0.15)


def test_bc_learner_only_imitates_participant_samples():
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    bc = ImitationLearner(2, 1, SMALL, torch.Generator().manual_seed(0))
    data = DemoBuffer(2, 1, 1000)
    for _ in range(500):
        s = rng.normal(size=2).astype(np.float32)
        data.add(s, np.array([0.5], np.float32), human=True)
        data.add(s, np.array([-0.9], np.float32), human=False)  # agent samples must be ignored
    for _ in range(300):
        bc.update_batch(data.sample(SMALL.batch_size, rng, only_human=True))
    acting = DeterministicPolicy(BCPolicy(2, 1, SMALL.hidden))
    acting.load_weights(bc.publish())
    assert abs(float(acting.act(np.zeros(2, np.float32))[0]) - 0.5) < 0.1


def test_random_switch_gate_fires_at_its_rate_and_is_seeded():
    g1 = RandomSwitchGate(0.25, np.random.default_rng(3))
    g2 = RandomSwitchGate(0.25, np.random.default_rng(3))
    d1 = [g1.decide(np.zeros(2), np.zeros(2), t).intervene for t in range(4000)]
    d2 = [g2.decide(np.zeros(2), np.zeros(2), t).intervene for t in range(4000)]
    assert d1 == d2
    assert 0.22 < np.mean(d1) < 0.28
