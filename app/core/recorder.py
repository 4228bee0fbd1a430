"""Writes the interaction loop's events to the study database.

The same recorder serves the desktop app and the headless ``simulate`` command:
``Recorder(store, block_id).attach(loop)`` connects it to ``loop.sig_event``
(docs/contracts.md), or a caller hands it each event list ``loop.step()`` returns
with ``record_all``. Use one of the two, not both, or events are written twice
(steps are idempotent by (block, env_step); takeovers are not).

Events are matched on their types (agsa/events.py, and ``AppliedInput`` of
app.core.devices.latency); anything else is counted and ignored:

* ``StepRecord`` -> one buffered step row (committed within a second), with the car's pose
  (``x``, ``y``, ``heading``, ``speed``; NULL where the env reports none) for replay;
* ``AppliedInput`` (app.core.devices.latency, what ``ParticipantInput.step`` returns) -> its
  ``latency_ms``, ``input_age_ms`` and ``speedup`` go into the *next* step row of the same
  batch (the app emits it ahead of the step's events); without one those columns stay NULL
  (the headless runner, which injects no latency). ``set_step_input`` does the same directly;
* ``TakeoverRequested`` -> a takeover row committed at once (status 'requested');
* ``TakeoverWithdrawn`` -> that row marked 'withdrawn' (the episode ended during a slowed alert);
* ``SegmentFinished`` -> that row completed with I, p and response times, committed at once;
* ``EpisodeEnded`` -> one episode row, committed at once.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

from agsa.events import EpisodeEnded, SegmentFinished, StepRecord, TakeoverRequested, TakeoverWithdrawn
from app.core.devices.latency import AppliedInput
from app.core.storage import StudyStore

log = logging.getLogger("app.core.recorder")


class Recorder:
    """Routes loop events of one block to the store."""

    def __init__(self, store: StudyStore, block_id: int) -> None:
        self.store = store
        self.block_id = block_id
        self._open_takeover: int | None = None
        self._last_step: int | None = None
        self._step_input: dict[str, float | None] | None = None
        """Remote-operation effects for the next step row (AppliedInput.as_record())."""
        self.counts: dict[str, int] = {}
        self._loop: Any = None
        self._handlers: dict[type, Callable[[Any], None]] = {
            StepRecord: self._on_step,
            AppliedInput: self._on_applied_input,
            TakeoverRequested: self._on_takeover_requested,
            TakeoverWithdrawn: self._on_takeover_withdrawn,
            SegmentFinished: self._on_segment_finished,
            EpisodeEnded: self._on_episode_ended,
        }

    def attach(self, loop: Any) -> Recorder:
        """Connect to ``loop.sig_event`` (psygnal); returns self."""
        self._loop = loop
        loop.sig_event.connect(self.record)
        return self

    def detach(self) -> None:
        if self._loop is not None:
            self._loop.sig_event.disconnect(self.record)
            self._loop = None
        self.store.flush()

    def record_all(self, events: Iterable[Any]) -> None:
        """Record one control step's events; an AppliedInput among them applies to this batch only."""
        try:
            for ev in events:
                self.record(ev)
        finally:
            # A tick that executed no env step (the alert) must not lend its input to a later step.
            self._step_input = None

    def set_step_input(self, record: dict[str, Any] | None) -> None:
        """Latency, input age and speedup of the next step row (``AppliedInput.as_record()``)."""
        self._step_input = None if record is None else {
            k: record.get(k) for k in ("latency_ms", "input_age_ms", "speedup")}

    def record(self, event: Any) -> None:
        kind = type(event)
        self.counts[kind.__name__] = self.counts.get(kind.__name__, 0) + 1
        handler = self._handlers.get(kind)
        if handler is not None:
            handler(event)

    def _on_step(self, ev: StepRecord) -> None:
        row: dict[str, Any] = {
            "episode": ev.episode,
            "map_seed": ev.map_seed,
            "controller": ev.controller,
            "agent_action": ev.agent_action,
            "executed_action": ev.executed_action,
            "gate_tendency": ev.gate_tendency,
            "gate_q0": ev.gate_q0,
            "gate_q1": ev.gate_q1,
            "cost": ev.cost,
            "reward": ev.reward,
            "success": ev.success,
            "route_completion": ev.route_completion,
            "done": ev.done,
            "heading": ev.heading,
            "speed": ev.speed,
            "pos_x": ev.x,
            "pos_y": ev.y,
        }
        row["env_step"] = self._last_step = int(ev.env_step)
        if self._step_input is not None:
            row.update(self._step_input)
            self._step_input = None
        self.store.add_step(self.block_id, row)

    def _on_applied_input(self, ev: AppliedInput) -> None:
        self.set_step_input(ev.as_record())

    def _on_takeover_requested(self, ev: TakeoverRequested) -> None:
        self._open_takeover = self.store.add_takeover_request(self.block_id, int(ev.env_step), ev.tendency)

    def _on_takeover_withdrawn(self, ev: TakeoverWithdrawn) -> None:
        if self._open_takeover is not None:
            self.store.withdraw_takeover(self._open_takeover)
            self._open_takeover = None

    def _on_segment_finished(self, ev: SegmentFinished) -> None:
        if self._open_takeover is None:
            # A segment without a recorded request (e.g. a human-gated baseline): record both now.
            self._open_takeover = self.store.add_takeover_request(self.block_id, int(ev.start_step), None)
        self.store.finish_takeover(
            self._open_takeover,
            segment_index=int(ev.segment),
            start_step=int(ev.start_step),
            end_step=int(ev.end_step),
            evaluation=ev.evaluation,
            evaluation_rt_s=ev.evaluation_rt_s,
            preference=ev.preference,
            preference_rt_s=ev.preference_rt_s,
            evaluation_truth=ev.evaluation_truth,
            truth_reasons="+".join(ev.truth_reasons) if ev.evaluation_truth is not None else None,
        )
        self._open_takeover = None

    def _on_episode_ended(self, ev: EpisodeEnded) -> None:
        self.store.add_episode(self.block_id, {
            "episode": ev.episode,
            "map_seed": ev.map_seed,
            "return_": ev.episodic_return,
            "cost": ev.episodic_cost,
            "success": ev.success,
            "route_completion": ev.route_completion,
            "length": ev.length,
            "ended_in_takeover": ev.ended_in_takeover,
            "env_step": self._last_step,
        })


