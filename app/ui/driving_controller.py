"""Drives one block of the interaction loop from a QTimer and routes input to it.

The controller adds no algorithm of its own: each tick it polls the input device, hands the
sample to the on-screen participant, calls ``loop.step()``, hands the events to the block
runner (agsa/block.py: the block's schedule of updates, weight publishing, logging and
checkpoints, the same as headless) and shows the result. The
4-step takeover is the loop's state machine (ALERT -> HUMAN -> ASK_EVALUATION ->
ASK_PREFERENCE -> AGENT); the controller only freezes the clock while the loop waits for
the participant, shows the matching screen and forwards the answers. Key events go to the
keyboard device at once (Qt event), the next tick polls them, so input is applied on the
next control step. Rendering happens after the step on the same thread (MetaDrive is not
thread-safe) and costs ~17 ms of the 100 ms budget at 10 Hz.

The simulation clock is the number of control steps taken (``sim_steps``); it advances only
on ticks, so stopping the timer (pause, prompts with ``freeze``) stops it.

With ``freeze_during_prompts`` off the alert does not stop the timer: it runs at
``alert_slow_rate`` of the control rate and each tick calls ``loop.alert_step()`` (the car
coasts; the loop records those steps as controller 'alert' and trains nothing on them) until
the participant takes over. The feedback prompts after driving always freeze the clock.
With ``prompt_timeout_s`` set, a prompt left unanswered that long (unpaused) emits
``sig_prompt_timeout`` once; the prompt stays up, nothing is answered for the participant.
"""

from __future__ import annotations

import logging
import time
from collections import deque
from dataclasses import dataclass
from typing import Any

from PySide6.QtCore import QObject, Qt, QTimer, Signal

from agsa.block import BlockRunner
from agsa.loop import LoopState
from app.core.devices.base import Button, InputDevice
from app.ui.participant import ScreenParticipant
from app.ui.settings import UiSettings

log = logging.getLogger("app.ui.driving")


@dataclass(frozen=True)
class BlockSpec:
    """What the controller needs to know about the block it drives."""

    label: str
    """Shown on screen, e.g. 'Practice' or 'Block 1 of 2'."""
    env_steps: int
    """Control steps in this block; the block ends at the first agent step past it."""
    control_hz: float
    """Wall-clock control rate (protocol control_hz x speedup)."""
    human_gated: bool = False
    """True: the participant takes over at will; no alerts, no gate meter."""
    freeze_during_prompts: bool = True
    """False: the scene keeps moving during the alert, slowed to ``alert_slow_rate`` (protocol)."""
    alert_slow_rate: float = 0.25
    """Fraction of ``control_hz`` at which the scene moves during a slowed alert (protocol)."""
    prompt_timeout_s: float | None = None
    """Report a prompt unanswered for this long to the operator (protocol); None: never."""
    evaluation_at_alert: bool = False
    """Ask 'was taking over needed?' at the alert instead of after driving (protocol)."""
    practice: bool = False


