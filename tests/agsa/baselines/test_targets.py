"""PVP critic targets and RLIF rewards on a scripted episode, exactly as the papers define them."""

import numpy as np
import pytest
import torch

from agsa.baselines.pvp import PVPBatch, PVPLearner, pvp_critic_loss, pvp_flags, pvp_td_target
from agsa.baselines.rlif import rlif_rewards
from agsa.config import BaselineConfig, LearnerConfig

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
    loss = pvp_critic_loss(qb, qn, y, interv, stop_td, q_bound=1.0)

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
    assert pvp_critic_loss(qb, qn, torch.zeros(3), interv, zero_td, 1.0).item() == 0.0
    qb_bad = (torch.tensor([0.0, 1.0, 5.0]),)
    assert pvp_critic_loss(qb_bad, qn, torch.zeros(3), interv, zero_td, 1.0).item() == pytest.approx(1 / 3)


def test_pvp_learner_separates_participant_and_agent_actions():
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    cfg = LearnerConfig(hidden=(32, 32), batch_size=64, learning_starts=1, lr=1e-3)
    learner = PVPLearner(4, 2, cfg, BaselineConfig(), torch.Generator().manual_seed(0))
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
    assert q_h > 0.5 and q_n < -0.5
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