SIM_ID_BASE = 900_000
"""Simulated participants get IDs P9xxxxx, above any lab's real numbering, and a note saying so."""


def open_record(store: Any, condition: str, participant: str, seed: int, env_steps: int,
                protocol_path: Path | None, author: str = "simulate") -> dict[str, Any]:
    """A simulated participant, its session and its one block in ``store``; returns their ids.

    ``main.py simulate`` records a run this way around its events; ``main.py benchmark`` records a
    finished cell the same way, from its driver (no step events).
    """
    proto_name, proto_version, proto_sha, proto_text = "none", "", "", ""
    if protocol_path is not None and protocol_path.exists():
        from app.core.protocol import load_protocol

        proto = load_protocol(protocol_path)
        proto_name, proto_version, proto_sha, proto_text = proto.name, proto.model.study.version, proto.sha256, proto.text
    number = store.next_participant_number()
    pid = f"P{SIM_ID_BASE + number}"
    store.add_participant(pid, number, proto_name, [condition])
    store.add_note(f"simulated participant '{participant}', seed {seed} (main.py {author})",
                   participant_id=pid, author=author)
    sid = store.start_session(pid, proto_name, proto_version, proto_sha, proto_text, author, operator=author)
    bid = store.start_block(sid, 0, "condition", condition, env_steps)
    return {"participant_id": pid, "session_id": sid, "block_id": bid}


def close_record(store: Any, ids: dict[str, Any], m: dict[str, Any], checkpoint: Path) -> None:
    """The run's final evaluation and checkpoint on the block of ``open_record``; block and session completed."""
    te = m["test"]
    store.add_evaluation(ids["block_id"], {
        "episodes": te["episodes"], "return_mean": te["episodic_return"], "return_std": te["episodic_return_std"],
        "cost_mean": te["episodic_cost"], "cost_std": te["episodic_cost_std"], "success_rate": te["success_rate"],
        "route_completion_mean": te["route_completion"], "metrics": m["train"],
    })
    store.add_checkpoint(ids["block_id"], m["env_steps"], checkpoint, [ids["session_id"]])
    store.end_block(ids["block_id"], "completed", m["env_steps"])
    store.end_session(ids["session_id"])
