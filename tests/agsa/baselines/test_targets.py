"""PVP critic targets and RLIF rewards on a scripted episode, exactly as the papers define them."""

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from agsa.baselines.pvp import PVPBatch, PVPLearner, pvp_critic_loss, pvp_flags, pvp_td_target
from agsa.baselines.rlif import rlif_rewards
from agsa.config import BaselineConfig, ConfigError, LearnerConfig

# A scripted episode: agent drives, the participant takes over for 3 steps, agent, takeover of 2.
CONTROLLERS = ["agent", "agent", "human", "human", "human", "agent", "agent", "human", "human", "agent"]


def test_pvp_flags_mark_takeover_steps_and_starts():
    interv, start = pvp_flags(CONTROLLERS)
    assert interv.tolist() == [0, 0, 1, 1, 1, 0, 0, 1, 1, 0]
    assert start.tolist() == [0, 0, 1, 0, 0, 0, 0, 1, 0, 0]


def test_pvp_critic_loss_is_masked_td_plus_proxy_values():
    interv, start = map(torch.from_numpy, pvp_flags(CONTROLLERS))
    stop_td = 1.0 - start
    n = len(CONTROLLERS)
    g = torch.Generator().manual_seed(0)
    qb = (torch.randn(n, generator=g), torch.randn(n, generator=g))
    qn = (torch.randn(n, generator=g), torch.randn(n, generator=g))
    next_min = torch.randn(n, generator=g)
    done = torch.zeros(n)
    done[-1] = 1.0
    y = pvp_td_target(next_min, done, gamma=0.99)
    # Reward-free target: gamma * min Q' except at the terminal step, where it is exactly 0.
    assert y[-1].item() == 0.0
    assert torch.allclose(y[:-1], 0.99 * next_min[:-1])
    loss = pvp_critic_loss(qb, qn, y, interv, stop_td, q_bound=1.0, averaging="per-sample")

    # By hand, per the formula: sum over the two critics, means over all N samples.
    expected = 0.0
    for i in range(2):
        for t in range(n):
            td = 0.0 if CONTROLLERS[t] == "human" and (t == 0 or CONTROLLERS[t - 1] != "human") else 1.0
            expected += 0.5 * (td * (qb[i][t] - y[t]).item()) ** 2 / n
            if CONTROLLERS[t] == "human":
                expected += (qb[i][t].item() - 1.0) ** 2 / n + (qn[i][t].item() + 1.0) ** 2 / n
    assert loss.item() == pytest.approx(expected, rel=1e-5)


def test_pvp_loss_minimum_is_plus_one_for_human_minus_one_for_agent():
    """With TD off, the loss is zero exactly when Q(s,a_h)=+1 and Q(s,a_n)=-1 on takeover steps."""
    interv = torch.tensor([1.0, 1.0, 0.0])
    zero_td = torch.zeros(3)
    qb = (torch.tensor([1.0, 1.0, 5.0]),)
    qn = (torch.tensor([-1.0, -1.0, 7.0]),)
    assert pvp_critic_loss(qb, qn, torch.zeros(3), interv, zero_td, 1.0, "per-sample").item() == 0.0
    qb_bad = (torch.tensor([0.0, 1.0, 5.0]),)
    assert pvp_critic_loss(qb_bad, qn, torch.zeros(3), interv, zero_td, 1.0, "per-sample").item() == pytest.approx(1 / 3)


