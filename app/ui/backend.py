"""The app's link to the study core: ``StudySession`` for the sequence, ``Recorder`` for events.

A thin adapter, no logic of its own: the session state machine (app/core/session.py)
decides what comes next and records every transition; the recorder writes the loop's
events; each block is built from the AGSA core exactly as the headless runner does
(``Trainer`` -> ``make_agents`` -> ``InteractionLoop``). The screens talk to this one object.
"""

from __future__ import annotations

import logging
from dataclasses import asdict, dataclass, is_dataclass
from typing import Any

from agsa.conditions import get_condition
from app.core.protocol import Protocol
from app.core.questionnaires import Instrument, make_answer
from app.core.recorder import Recorder
from app.core.session import BlockPlan, SessionState, StudySession
from app.core.version import app_version

log = logging.getLogger("app.ui.backend")


@dataclass
class BlockRuntime:
    """What runs one block: the core objects and the block's plan (with its database id)."""

    plan: BlockPlan
    trainer: Any
    loop: Any
    recorder: Recorder
    human_gated: bool
    updates_per_step: float
    train: bool
    """False for practice: its data is never trained on."""


def _plain(obj: Any) -> dict[str, Any]:
    return asdict(obj) if is_dataclass(obj) else dict(obj)


def block_label(session: StudySession, plan: BlockPlan) -> str:
    if plan.kind == "practice":
        return "Practice"
    n = sum(1 for p in session.plans if p.kind == "condition")
    return f"Block {plan.index} of {n}"