class DrivingController(QObject):
    """Runs a block: timer, device polling, loop stepping, takeover prompts, pause."""

    sig_phase = Signal(str, dict)
    """(phase, info): 'agent' | 'alert' | 'human' | 'ask_evaluation' | 'ask_preference' |
    'handback' | 'paused' | 'resuming' | 'finished'; info carries e.g. steps_left, countdown."""
    sig_events = Signal(list)
    """(events): the loop's events of one control step (StepRecord, TakeoverRequested, ...), led by
    the step's AppliedInput when the input comes through a ParticipantInput."""
    sig_frame = Signal(object)
    """(frame): the HxWx3 uint8 top-down frame rendered after a step."""
    sig_pause = Signal(bool, str, float)
    """(paused, by, t_mono): a pause began (True) or ended (False); by = 'participant'|'operator'."""
    sig_alert = Signal()
    """The gate requested a takeover (the screen plays the sound)."""
    sig_takeover_acknowledged = Signal(float)
    """(reaction_s): seconds from the alert to the take-over press."""
    sig_block_finished = Signal()
    sig_error = Signal(str)
    """(message): an exception in a control step; the block is paused, the operator told."""
    sig_prompt_timeout = Signal(str, float)
    """(phase, seconds): the prompt 'alert' | 'ask_evaluation' | 'ask_preference' has waited
    ``prompt_timeout_s`` without an answer (emitted once per prompt; it stays on screen)."""

    PROMPT_PHASES = ("alert", "ask_evaluation", "ask_preference")

    def __init__(self, loop: Any, env: Any, device: InputDevice, participant: ScreenParticipant,
                 block: BlockSpec, settings: UiSettings | None = None, training: Any = None,
                 runner: BlockRunner | None = None, button_sources: list[Any] | None = None,
                 input_source: Any = None, parent: QObject | None = None) -> None:
        super().__init__(parent)
        self.loop = loop
        self.env = env
        self.device = device
        self.participant = participant
        self.block = block
        self.settings = settings or UiSettings()
        self.training = training
        """The TrainingWorker running the block's updates, or None (the dashboard shows its progress)."""
        self.runner = runner
        """The block's schedule (agsa/block.py): gets the events of every loop call; None: nothing scheduled."""
        self.input_source = input_source
        """A ParticipantInput (latency injection, force feedback) or None: poll the device directly."""
        self.sim_steps = 0
        self.paused = False
        self.finished = False
        self.phase = "idle"
        self._countdown = 0
        self._after_countdown = ""
        self._alert_t0 = 0.0
        self._eval_at_alert: tuple[int, float] | None = None
        self.tick_times: deque[float] = deque(maxlen=20_000)
        """time.perf_counter() at the start of each control step (jitter benchmark)."""
        self.render_ms: deque[float] = deque(maxlen=20_000)
        self.timer = QTimer(self)
        self.timer.setTimerType(Qt.PreciseTimer)
        self.timer.setInterval(max(1, round(1000.0 / block.control_hz)))
        self.timer.timeout.connect(self.tick)
        self.count_timer = QTimer(self)
        self.count_timer.setInterval(self.settings.countdown_tick_ms)
        self.count_timer.timeout.connect(self._count)
        self.prompt_timer = QTimer(self)
        self.prompt_timer.setSingleShot(True)
        self.prompt_timer.timeout.connect(self._prompt_timed_out)
        self._prompt_shown: str | None = None
        self.button_sources = [device, *(b for b in (button_sources or []) if b is not device)]
        """Devices whose button presses steer the flow (the driving device and the keyboard)."""
        for src in self.button_sources:
            src.sig_button.connect(self.on_button)
        self._segment_steps = 0

    # -- lifecycle --------------------------------------------------------------------------
    def start(self) -> None:
        started = getattr(self.loop, "ensure_started", None)
        if started is not None:  # reset the road so the first frame shows it before any step
            self._emit(list(started()))
        stats = getattr(self.loop, "stats", None)
        self._env0 = stats.env_steps if stats is not None else 0
        self._enter("agent")
        self.render()
        self.timer.start()

    def stop(self) -> None:
        self.timer.stop()
        self.count_timer.stop()
        self.prompt_timer.stop()
        for src in self.button_sources:
            try:
                src.sig_button.disconnect(self.on_button)
            except (TypeError, ValueError, RuntimeError):
                pass

    def _enter(self, phase: str, **info: Any) -> None:
        self.phase = phase
        self._watch_prompt(phase)
        self.sig_phase.emit(phase, info)

    # -- slowed alert and prompt timeout ------------------------------------------------------
    @property
    def slow_alert(self) -> bool:
        """True when the scene keeps moving (slowed) during the alert instead of freezing."""
        return not self.block.freeze_during_prompts and not self.block.human_gated

    def _set_rate(self, fraction: float) -> None:
        self.timer.setInterval(max(1, round(1000.0 / (self.block.control_hz * fraction))))

    def _watch_prompt(self, phase: str) -> None:
        """(Re)start the timeout clock when a prompt appears; stop it when none is shown."""
        if self.block.prompt_timeout_s is None:
            return
        if phase not in self.PROMPT_PHASES:
            self.prompt_timer.stop()
            if phase != "paused":  # a pause keeps the prompt; it is timed afresh when shown again
                self._prompt_shown = None
            return
        if phase != self._prompt_shown or not self.prompt_timer.isActive():
            self._prompt_shown = phase
            self.prompt_timer.start(max(1, round(self.block.prompt_timeout_s * 1000.0)))

    def _prompt_timed_out(self) -> None:
        if self.paused or self.phase not in self.PROMPT_PHASES or self.block.prompt_timeout_s is None:
            return
        log.warning("prompt '%s' unanswered after %.0f s", self.phase, self.block.prompt_timeout_s)
        self.sig_prompt_timeout.emit(self.phase, float(self.block.prompt_timeout_s))

    def _alert_tick(self) -> None:
        """A slowed alert's tick: one coasting step (no participant input is applied)."""
        self.tick_times.append(time.perf_counter())
        try:
            events = self.loop.alert_step()
        except Exception as exc:
            log.exception("alert step failed")
            self.pause("error")
            self.sig_error.emit(f"{type(exc).__name__}: {exc}")
            return
        stats = getattr(self.loop, "stats", None)
        self.sim_steps = stats.env_steps - self._env0 if stats is not None else self.sim_steps + 1
        self._emit(list(events))
        self.render()
        if self.loop.state is not LoopState.ALERT:  # the episode ended while coasting: takeover withdrawn
            self._set_rate(1.0)
            self._enter("agent")

    # -- one control step -------------------------------------------------------------------
    def tick(self) -> None:
        if self.paused or self.finished:
            return
        state = self.loop.state
        if state is LoopState.ALERT and self.slow_alert:
            self._alert_tick()
            return
        if state not in (LoopState.AGENT, LoopState.HUMAN):
            self.timer.stop()  # the loop waits for the participant: the clock is frozen
            return
        if self._block_over():
            self.finish()
            return
        self.tick_times.append(time.perf_counter())
        applied = None
        if self.input_source is not None:
            speed = self.env.vehicle_state().get("speed_kmh") if hasattr(self.env, "vehicle_state") else None
            applied = self.input_source.step(speed)
            self.participant.set_sample(applied.sample)
        else:
            self.participant.set_sample(self.device.poll())
        try:
            events = self.loop.step()
        except Exception as exc:  # a crash in a step must reach the operator, not vanish
            log.exception("control step failed")
            self.pause("error")
            self.sig_error.emit(f"{type(exc).__name__}: {exc}")
            return
        # The clock is environment steps: a step() that only raised the alert moved no car.
        stats = getattr(self.loop, "stats", None)
        self.sim_steps = stats.env_steps - self._env0 if stats is not None else self.sim_steps + 1
        if state is LoopState.HUMAN:
            self._segment_steps += 1
        # The AppliedInput goes first: the recorder writes its latency, input age and speedup
        # into this tick's step row (every step, agent or human: the input was polled either way).
        self._emit([applied, *events] if applied is not None else list(events))
        self.render()
        self._after_step()

    def _emit(self, events: list[Any]) -> None:
        """Show and record one loop call's events, then let the block runner apply its schedule."""
        self.sig_events.emit(events)
        if self.runner is not None:
            self.runner.after(events)

    def _block_over(self) -> bool:
        """The block's budget is reached and the loop is back with the agent (the runner says so)."""
        if self.runner is not None:
            return self.runner.finished
        return self.loop.state is LoopState.AGENT and self.block_steps_done() >= self.block.env_steps

    def block_steps_done(self) -> int:
        """Environment steps of this block so far (from a resumed checkpoint's count on)."""
        stats = getattr(self.loop, "stats", None)
        return int(stats.env_steps) if stats is not None else self.sim_steps

    def render(self) -> None:
        t = time.perf_counter()
        frame = self.env.topdown_frame(self.settings.frame_size)
        self.render_ms.append((time.perf_counter() - t) * 1000.0)
        self.sig_frame.emit(frame)

    def _after_step(self) -> None:
        state = self.loop.state
        if state is LoopState.ALERT:
            if self.slow_alert:
                self._set_rate(self.block.alert_slow_rate)  # the scene moves on, slowed
            else:
                self.timer.stop()
            self._alert_t0 = time.monotonic()
            self._eval_at_alert = None
            self._segment_steps = 0
            self.sig_alert.emit()
            self._enter("alert", ask_evaluation=self.block.evaluation_at_alert)
        elif state is LoopState.HUMAN:
            self._enter("human", steps_left=self._steps_left())
        elif state is LoopState.ASK_EVALUATION:
            self.timer.stop()
            if self._eval_at_alert is not None:
                self.answer_evaluation(*self._eval_at_alert)
            else:
                self._enter("ask_evaluation")
        elif state is LoopState.ASK_PREFERENCE:
            self.timer.stop()
            self._enter("ask_preference")
        elif self.phase != "agent":
            self._enter("agent")

    def _steps_left(self) -> int | None:
        """Agent-gated: control steps the participant still drives in this takeover."""
        if self.block.human_gated:
            return None
        return max(0, int(getattr(self.loop, "T", 0)) - self._segment_steps)

    # -- the takeover --------------------------------------------------------------------------
    def acknowledge_takeover(self) -> bool:
        """The participant pressed take-over at the alert (agent-gated)."""
        if self.loop.state is not LoopState.ALERT or self.paused:
            return False
        if self.block.evaluation_at_alert and self._eval_at_alert is None:
            return False  # the evaluation is asked first, at the alert
        reaction = time.monotonic() - self._alert_t0
        self._emit(list(self.loop.acknowledge_takeover() or []))
        self.sig_takeover_acknowledged.emit(reaction)
        self._enter("human", steps_left=self._steps_left())
        self._set_rate(1.0)
        self.timer.start()
        return True

    def answer_evaluation(self, value: int, rt_s: float) -> None:
        if self.loop.state is LoopState.ALERT:  # evaluation asked at the alert: keep it for later
            self._eval_at_alert = (int(value), float(rt_s))
            self._enter("alert", ask_evaluation=False)
            return
        # The answer may finish the segment: its SegmentFinished event is recorded like a step's.
        self._emit(list(self.loop.answer_evaluation(int(value), float(rt_s)) or []))
        self._eval_at_alert = None
        self._after_answer()

    def answer_preference(self, value: float, rt_s: float) -> None:
        self._emit(list(self.loop.answer_preference(float(value), float(rt_s)) or []))
        self._after_answer()

    def _after_answer(self) -> None:
        state = self.loop.state
        if state is LoopState.ASK_PREFERENCE:
            self._enter("ask_preference")
        elif state in (LoopState.AGENT, LoopState.HUMAN):
            self._start_countdown(self.settings.handback_countdown_s, "handback")

    # -- pause ----------------------------------------------------------------------------------
    def pause(self, by: str = "participant") -> None:
        if self.paused or self.finished:
            return
        self.paused = True
        self.timer.stop()
        self.count_timer.stop()
        self._resume_phase = self.phase
        self.sig_pause.emit(True, by, time.monotonic())
        self._enter("paused", by=by)

    def resume(self, by: str = "participant") -> None:
        if not self.paused or self.phase == "resuming":
            return
        self.sig_pause.emit(False, by, time.monotonic())
        self._start_countdown(self.settings.resume_countdown_s, "resuming")

    def _start_countdown(self, seconds: int, phase: str) -> None:
        self._countdown = seconds
        self._after_countdown = phase
        self._enter(phase, countdown=seconds)
        if seconds <= 0:
            self._countdown_done()
        else:
            self.count_timer.start()

    def _count(self) -> None:
        self._countdown -= 1
        if self._countdown <= 0:
            self.count_timer.stop()
            self._countdown_done()
        else:
            self._enter(self._after_countdown, countdown=self._countdown)

    def _countdown_done(self) -> None:
        if self._after_countdown == "resuming":
            self.paused = False
            back = getattr(self, "_resume_phase", "agent")
            if back in ("alert", "ask_evaluation", "ask_preference"):
                self._enter(back)  # the question is shown again; the clock stays frozen
                if back == "alert" and self.slow_alert and self.loop.state is LoopState.ALERT:
                    self.timer.start()  # ... unless the alert slows the scene instead
                return
        self._enter("human" if self.loop.state is LoopState.HUMAN else "agent")
        self.timer.start()

    # -- input ----------------------------------------------------------------------------------
    def on_button(self, name: str, t_mono: float = 0.0) -> None:
        """A device button press (keyboard via the device, wheel, CAN)."""
        if name == Button.PAUSE:
            self.resume() if self.paused else self.pause("participant")
            return
        if self.paused:
            if name == Button.CONFIRM and self.phase == "paused":
                self.resume()
            return
        if name == Button.TAKE_OVER and self.phase == "alert":
            self.acknowledge_takeover()

    def finish(self) -> None:
        if self.finished:
            return
        self.finished = True
        self.stop()
        self._enter("finished")
        self.sig_block_finished.emit()
