"""A whole headless session on the real loop (chain world), killed mid-block and resumed from its checkpoint."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from agsa.errors import UserError
from app.core import report_data as rd
from app.core.export import export, read_tsv
from app.core.headless_session import HeadlessOptions, SessionStopped, run_session
from app.core.session import SessionState, StudySession
from app.core.storage import StudyStore
from app.core.withdrawal import withdraw
from tests.agsa.toy import ChainEnv, ChainParticipant


def chain_evaluator(env, policy, episodes: int) -> dict:
    """The policy alone for a few chain episodes (the toy world has no test split)."""
    rets, succ = [], []
    for _ in range(episodes):
        obs, ret = env.reset(), 0.0
        for _t in range(50):
            res = env.step(policy(obs))
            ret, obs = ret + res.reward, res.obs
            if res.done:
                break
        rets.append(ret)
        succ.append(float(res.success))
    return {"episodes": episodes, "return_mean": float(np.mean(rets)), "return_std": float(np.std(rets)),
            "cost_mean": 0.0, "cost_std": 0.0, "success_rate": float(np.mean(succ))}


def opts(tmp_path: Path, **kw) -> HeadlessOptions:
    return HeadlessOptions(checkpoint_dir=tmp_path / "ckpt", block_steps=60, practice_steps=10, test_episodes=2,
                           checkpoint_every=15, **kw)


def test_headless_session_fills_the_database(tmp_path: Path, pilot) -> None:
    env = ChainEnv(length=8, danger=(5,), seed=0)
    with StudyStore(tmp_path / "s.sqlite") as store:
        s = run_session(store, pilot, env, ChainParticipant(env, seed=0), opts(tmp_path), participant_id="P001",
                        evaluator=chain_evaluator)
        assert s.state == SessionState.COMPLETED
        blocks = store.blocks(s.session_id)
        assert [(b["kind"], b["status"]) for b in blocks] == [("practice", "completed"), ("condition", "completed"),
                                                              ("condition", "completed")]
        truths = 0
        for b in blocks[1:]:
            # A takeover running at the budget is cut there: the block ends exactly on it.
            assert b["env_steps_done"] == 60 and len(store.steps(b["block_id"])) == 60
            ck = store.checkpoints(b["block_id"])
            assert ck and all(Path(c["path"]).is_file() and len(c["sha256"]) == 64 for c in ck)
            # A simulated participant's ground truth is stored beside each answer (exact here: no flips).
            answered = [t for t in store.takeovers(b["block_id"]) if t["evaluation"] is not None]
            assert all(t["evaluation_truth"] == t["evaluation"] for t in answered)
            truths += len(answered)
            (ev,) = store.query("SELECT * FROM evaluations WHERE block_id = ?", (b["block_id"],))
            assert ev["episodes"] == 2
        assert truths > 0  # the agent-gated block asked, and its truths were stored
        assert {a["instrument_id"] for a in store.answers(s.session_id)} == {"agsa3item", "pilotfeedback"}
        assert any("simulated" in n["text"] for n in store.notes(session_id=s.session_id))
        rows = {r["condition"]: r for r in rd.table4(rd.block_metrics(store))}
        assert set(rows) == {"agsa", "pvp"}
        # Withdrawal removes the checkpoint files too.
        paths = [c["path"] for b in blocks for c in store.checkpoints(b["block_id"])]
        tomb = withdraw(store, "P001")
        assert set(tomb["files_deleted"]) == set(paths) and not any(Path(p).exists() for p in paths)


def test_killed_block_resumes_from_its_last_checkpoint(tmp_path: Path, pilot) -> None:
    env = ChainEnv(length=8, danger=(5,), seed=0)
    part = ChainParticipant(env, seed=0)
    store = StudyStore(tmp_path / "s.sqlite")
    with pytest.raises(SessionStopped):
        run_session(store, pilot, env, part, opts(tmp_path, stop_after_env_steps=40), participant_id="P001",
                    evaluator=chain_evaluator)
    store.flush()
    store._conn.close()  # left as a crash leaves it: no block end, no session end
    store._closed = True

    with StudyStore(tmp_path / "s.sqlite") as store:
        (row,) = store.interrupted_sessions()
        blocks = store.blocks(row["session_id"])
        # The practice block (10 steps) finished; the first condition block died at step 40.
        first = blocks[-1]
        assert first["kind"] == "condition" and first["status"] == "running"
        last = store.last_checkpoint([first["block_id"]])
        assert last is not None and 15 <= last["env_step"] < 40
        s = StudySession.resume(store, pilot, row["session_id"])
        s = run_session(store, pilot, env, part, opts(tmp_path), session=s, evaluator=chain_evaluator)
        assert s.state == SessionState.COMPLETED
        again = [b for b in store.blocks(row["session_id"]) if b["block_index"] == first["block_index"]]
        assert [(b["attempt"], b["status"]) for b in again] == [(1, "interrupted"), (2, "completed")]
        retry = again[1]
        assert retry["resumed_from_checkpoint"] == last["checkpoint_id"] and retry["start_env_step"] == last["env_step"]
        # The loop continued counting from the checkpoint: the retry's first step is the checkpoint's step.
        assert store.steps(retry["block_id"])[0]["env_step"] == last["env_step"]
        (bm,) = [b for b in rd.block_metrics(store) if b.block_index == first["block_index"]]
        assert [x["env_step"] for x in bm.steps] == list(range(retry["env_steps_done"]))
        assert retry["env_steps_done"] == 60  # the resumed block ends exactly at its budget
        out = tmp_path / "exp"
        export(store, out)
        blk = read_tsv(out / "sub-P001/ses-1/beh/sub-P001_ses-1_blocks.tsv")
        assert [b["attempt"] for b in blk if b["block_index"] == str(first["block_index"])] == ["1", "2"]


def test_practice_steps_0_means_no_practice_block(tmp_path: Path, pilot) -> None:
    """0 means 0: no practice block, not 'not given' (the protocol's 600 steps)."""
    env = ChainEnv(length=8, danger=(5,), seed=0)
    o = HeadlessOptions(checkpoint_dir=tmp_path / "ckpt", block_steps=20, practice_steps=0, test_episodes=0)
    with StudyStore(tmp_path / "s.sqlite") as store:
        s = run_session(store, pilot, env, ChainParticipant(env, seed=0), o, participant_id="P001",
                        evaluator=chain_evaluator)
        assert s.state == SessionState.COMPLETED
        blocks = store.blocks(s.session_id)
        assert [b["kind"] for b in blocks] == ["condition", "condition"]
        assert all(b["env_steps_budget"] == 20 for b in blocks)
        assert store.query("SELECT COUNT(*) AS n FROM evaluations")[0]["n"] == 0
        with pytest.raises(UserError, match="at least 1 step"):
            s.set_budgets(condition_steps=0)


@pytest.mark.parametrize("practice_again", [0, None])
def test_a_session_run_without_practice_resumes_its_interrupted_block(tmp_path: Path, pilot, practice_again) -> None:
    """Practice dropped (--practice-steps 0) when the session first ran: resuming it, with or without 0
    again, continues the interrupted block from its checkpoint (attempt 2), and no practice is run."""
    env = ChainEnv(length=8, danger=(5,), seed=0)
    part = ChainParticipant(env, seed=0)
    store = StudyStore(tmp_path / "s.sqlite")
    with pytest.raises(SessionStopped):
        run_session(store, pilot, env, part, replace(opts(tmp_path, stop_after_env_steps=40), practice_steps=0),
                    participant_id="P001", evaluator=chain_evaluator)
    store.flush()
    store._conn.close()
    store._closed = True
    with StudyStore(tmp_path / "s.sqlite") as store:
        (row,) = store.interrupted_sessions()
        (first,) = store.blocks(row["session_id"])
        last = store.last_checkpoint([first["block_id"]])
        assert first["kind"] == "condition" and last is not None
        s = StudySession.resume(store, pilot, row["session_id"])
        o = opts(tmp_path) if practice_again is None else replace(opts(tmp_path), practice_steps=practice_again)
        s = run_session(store, pilot, env, part, o, session=s, evaluator=chain_evaluator)
        assert s.state == SessionState.COMPLETED
        blocks = store.blocks(row["session_id"])
        assert [b["kind"] for b in blocks] == ["condition"] * 3
        again = [b for b in blocks if b["block_index"] == first["block_index"]]
        assert [(b["attempt"], b["status"]) for b in again] == [(1, "interrupted"), (2, "completed")]
        assert again[1]["resumed_from_checkpoint"] == last["checkpoint_id"]
