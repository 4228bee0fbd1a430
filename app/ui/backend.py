"""The app's link to the study core: session records, block construction, event recording.

This is a thin adapter, not logic of its own: it calls ``StudyStore`` for every record,
``Protocol`` for every setting, and builds each block from the AGSA core exactly as the
headless runner does (``Trainer`` -> ``make_agents`` -> ``InteractionLoop``). It exists so
that the Qt screens talk to one object; when app/core/session.py's state machine and
app/core/recorder.py are available the screens keep this interface.

Resuming restarts at a block boundary (jsPsych's recommendation): blocks recorded as
completed are skipped, an interrupted block is run again as a new attempt.
"""

from __future__ import annotations

import hashlib
import logging
import time
from dataclasses import asdict, dataclass, is_dataclass
from typing import Any

from agsa.conditions import get_condition
from app.core.protocol import Protocol
from app.core.questionnaires import Instrument, make_answer

log = logging.getLogger("app.ui.backend")
APP_VERSION = "0.1.0"


@dataclass(frozen=True)
class BlockPlan:
    """One block of the session, in order."""

    index: int
    kind: str
    """'practice' or 'condition'."""
    condition: str
    """Protocol condition name."""
    env_steps: int
    label: str


@dataclass
class BlockRuntime:
    """What runs one block: the core objects and the block's database row."""

    plan: BlockPlan
    block_id: int
    trainer: Any
    loop: Any
    human_gated: bool
    updates_per_step: float
    train: bool
    """False for practice: its data is never trained on."""


def _plain(obj: Any) -> dict[str, Any]:
    return asdict(obj) if is_dataclass(obj) else dict(obj)


