"""A whole study session run headless with a simulated participant, written to the study database.

The same ``StudySession`` state machine the app drives, with the real interaction
loop, trainer and recorder: consent -> instructions -> practice -> the condition
blocks in the participant's counterbalanced order (each built and scheduled by
app/core/study_block.py and agsa/block.py exactly as in the app, training inline, a
checkpoint every ``blocks.checkpoint_every`` steps at an episode boundary, the learning
agent evaluated alone on the held-out maps at the end of each block) -> questionnaires
-> closing. It fills a database exactly as a lab session would, so export, report,
crash-resume and withdrawal can be exercised end to end without a person.

Questionnaire answers of a simulated participant are *simulated*: drawn from a
seeded generator around values derived from the block's own outcomes (test success
for Performance, the participant's share of control for Devotion and Anxiety). A
note of kind ``event`` says so in every such session; they are pipeline data, not
findings.

Resuming (``session`` from ``StudySession.resume``): the interrupted block restarts
from its last checkpoint, loaded into the trainer *and* the loop (so the loop's step
count continues from the checkpoint and the recorder needs no offset).
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from app.core.protocol import Protocol
from app.core.questionnaires import Answer, Instrument, make_answer
from app.core.session import BlockPlan, SessionState, StudySession
from app.core.storage import StudyStore
from app.core.study_block import evaluation_summary, open_block
from app.core.version import app_version

log = logging.getLogger("app.core.headless_session")

Evaluator = Callable[[Any, Callable[[np.ndarray], np.ndarray], int], dict[str, Any]]
"""(env, deterministic policy, episodes) -> summary dict with return_mean, cost_mean, success_rate, ..."""


@dataclass(frozen=True)
class HeadlessOptions:
    """Knobs of a headless session; None keeps the protocol's value."""

    checkpoint_dir: Path
    """Where checkpoints go (one file per checkpoint, registered in the database)."""
    seed: int = 0
    block_steps: int | None = None
    """Override blocks.env_steps (short runs)."""
    practice_steps: int | None = None
    test_episodes: int | None = None
    checkpoint_every: int | None = None
    stop_after_env_steps: int | None = None
    """Stop abruptly (raise SessionStopped) once a block reaches this many steps: a crash, for tests."""


class SessionStopped(RuntimeError):
    """Raised by ``stop_after_env_steps``: the session was left as a crash would leave it."""


def driving_evaluator(env: Any, policy: Callable[[np.ndarray], np.ndarray], episodes: int) -> dict[str, Any]:
    """The learning agent alone on the held-out MetaDrive maps (Table 4 'Testing')."""
    from agsa.evaluation import evaluate_policy

    s = evaluate_policy(env, policy, episodes)
    env.use_split("train")
    return evaluation_summary(s)


def simulated_answers(inst: Instrument, rng: np.random.Generator, outcome: dict[str, float]) -> list[Answer]:
    """Seeded answers around the block's outcomes (see the module docstring); every item answered."""
    centre = {
        "performance": 1 + 4 * outcome.get("success_rate", 0.0),
        "devotion": 1 + 4 * outcome.get("human_share", 0.0),
        "anxiety": 1.5 + 3 * outcome.get("human_share", 0.0),
    }
    out = []
    for pos, it in enumerate(inst.presented_order(rng)):
        ticks = np.asarray(it.ticks)
        frac = (centre.get(it.id, 3.0) - 1) / 4 if it.high == 5 and it.low == 1 else rng.uniform(0.2, 0.8)
        target = it.low + float(np.clip(frac + rng.normal(0, 0.15), 0, 1)) * (it.high - it.low)
        out.append(make_answer(inst, it.id, int(ticks[np.argmin(np.abs(ticks - target))]), pos,
                               rt_s=float(rng.uniform(1.0, 4.0))))
    return out


def run_block(store: StudyStore, protocol: Protocol, session: StudySession, plan: BlockPlan, env: Any,
              participant: Any, opts: HeadlessOptions, evaluator: Evaluator) -> dict[str, float]:
    """Run one started block to its budget; returns the outcomes the simulated answers lean on."""
    import torch

    torch.set_num_threads(1)
    every = opts.checkpoint_every or protocol.model.blocks.checkpoint_every
    block = open_block(store, protocol, session.session_id, session.participant_id, plan, env, participant,
                       opts.seed, opts.checkpoint_dir, every, inline=True)
    loop = block.loop
    if opts.stop_after_env_steps is not None:
        stop_at = opts.stop_after_env_steps

        def crash(_events: list[Any]) -> None:
            if loop.stats.env_steps >= stop_at:
                raise SessionStopped(f"stopped at env step {loop.stats.env_steps}")

        block.hooks.on_events = crash
    block.recorder.attach(loop)
    try:
        block.runner.run()
    finally:
        block.recorder.detach()
    s = loop.stats
    outcome = {"human_share": s.human_steps / max(1, s.env_steps), "success_rate": 0.0}
    episodes = opts.test_episodes if opts.test_episodes is not None else protocol.model.blocks.test_episodes
    try:
        if block.train and episodes > 0:
            ckpt = block.final_checkpoint()
            summary = evaluator(env, lambda o: loop.agents.policy.act(o, explore=False), episodes)
            assert plan.block_id is not None
            store.add_evaluation(plan.block_id, summary, checkpoint_id=ckpt)
            outcome["success_rate"] = float(summary.get("success_rate") or 0.0)
    finally:
        block.close()
    session.finish_block(s.env_steps)
    return outcome


def run_session(store: StudyStore, protocol: Protocol, env: Any, participant: Any, opts: HeadlessOptions,
                participant_id: str | None = None, session: StudySession | None = None,
                evaluator: Evaluator = driving_evaluator) -> StudySession:
    """Drive a new (``participant_id``) or resumed (``session``) session to completion."""
    if session is None:
        assert participant_id is not None
        session = StudySession.new(store, protocol, participant_id, app_version(), operator="headless")
        store.add_note("simulated participant; questionnaire answers are simulated (headless_session)",
                       session_id=session.session_id, kind="event", author="app")
    session.set_budgets(opts.block_steps, opts.practice_steps)
    rng = np.random.default_rng([opts.seed, session.session_id])
    outcome: dict[str, float] = {}
    while session.state not in (SessionState.COMPLETED, SessionState.DECLINED, SessionState.ABORTED):
        st = session.state
        if st == SessionState.CONSENT:
            session.give_consent(True, {c: True for c in protocol.model.texts.consent_choices})
        elif st == SessionState.INSTRUCTIONS:
            session.instructions_done()
        elif st == SessionState.READY:
            plan = session.start_block()
            outcome = run_block(store, protocol, session, plan, env, participant, opts, evaluator)
        elif st in (SessionState.QUESTIONNAIRE, SessionState.CLOSING) and session.pending_instruments:
            inst = session.pending_instruments[0]
            session.submit_questionnaire(inst.id, simulated_answers(inst, rng, outcome))
        elif st == SessionState.CLOSING:
            session.finish()
        else:  # pragma: no cover - paused is never entered headless
            raise RuntimeError(f"unexpected session state {st}")
    return session
