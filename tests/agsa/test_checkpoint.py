"""A run resumed from a checkpoint continues bit-for-bit: same actions, takeovers, weights."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from agsa.checkpoint import load_checkpoint, save_checkpoint
from agsa.errors import UserError
from agsa.loop import LoopState, StepRecord
from tests.agsa.helpers import ChainEnv, ChainParticipant, build, run_steps, small_config


def _fresh(algo: str):
    env = ChainEnv(length=12, danger=(5, 6, 7), seed=3)
    cfg = small_config(learner={"algo": algo, "learning_starts": 16, "batch_size": 16}, options={"epsilon_start": 0.3, "epsilon_end": 0.05,
                                                       "epsilon_decay_steps": 400})
    return build(env, cfg, seed=7, participant=ChainParticipant(env, seed=7, eval_flip=0.2))


def _to_boundary(trainer, loop):
    while not loop.at_episode_boundary:
        run_steps(trainer, loop, 1)


def _trace(events):
    return [(e.env_step, e.controller, e.executed_action.tobytes(), e.gate_tendency)
            for e in events if isinstance(e, StepRecord)]


@pytest.mark.parametrize("algo", ["td3", "sac"])
def test_resume_continues_bit_for_bit(tmp_path, algo):
    trainer_a, loop_a, _ = _fresh(algo)
    run_steps(trainer_a, loop_a, 100)
    _to_boundary(trainer_a, loop_a)
    assert len(trainer_a.buffers.d_l) > 16 and len(trainer_a.buffers.d_p) > 0  # all three networks train
    saved_at = loop_a.stats.env_steps
    path = save_checkpoint(tmp_path / "ckpt.pt", trainer_a, loop_a, {"note": "mid-run"})
    cont_a = _trace(run_steps(trainer_a, loop_a, 80))

    trainer_b, loop_b, _ = _fresh(algo)
    assert load_checkpoint(path, trainer_b, loop_b) == {"note": "mid-run"}
    assert loop_b.stats.env_steps == saved_at
    cont_b = _trace(run_steps(trainer_b, loop_b, 80))

    assert cont_a == cont_b
    assert any(c == "human" for _, c, _, _ in cont_a)  # the continuation includes takeovers
    for (k, va), vb in zip(trainer_a.learner.state_dict()["actor"].items(),
                           trainer_b.learner.state_dict()["actor"].values()):
        assert torch.equal(va, vb), k
    qa, qb = trainer_a.gate_learner.q.state_dict(), trainer_b.gate_learner.q.state_dict()
    assert all(torch.equal(qa[k], qb[k]) for k in qa)
    np.testing.assert_array_equal(trainer_a.buffers.d_g.all().obs, trainer_b.buffers.d_g.all().obs)


def test_a_fresh_run_differs_so_the_comparison_means_something(tmp_path):
    trainer_a, loop_a, _ = _fresh("td3")
    run_steps(trainer_a, loop_a, 100)
    _to_boundary(trainer_a, loop_a)
    cont_a = _trace(run_steps(trainer_a, loop_a, 60))
    trainer_c, loop_c, _ = _fresh("td3")  # same seed but without the first 100 steps
    assert _trace(run_steps(trainer_c, loop_c, 60)) != cont_a


def test_checkpoint_refuses_mid_episode_and_wrong_condition(tmp_path):
    trainer, loop, _ = _fresh("td3")
    run_steps(trainer, loop, 3)
    assert loop.state is not LoopState.AGENT or not loop.at_episode_boundary
    with pytest.raises(RuntimeError):
        save_checkpoint(tmp_path / "x.pt", trainer, loop)
    path = save_checkpoint(tmp_path / "t.pt", trainer)  # trainer alone is always fine
    env = ChainEnv(seed=0)
    other, _, _ = build(env, small_config(), condition="agsa-no-pref")
    with pytest.raises(UserError, match="condition 'agsa'"):
        load_checkpoint(path, other)
    with pytest.raises(UserError, match="not found"):
        load_checkpoint(tmp_path / "missing.pt", trainer)