class SessionBackend:
    """One session of one participant, from consent to the closing screen."""

    def __init__(self, store: Any, protocol: Protocol, participant_id: str, operator: str = "",
                 seed: int = 0, session_id: int | None = None, env_factory: Any = None) -> None:
        self.store = store
        self.protocol = protocol
        self.participant_id = participant_id
        self.operator = operator
        self.seed = seed
        self.env: Any = None
        self.env_factory = env_factory
        """protocol -> DrivingEnv; the window shares one env across sessions (MetaDrive: one per process)."""
        self.session_id = session_id
        self.block: BlockRuntime | None = None
        self._takeover_id: int | None = None
        self._pause_id: int | None = None
        self.resumed = session_id is not None
        if session_id is None:
            p = protocol
            self.session_id = store.start_session(participant_id, p.name, p.model.study.version, p.sha256, p.text,
                                                  APP_VERSION, operator)
        else:
            store.claim_session(session_id)
        self.set_state("started" if not self.resumed else "resumed")

    # -- session ------------------------------------------------------------------------------
    def set_state(self, state: str) -> None:
        self.store.set_session_state(self.session_id, state, "running")

    def add_note(self, text: str) -> None:
        if text:
            self.store.add_note(text, session_id=self.session_id, participant_id=self.participant_id)

    @property
    def consent_text(self) -> str:
        return self.protocol.read_text("consent")

    def has_consent(self) -> bool:
        return any(c["agreed"] for c in self.store.consents(self.session_id))

    def record_consent(self, agreed: bool) -> None:
        text = self.consent_text
        self.store.record_consent(self.session_id, self.protocol.model.texts.consent_version,
                                  hashlib.sha256(text.encode("utf-8")).hexdigest(), agreed)
        if not agreed:  # declining ends the session; only the refusal itself is kept
            self.store.end_session(self.session_id, status="declined")

    def finish(self, status: str = "completed") -> None:
        self.store.flush()
        self.store.end_session(self.session_id, status=status)

    def interrupt(self) -> None:
        """Leave the session resumable (quit mid-session)."""
        self.store.flush()
        self.store.set_session_state(self.session_id, "interrupted", "interrupted")

    # -- blocks -------------------------------------------------------------------------------
    def order(self) -> list[str]:
        row = self.store.participant(self.participant_id)
        return list(row["condition_order"]) if row else self.protocol.conditions

    def plan(self) -> list[BlockPlan]:
        b = self.protocol.model.blocks
        order = self.order()
        plans: list[BlockPlan] = []
        if b.practice_steps > 0:
            plans.append(BlockPlan(0, "practice", order[0], b.practice_steps, "Practice"))
        for i, c in enumerate(order, 1):
            plans.append(BlockPlan(len(plans), "condition", c, b.env_steps, f"Block {i} of {len(order)}"))
        return plans

    def remaining(self) -> list[BlockPlan]:
        done = {(r["block_index"], r["kind"]) for r in self.store.blocks(self.session_id) if r["status"] == "completed"}
        return [p for p in self.plan() if (p.index, p.kind) not in done]

    def ensure_env(self) -> Any:
        if self.env is None:
            if self.env_factory is not None:
                self.env = self.env_factory(self.protocol)
            else:
                from agsa.sim.env import DrivingEnv

                self.env = DrivingEnv(self.protocol.env_config(), split="train", seed=self.seed)
        return self.env

    def start_block(self, plan: BlockPlan, participant: Any) -> BlockRuntime:
        from agsa.loop import InteractionLoop
        from agsa.trainer import Trainer

        env = self.ensure_env()
        proto_cond = self.protocol.condition(plan.condition)
        cond = get_condition(proto_cond.method_name)
        cfg = cond.config(self.protocol.agsa_config(plan.condition))
        seed = self.seed * 1000 + plan.index
        trainer = Trainer(env.obs_dim, env.act_dim, cfg, cond, seed)
        agents = trainer.make_agents(seed)
        loop = InteractionLoop(env, agents, trainer.buffers, cfg, participant, cond)
        attempts = [r for r in self.store.blocks(self.session_id) if r["block_index"] == plan.index]
        block_id = self.store.start_block(self.session_id, plan.index, plan.kind, plan.condition, plan.env_steps,
                                          attempt=len(attempts) + 1,
                                          resumed_from_block=attempts[-1]["block_id"] if attempts else None)
        self.block = BlockRuntime(plan, block_id, trainer, loop, cond.human_gated, cfg.updates_per_step,
                                  train=plan.kind != "practice")
        self._takeover_id = None
        self.set_state(f"block:{plan.index}")
        return self.block

    def end_block(self, status: str = "completed", env_steps_done: int | None = None) -> None:
        if self.block is None:
            return
        self.store.flush()
        self.store.end_block(self.block.block_id, status=status, env_steps_done=env_steps_done)
        self.block = None

    # -- recording (what app/core/recorder.py will do) ------------------------------------------
    def record_events(self, events: list) -> None:
        blk = self.block
        if blk is None:
            return
        bid = blk.block_id
        for ev in events:
            kind = type(ev).__name__
            if kind == "StepRecord":
                self.store.add_step(bid, ev, t_mono=time.monotonic())
            elif kind == "TakeoverRequested":
                self._takeover_id = self.store.add_takeover_request(bid, ev.env_step, ev.tendency)
            elif kind == "SegmentFinished":
                if self._takeover_id is not None:
                    self.store.finish_takeover(self._takeover_id, ev.segment, ev.start_step, ev.end_step,
                                               ev.evaluation, ev.evaluation_rt_s, ev.preference, ev.preference_rt_s)
                    self._takeover_id = None
            elif kind == "EpisodeEnded":
                d = _plain(ev)
                d["return_"] = d.get("episodic_return", 0.0)
                d["cost"] = d.get("episodic_cost", 0.0)
                self.store.add_episode(bid, d)

    def record_training(self, env_step: int, stats: Any) -> None:
        if self.block is not None:
            self.store.add_training_progress(self.block.block_id, env_step, _plain(stats))

    def start_pause(self, by: str) -> None:
        if self._pause_id is None:
            self._pause_id = self.store.start_pause(self.session_id, self.block.block_id if self.block else None, by)

    def end_pause(self) -> None:
        if self._pause_id is not None:
            self.store.end_pause(self._pause_id)
            self._pause_id = None

    def record_questionnaire(self, inst: Instrument, answers: dict[str, int], meta: dict[str, Any],
                             block: BlockPlan | None) -> None:
        order = meta.get("order", [it.id for it in inst.items])
        rts = meta.get("rt_s", {})
        rows = [make_answer(inst, iid, answers[iid], order.index(iid), rts.get(iid)) for iid in order]
        block_id = None
        if block is not None:
            done = [r for r in self.store.blocks(self.session_id) if r["block_index"] == block.index]
            block_id = done[-1]["block_id"] if done else None
        self.store.add_answers(self.session_id, block_id, block.condition if block else None, rows)

    def questionnaire_done(self, inst_id: str, block: BlockPlan | None) -> bool:
        """Resuming: was this instrument already answered for this block?"""
        cond = block.condition if block else None
        return any(a["instrument_id"] == inst_id and a["condition"] == cond
                   for a in self.store.answers(self.session_id))

    def close(self) -> None:
        if self.env is not None and self.env_factory is None:  # a shared env is closed by its owner
            self.env.close()
        self.env = None
