"""Writes the interaction loop's events to the study database.

The same recorder serves the desktop app and the headless ``simulate`` command:
``Recorder(store, block_id).attach(loop)`` connects it to ``loop.sig_event``
(docs/contracts.md), or a caller hands it each event list ``loop.step()`` returns
with ``record_all``. Use one of the two, not both, or events are written twice
(steps are idempotent by (block, env_step); takeovers are not).

Event types are matched by class name, so this module does not import agsa.loop
and works with any object carrying the contract's fields:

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
from collections.abc import Iterable
from typing import Any

from app.core.storage import StudyStore

log = logging.getLogger("app.core.recorder")


class Recorder:
    """Routes loop events of one block to the store."""

    def __init__(self, store: StudyStore, block_id: int, step_offset: int = 0) -> None:
        self.store = store
        self.block_id = block_id
        self.step_offset = int(step_offset)
        """Added to env_step (a resumed attempt whose fresh loop counts from 0 continues the checkpoint's count)."""
        self._open_takeover: int | None = None
        self._last_step: int | None = None
        self._step_input: dict[str, float | None] | None = None
        """Remote-operation effects for the next step row (AppliedInput.as_record())."""
        self.counts: dict[str, int] = {}
        self._loop: Any = None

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
        kind = type(event).__name__
        self.counts[kind] = self.counts.get(kind, 0) + 1
        handler = getattr(self, f"_on_{kind}", None)
        if handler is not None:
            handler(event)

    def _step(self, ev: Any, name: str = "env_step") -> int:
        return int(getattr(ev, name)) + self.step_offset

    def _on_StepRecord(self, ev: Any) -> None:  # noqa: N802 - event class name
        row = {k: getattr(ev, k, None) for k in (
            "episode", "map_seed", "controller", "agent_action", "executed_action", "gate_tendency", "gate_q0",
            "gate_q1", "cost", "reward", "success", "route_completion", "done", "heading", "speed")}
        row["pos_x"], row["pos_y"] = getattr(ev, "x", None), getattr(ev, "y", None)
        row["env_step"] = self._last_step = self._step(ev)
        if self._step_input is not None:
            row.update(self._step_input)
            self._step_input = None
        self.store.add_step(self.block_id, row)

    def _on_AppliedInput(self, ev: Any) -> None:  # noqa: N802
        self.set_step_input(ev.as_record())

    def _on_TakeoverRequested(self, ev: Any) -> None:  # noqa: N802
        self._open_takeover = self.store.add_takeover_request(self.block_id, self._step(ev),
                                                              getattr(ev, "tendency", None))

    def _on_TakeoverWithdrawn(self, ev: Any) -> None:  # noqa: N802
        if self._open_takeover is not None:
            self.store.withdraw_takeover(self._open_takeover)
            self._open_takeover = None

    def _on_SegmentFinished(self, ev: Any) -> None:  # noqa: N802
        start = self._first(ev, "start_env_step", "start_step", "start")
        end = self._first(ev, "end_env_step", "end_step", "end")
        if self._open_takeover is None:
            # A segment without a recorded request (e.g. a human-gated baseline): record both now.
            self._open_takeover = self.store.add_takeover_request(self.block_id, int(start or 0) + self.step_offset,
                                                                  None)
        self.store.finish_takeover(
            self._open_takeover,
            segment_index=int(self._first(ev, "segment_index", "index", "segment") or 0),
            start_step=int(start or 0) + self.step_offset,
            end_step=int(end or 0) + self.step_offset,
            evaluation=self._first(ev, "evaluation", "I", "i"),
            evaluation_rt_s=self._first(ev, "evaluation_rt_s", "eval_rt_s", "evaluation_rt"),
            preference=self._first(ev, "preference", "p"),
            preference_rt_s=self._first(ev, "preference_rt_s", "pref_rt_s", "preference_rt"),
        )
        self._open_takeover = None

    def _on_EpisodeEnded(self, ev: Any) -> None:  # noqa: N802
        f = self._first
        row = {
            "episode": ev.episode,
            "map_seed": getattr(ev, "map_seed", None),
            "return_": f(ev, "episodic_return", "return_", "ret", "episode_return"),
            "cost": f(ev, "episodic_cost", "cost"),
            "success": getattr(ev, "success", False),
            "route_completion": getattr(ev, "route_completion", None),
            "length": getattr(ev, "length", 0),
            "ended_in_takeover": getattr(ev, "ended_in_takeover", False),
            "env_step": self._last_step,
        }
        self.store.add_episode(self.block_id, row)

    @staticmethod
    def _first(ev: Any, *names: str) -> Any:
        for n in names:
            v = getattr(ev, n, None)
            if v is not None:
                return v
        return None