class SessionBackend:
    """One session of one participant, from consent to the closing screen."""

    def __init__(self, store: Any, protocol: Protocol, participant_id: str, operator: str = "",
                 seed: int = 0, session_id: int | None = None, env_factory: Any = None) -> None:
        self.store = store
        self.protocol = protocol
        self.seed = seed
        self.env: Any = None
        self.env_factory = env_factory
        """protocol -> DrivingEnv; the window shares one env across sessions (MetaDrive: one per process)."""
        self.block: BlockRuntime | None = None
        self.resumed = session_id is not None
        if session_id is None:
            self.session = StudySession.new(store, protocol, participant_id, app_version(), operator=operator)
        else:
            self.session = StudySession.resume(store, protocol, session_id)
        self.participant_id = self.session.participant_id
        self.session_id = self.session.session_id

    @property
    def state(self) -> SessionState:
        return self.session.state

    def add_note(self, text: str) -> None:
        if text:
            self.store.add_note(text, session_id=self.session_id, participant_id=self.participant_id)

    @property
    def consent_text(self) -> str:
        return self.session.consent_text()

    def record_consent(self, agreed: bool, choices: dict[str, bool] | None = None) -> None:
        self.session.give_consent(agreed, choices)

    def instructions_done(self) -> None:
        if self.session.state == SessionState.INSTRUCTIONS:
            self.session.instructions_done()

    def finish(self) -> None:
        self.store.flush()
        self.session.finish()

    def interrupt(self) -> None:
        """Leave the session resumable (quit mid-session): the running block restarts on resume."""
        if self.block is not None:
            self.block.recorder.detach()
            self.block = None
        self.store.flush()
        if self.session.state not in (SessionState.COMPLETED, SessionState.DECLINED, SessionState.ABORTED):
            self.store.set_session_state(self.session_id, self.session.state.value, "interrupted")

    # -- blocks -------------------------------------------------------------------------------
    def set_budgets(self, condition_steps: int | None = None, practice_steps: int | None = None) -> None:
        """Launch options (demos, tests): the step budgets of the blocks not run yet (None keeps the
        protocol's); ``practice_steps = 0`` drops the practice block (``StudySession.set_budgets``)."""
        self.session.set_budgets(condition_steps, practice_steps)

    def next_block(self) -> BlockPlan | None:
        return self.session.next_block

    def ensure_env(self) -> Any:
        if self.env is None:
            if self.env_factory is not None:
                self.env = self.env_factory(self.protocol)
            else:
                from agsa.sim.env import DrivingEnv

                self.env = DrivingEnv(self.protocol.env_config(), split="train", seed=self.seed)
        return self.env

    def human_gated(self, plan: BlockPlan) -> bool:
        return get_condition(self.protocol.condition(plan.condition).method_name).human_gated

    def start_block(self, participant: Any) -> BlockRuntime:
        from agsa.loop import InteractionLoop
        from agsa.trainer import Trainer

        plan = self.session.start_block()
        env = self.ensure_env()
        cond = get_condition(self.protocol.condition(plan.condition).method_name)
        cfg = cond.config(self.protocol.agsa_config(plan.condition))
        seed = self.seed * 1000 + plan.index
        trainer = Trainer(env.obs_dim, env.act_dim, cfg, cond, seed)
        agents = trainer.make_agents(seed)
        loop = InteractionLoop(env, agents, trainer.buffers, cfg, participant, cond)
        loop.step_limit = plan.env_steps  # a takeover at the budget is cut there: the block ends on it
        if plan.checkpoint:
            # Trainer *and* loop: the step count continues from the checkpoint (no recorder offset).
            self._load_checkpoint(trainer, loop, plan.checkpoint)
        recorder = Recorder(self.store, plan.block_id)
        self.block = BlockRuntime(plan, trainer, loop, recorder, cond.human_gated, cfg.updates_per_step,
                                  train=plan.kind != "practice")
        return self.block

    def _load_checkpoint(self, trainer: Any, loop: Any, ckpt: dict[str, Any]) -> None:
        try:
            from agsa.checkpoint import load_checkpoint

            load_checkpoint(ckpt["path"], trainer, loop)
        except Exception as exc:  # a damaged checkpoint restarts the block from scratch, loudly
            log.error("could not load checkpoint %s (%s); the block restarts from scratch", ckpt.get("path"), exc)
            self.add_note(f"checkpoint {ckpt.get('checkpoint_id')} could not be loaded: {exc}")

    # -- checkpoints and the held-out evaluation (as app/core/headless_session.py does) ----------
    @property
    def checkpoint_every(self) -> int:
        return int(self.protocol.model.blocks.checkpoint_every)

    @property
    def test_episodes(self) -> int:
        return int(self.protocol.model.blocks.test_episodes)

    def save_checkpoint(self) -> int | None:
        """Checkpoint the running block (call at an episode boundary); returns the checkpoint id."""
        import hashlib
        from pathlib import Path

        from agsa.checkpoint import save_checkpoint

        blk = self.block
        if blk is None or not blk.train:
            return None
        plan, loop = blk.plan, blk.loop
        folder = Path(self.store.path).parent / "checkpoints"
        name = f"{self.participant_id}_ses{self.session_id}_b{plan.index}_a{plan.attempt}_{loop.stats.env_steps}.pt"
        path = save_checkpoint(folder / name, blk.trainer, loop)
        digest = hashlib.sha256(path.read_bytes()).hexdigest()
        return self.store.add_checkpoint(plan.block_id, loop.stats.env_steps, path, [self.session_id], sha256=digest)

    def evaluation_seeds(self) -> list[int]:
        """The held-out test maps of the evaluation, in order (agsa.evaluation's convention)."""
        tm = self.ensure_env().cfg.test_maps
        return [tm.start_seed + i % tm.num_scenarios for i in range(self.test_episodes)]

    def record_evaluation(self, stats: list[Any], checkpoint_id: int | None) -> dict[str, Any]:
        from agsa.evaluation import EvalSummary

        s = EvalSummary.of(stats)
        summary = {"episodes": s.episodes, "return_mean": s.episodic_return, "return_std": s.episodic_return_std,
                   "cost_mean": s.episodic_cost, "cost_std": s.episodic_cost_std, "success_rate": s.success_rate,
                   "route_completion_mean": s.route_completion}
        if self.block is not None:
            self.store.add_evaluation(self.block.plan.block_id, summary, checkpoint_id=checkpoint_id)
        return summary

    def end_block(self, env_steps_done: int) -> None:
        if self.block is None:
            return
        self.block.recorder.detach()
        self.block = None
        self.session.finish_block(env_steps_done)

    def record_events(self, events: list) -> None:
        if self.block is not None:
            self.block.recorder.record_all(events)

    def record_training(self, env_step: int, stats: Any) -> None:
        if self.block is not None:
            self.store.add_training_progress(self.block.plan.block_id, env_step, _plain(stats))

    def pause(self, by: str) -> None:
        if not self.session.paused:
            self.session.pause(by)

    def resume_pause(self) -> None:
        if self.session.paused:
            self.session.resume_pause()

    # -- questionnaires -------------------------------------------------------------------------
    def pending_instrument(self) -> Instrument | None:
        pending = self.session.pending_instruments
        return pending[0] if pending else None

    def submit_questionnaire(self, inst: Instrument, answers: dict[str, int], meta: dict[str, Any]) -> None:
        order = meta.get("order", [it.id for it in inst.items])
        rts = meta.get("rt_s", {})
        rows = [make_answer(inst, iid, answers[iid], order.index(iid), rts.get(iid)) for iid in order]
        self.session.submit_questionnaire(inst.id, rows)

    def close(self) -> None:
        if self.env is not None and self.env_factory is None:  # a shared env is closed by its owner
            self.env.close()
        self.env = None