def test_reference_proxy_averaging_is_the_takeover_share_times_the_batch_mse():
    """metadriverse/pvp pvp_td3.py l. 112-119: mean(I * mse_loss(Q, +-B)), mse_loss at its mean reduction."""
    interv = torch.tensor([1.0, 1.0, 0.0, 0.0])
    qb = (torch.tensor([0.0, 1.0, 3.0, -1.0]),)
    qn = (torch.tensor([-1.0, 1.0, 2.0, 0.0]),)
    no_td = torch.zeros(4)
    got = pvp_critic_loss(qb, qn, torch.zeros(4), interv, no_td, 1.0, averaging="reference").item()
    # By hand: mean(I) = 1/2; batch MSE to +1 of qb = (1 + 0 + 4 + 4) / 4; to -1 of qn = (0 + 4 + 9 + 1) / 4.
    assert got == pytest.approx(0.5 * 9 / 4 + 0.5 * 14 / 4)
    as_written = torch.mean(interv * F.mse_loss(qb[0], torch.ones(4))) + torch.mean(interv * F.mse_loss(qn[0], -torch.ones(4)))
    assert got == pytest.approx(as_written.item())
    # The per-sample form counts only the takeover samples: (1 + 0) / 4 + (0 + 4) / 4.
    per_sample = pvp_critic_loss(qb, qn, torch.zeros(4), interv, no_td, 1.0, averaging="per-sample").item()
    assert per_sample == pytest.approx(1 / 4 + 4 / 4)
    # Agent samples (I = 0, a_b = a_n) move the reference loss, not the per-sample one.
    qb2, qn2 = (qb[0].clone(),), (qn[0].clone(),)
    qb2[0][2] = qn2[0][2] = 0.0
    assert pvp_critic_loss(qb2, qn2, torch.zeros(4), interv, no_td, 1.0, averaging="reference").item() != got
    assert pvp_critic_loss(qb2, qn2, torch.zeros(4), interv, no_td, 1.0, averaging="per-sample").item() == per_sample
    with pytest.raises(ConfigError, match="pvp_proxy_averaging"):
        pvp_critic_loss(qb, qn, torch.zeros(4), interv, no_td, 1.0, averaging="mean")


@pytest.mark.parametrize(("averaging", "critics"), [("per-sample", (2, 2)), ("reference", (2, 2)), ("reference", (4, 2))])
def test_pvp_learner_separates_participant_and_agent_actions(averaging, critics):
    """Also with an ensemble of 4 critics whose target is the min of a random 2 (learner.critic_ensemble_size)."""
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    cfg = LearnerConfig(hidden=(32, 32), batch_size=64, learning_starts=1, lr=1e-3, critic_ensemble_size=critics[0],
                        critic_target_subset=critics[1])
    learner = PVPLearner(4, 2, cfg, BaselineConfig(pvp_proxy_averaging=averaging), torch.Generator().manual_seed(0))
    n = 64
    a_h, a_n = torch.full((n, 2), 0.5), torch.full((n, 2), -0.5)
    for _ in range(300):
        s = torch.from_numpy(rng.normal(size=(n, 4)).astype(np.float32))
        s2 = torch.from_numpy(rng.normal(size=(n, 4)).astype(np.float32))
        human = torch.arange(n) % 2 == 0  # half takeover steps, half agent steps (balanced batch)
        a_b = torch.where(human[:, None], a_h, a_n)
        batch = PVPBatch(s, a_b, a_n, s2, torch.zeros(n), human.float(), torch.ones(n))
        stats = learner.update_batch(batch)
    assert stats["q_behavior"] > stats["q_novice"]
    s = torch.from_numpy(rng.normal(size=(32, 4)).astype(np.float32))
    with torch.no_grad():
        q_h = learner.qf(s, torch.full((32, 2), 0.5))[0].mean().item()
        q_n = learner.qf(s, torch.full((32, 2), -0.5))[0].mean().item()
    if averaging == "per-sample":
        assert q_h > 0.5 and q_n < -0.5
    else:
        # Every agent sample (a_b = a_n = -0.5) is also pulled to +1 by the reference's batch mean: Q(s, a_n)
        # settles between -1 and 0, while Q(s, a_h) is pulled to +1 by the takeover half only.
        assert q_h > 0.3 and -0.5 < q_n < -0.1 and q_h - q_n > 0.5
    # The actor follows the critic towards the participant's action.
    with torch.no_grad():
        assert torch.all(learner.actor(s) > 0.0)


def test_rlif_rewards_minus_one_on_the_transition_before_each_takeover():
    r = rlif_rewards(CONTROLLERS)
    assert r.tolist() == [0, -1, 0, 0, 0, 0, -1, 0, 0, 0]
    assert rlif_rewards(["human", "human", "agent"]).tolist() == [0, 0, 0]


