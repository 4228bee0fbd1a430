"""Helpers that drive a session through the real store, shared by the study-data tests."""

from __future__ import annotations

import sqlite3
from pathlib import Path

from app.core.migrations import MIGRATIONS
from app.core.questionnaires import Answer, Instrument, make_answer
from app.core.session import SessionState, StudySession


def step_row(env_step: int, episode: int = 0, controller: str = "agent", cost: float = 0.0) -> dict:
    return {
        "env_step": env_step, "episode": episode, "map_seed": 100 + episode, "controller": controller,
        "agent_action": [0.1 * (env_step % 5), 0.5], "executed_action": [-0.2, 0.25 + 0.001 * env_step],
        "gate_tendency": 0.01 * (env_step % 100), "gate_q0": 0.5, "gate_q1": 0.25, "cost": cost,
        "reward": 0.75, "success": False, "route_completion": 0.001 * env_step, "done": False,
        # Remote-operation effects as the app records them; every third step none (a headless step).
        **({"latency_ms": 20.0 + env_step % 7, "input_age_ms": 31.25 + env_step, "speedup": 1.5}
           if env_step % 3 else {}),
    }


def answers_for(inst: Instrument, base: int = 0) -> list[Answer]:
    """One valid answer per item, values varying with ``base`` and the position."""
    out = []
    for pos, it in enumerate(inst.presented_order(None)):
        ticks = it.ticks
        out.append(make_answer(inst, it.id, ticks[(base + pos) % len(ticks)], pos, rt_s=1.5 + pos))
    return out


def run_block(session: StudySession, n_steps: int, takeovers: int = 1, checkpoint_at: int | None = None) -> int:
    """Start the next block, write steps, takeovers and a checkpoint through the store, finish it."""
    store = session.store
    plan = session.start_block()
    assert plan.block_id is not None
    start = plan.start_env_step
    for i in range(start, start + n_steps):
        store.add_step(plan.block_id, step_row(i, controller="human" if i % 10 < 4 else "agent"))
    for k in range(takeovers):
        t = store.add_takeover_request(plan.block_id, start + 10 * k, 0.8)
        store.finish_takeover(t, k, start + 10 * k, start + 10 * k + 4, k % 2, 0.9, None if k == 0 else 0.5, 1.1)
    store.add_episode(plan.block_id, {"episode": 0, "map_seed": 100, "return_": 12.5, "cost": 1.0, "success": True,
                                      "route_completion": 0.9, "length": n_steps, "ended_in_takeover": False})
    if checkpoint_at is not None:
        store.add_checkpoint(plan.block_id, checkpoint_at, f"/nonexistent/ckpt_{plan.block_id}.pt", [session.session_id])
    store.add_evaluation(plan.block_id, {"episodes": 3, "return_mean": 100.0 + plan.index, "return_std": 5.0,
                                         "cost_mean": 2.0, "cost_std": 1.0, "success_rate": 0.33})
    session.finish_block(start + n_steps)
    return plan.block_id


def complete_session(session: StudySession, n_steps: int = 30) -> None:
    """Drive a session from consent to completed, answering every instrument."""
    if session.state == SessionState.CONSENT:
        session.give_consent(True, {c: True for c in session.protocol.model.texts.consent_choices})
    if session.state == SessionState.INSTRUCTIONS:
        session.instructions_done()
    k = 0
    while session.state != SessionState.COMPLETED:
        if session.state == SessionState.READY:
            run_block(session, n_steps, checkpoint_at=n_steps // 2)
        elif session.state in (SessionState.QUESTIONNAIRE, SessionState.CLOSING) and session.pending_instruments:
            inst = session.pending_instruments[0]
            session.submit_questionnaire(inst.id, answers_for(inst, k))
            k += 1
        elif session.state == SessionState.CLOSING:
            session.finish()
        else:  # pragma: no cover - a bug in the state machine
            raise AssertionError(f"stuck in {session.state}")


def old_database(path: Path, version: int, controller: str = "agent") -> None:
    """A study file as an app of schema ``version`` left it: one participant, session, block and step."""
    con = sqlite3.connect(path)
    for v in range(version):
        con.executescript(f"BEGIN;\n{MIGRATIONS[v]}\nPRAGMA user_version = {v + 1};\nCOMMIT;")
    con.executescript(
        "INSERT INTO participants VALUES ('P001', 1, 'pilot', '[\"agsa\"]', '2026-01-01T00:00:00.000+00:00', 'active');"
        "INSERT INTO sessions (session_id, participant_id, session_number, protocol_name, protocol_version,"
        " protocol_sha256, protocol_text, app_version, started_utc, anchor_mono)"
        " VALUES (1, 'P001', 1, 'pilot', '1', 'x', '', '0.0.1', '2026-01-01T00:00:00.000+00:00', 5.0);"
        "INSERT INTO blocks (block_id, session_id, block_index, kind, condition, env_steps_budget, started_utc,"
        " anchor_utc, anchor_mono) VALUES (1, 1, 1, 'condition', 'agsa', 10, '2026-01-01T00:00:00.000+00:00', 0, 5.0);"
    )
    con.execute("INSERT INTO steps (block_id, env_step, episode, t_mono, controller, cost, reward, success, done)"
                " VALUES (1, 0, 0, 6.0, ?, 0.0, 0.5, 0, 0)", (controller,))
    con.commit()
    con.close()
