"""Options not in the paper that change what the learner learns from (default off).

- ``options.failure_as_takeover``: r_pi = -1 on the learner's transition that ends an episode in failure.
- ``options.learner_bc_weight``: an extra actor step towards the participant's actions in D_h.
"""

from __future__ import annotations

import numpy as np
import torch

from agsa.gating import GateDecision
from tests.agsa.helpers import ChainEnv, FixedPolicy, ScriptedGate, build, run_steps, small_config


def _one_episode(cfg, action: float, gate_steps: set[int]):
    # Danger at cell 3: a learner steering <= 0 crashes there (terminated, not success).
    env = ChainEnv(length=8, danger=(3,), seed=2)
    trainer, loop, _ = build(env, cfg, policy=FixedPolicy(action), gate=ScriptedGate(gate_steps))
    while loop.stats.episodes_done < 1:
        loop.advance()
    return trainer.buffers.d_l.all()


def test_failure_as_takeover_marks_only_the_failing_transition():
    paper = _one_episode(small_config(), -0.5, set())
    option = _one_episode(small_config(options={"failure_as_takeover": True}), -0.5, set())
    # 0->1, 1->2, 2->3, then the crash at 3 (3->3, terminated).
    assert paper.rewards.tolist() == [0.0, 0.0, 0.0, 0.0]
    assert option.rewards.tolist() == [0.0, 0.0, 0.0, -1.0]
    assert paper.dones.tolist() == option.dones.tolist() == [0.0, 0.0, 0.0, 1.0]
    np.testing.assert_array_equal(paper.obs, option.obs)
    np.testing.assert_array_equal(paper.next_obs, option.next_obs)


def test_failure_as_takeover_leaves_success_and_takeovers_alone():
    # A safe learner reaches the end: success is not a failure, r stays 0 on the last step.
    ok = _one_episode(small_config(options={"failure_as_takeover": True}), 0.5, set())
    assert ok.rewards.tolist() == [0.0] * 7 and ok.dones[-1] == 1.0
    # A takeover at step 2 still gives -1 exactly once, before the takeover.
    tk = _one_episode(small_config(options={"failure_as_takeover": True}), 0.5, {2})
    assert tk.rewards.tolist().count(-1.0) == 1 and tk.rewards[1] == -1.0


def test_bc_weight_moves_the_actor_towards_the_participant_and_nothing_else():
    env = ChainEnv(length=12, danger=(5, 6, 7), seed=3)
    cfg = small_config(options={"learner_bc_weight": 1.0})
    trainer, loop, _ = build(env, cfg, gate=ScriptedGate(set(range(0, 400, 5))))
    run_steps(trainer, loop, 200, train=False)
    d_h = trainer.buffers.d_h.all()
    assert len(d_h.obs) >= cfg.learner.batch_size
    obs = torch.as_tensor(d_h.obs)
    with torch.no_grad():
        before_err = float(((trainer.learner.actor(obs) - 1.0) ** 2).mean())  # the participant steers +1
    critic_before = [p.detach().clone() for p in trainer.learner.qf.parameters()]
    d_l_before = trainer.buffers.d_l.all()
    for _ in range(150):
        trainer._bc_update()
    with torch.no_grad():
        after_err = float(((trainer.learner.actor(obs) - 1.0) ** 2).mean())
    assert after_err < 0.5 * before_err
    for p, q in zip(critic_before, trainer.learner.qf.parameters(), strict=True):
        assert torch.equal(p, q)
    d_l_after = trainer.buffers.d_l.all()
    np.testing.assert_array_equal(d_l_before.rewards, d_l_after.rewards)


def test_bc_step_runs_only_when_the_option_is_on():
    for weight, expect in ((0.0, False), (0.5, True)):
        env = ChainEnv(length=12, danger=(5, 6, 7), seed=3)
        trainer, loop, _ = build(env, small_config(options={"learner_bc_weight": weight}), gate=ScriptedGate(set(range(0, 400, 5))))
        run_steps(trainer, loop, 200, train=False)
        stats = trainer.train(2)
        assert ("bc_loss" in stats.learner) is expect


class _CoinGate(ScriptedGate):
    """A takeover at the listed steps, flagged as epsilon-greedy exploration (not Eq. 1)."""

    def decide(self, obs, agent_action, env_step):
        d = super().decide(obs, agent_action, env_step)
        return GateDecision(d.intervene, d.tendency, explored=d.intervene)


def test_an_exploratory_takeover_cuts_the_learner_trajectory_without_a_penalty():
    env = ChainEnv(length=8, danger=(), seed=2)
    for penalise, reward, done in ((False, 0.0, 0.0), (True, -1.0, 1.0)):
        cfg = small_config(options={"explored_takeover_penalises_learner": penalise})
        trainer, loop, _ = build(env, cfg, policy=FixedPolicy(0.5), gate=_CoinGate({2}))
        while loop.stats.episodes_done < 1:
            loop.advance()
        d_l = trainer.buffers.d_l.all()
        # 0->1, then the coin-flip takeover at step 2 completes the transition 1->2.
        assert d_l.rewards[1] == reward and d_l.dones[1] == done
        assert d_l.rewards.tolist().count(-1.0) == int(penalise)


def test_continuing_through_a_takeover_bootstraps_the_penalty_where_control_returns():
    env = ChainEnv(length=10, danger=(), seed=2)
    for option in (False, True):
        trainer, loop, _ = build(env, small_config(options={"learner_continues_through_takeover": option}),
                                 policy=FixedPolicy(0.5), gate=ScriptedGate({2}))
        while loop.stats.episodes_done < 1:
            loop.advance()
        d_l = trainer.buffers.d_l.all()
        assert d_l.rewards.tolist().count(-1.0) == 1
        i = d_l.rewards.tolist().index(-1.0)
        if option:
            # (s_1, a_1) -> s_{2+T}: the cell where the participant hands back, not an end of trajectory.
            assert d_l.dones[i] == 0.0 and ChainEnv.cell(d_l.next_obs[i]) == 2 + loop.T
            assert ChainEnv.cell(d_l.obs[i + 1]) == 2 + loop.T  # the learner's next transition starts there
        else:
            assert d_l.dones[i] == 1.0 and ChainEnv.cell(d_l.next_obs[i]) == 2