def test_pvp_loads_checkpoints_from_before_it_shared_td3s_layout():
    cfg = LearnerConfig(hidden=(8, 8))
    trained = PVPLearner(4, 2, cfg, BaselineConfig(), torch.Generator().manual_seed(0))
    legacy = {{v: k for k, v in PVPLearner._LEGACY_KEYS.items()}.get(k, k): v for k, v in trained.state_dict().items()}
    assert "critic" in legacy and "qf" not in legacy
    fresh = PVPLearner(4, 2, cfg, BaselineConfig(), torch.Generator().manual_seed(1))
    fresh.load_state_dict(legacy)
    for a, b in zip(fresh.qf_target.state_dict().values(), trained.qf_target.state_dict().values()):
        assert torch.equal(a, b)


def _fill(buffers, n_agent: int, n_human: int) -> None:
    """Agent rows carry obs[0] = 0, takeover rows obs[0] = 1, so a batch's makeup can be read off it."""
    for _ in range(n_agent):
        buffers.d_l.append(obs=np.zeros(4), actions=np.zeros(2), rewards=0.0, next_obs=np.zeros(4), dones=0.0)
    for i in range(n_human):
        buffers.d_h.append(obs=np.ones(4), human_actions=np.ones(2), agent_actions=-np.ones(2), next_obs=np.ones(4),
                           dones=0.0, starts=float(i == 0))


@pytest.mark.parametrize(("n_agent", "n_human", "expected"), [
    (9, 0, (8, 0)),  # only D_l holds more than a batch (8): the whole batch from it
    (3, 9, (0, 8)),  # only D_h: the whole batch from it, though D_l has samples
    (9, 8, (8, 0)),  # D_h holds exactly a batch, not more
    (9, 9, (4, 4)),  # both: half each
    (8, 8, None),  # neither: no update
])
def test_reference_sampling_draws_from_a_buffer_only_once_it_holds_more_than_a_batch(n_agent, n_human, expected):
    from agsa.buffers import Buffers

    cfg = LearnerConfig(hidden=(8, 8), batch_size=8, learning_starts=1)
    learner = PVPLearner(4, 2, cfg, BaselineConfig(), torch.Generator().manual_seed(0))
    buffers = Buffers(4, 2, 4, 1000, 10, 10)
    _fill(buffers, n_agent, n_human)
    batch = learner.sample(buffers, np.random.default_rng(0))
    if expected is None:
        assert batch is None and learner.update_from_buffers(buffers, None, np.random.default_rng(0)) == {}
        # The harness's earlier rule balances from the first takeover sample.
        before = PVPLearner(4, 2, cfg, BaselineConfig(pvp_full_buffers_only=False), torch.Generator().manual_seed(0))
        assert int(before.sample(buffers, np.random.default_rng(0)).intervention.sum()) == 4
        return
    human = int(batch.intervention.sum())
    assert (len(batch.obs) - human, human) == expected
    assert torch.equal(batch.obs[:, 0], batch.intervention)  # I = 1 exactly on the D_h rows


def test_pvp_policy_acts_at_random_for_its_warm_up_then_follows_its_actor():
    from agsa.baselines.pvp import PVPPolicy

    cfg = LearnerConfig(hidden=(8, 8), exploration_noise=0.0)
    pol = PVPPolicy(4, 2, cfg, 3, np.random.default_rng(0))
    obs = np.zeros(4, np.float32)
    actor = pol.act(obs, explore=False)  # evaluation: the actor, and it does not count
    warm = [pol.act(obs) for _ in range(3)]
    assert len({a.tobytes() for a in warm}) == 3 and all(np.all(np.abs(a) <= 1) for a in warm)
    assert not any(np.allclose(a, actor) for a in warm)
    assert np.array_equal(pol.act(obs), actor)  # warm-up over, no exploration noise: the actor's action
    # A resumed run does not start its warm-up again.
    fresh = PVPPolicy(4, 2, cfg, 3, np.random.default_rng(1))
    fresh.load_state_dict(pol.state_dict())
    assert np.array_equal(fresh.act(obs), actor)
