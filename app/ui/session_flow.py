"""The participant's path through a session, one screen at a time.

consent -> instructions -> [practice] -> for each condition: block intro -> driving ->
questionnaires -> [after-session questionnaires] -> closing. Each step shows a screen and
waits for that screen's signal; everything recorded goes through ``SessionBackend``. A
declined consent ends the session at once (only the refusal is stored). Resuming skips
consent if it was given, and blocks and questionnaires already completed.
"""

from __future__ import annotations

import logging
from typing import Any

from PySide6.QtCore import QObject, Signal

from app.core.questionnaires import Instrument
from app.core.session import BlockPlan, SessionState
from app.ui.backend import SessionBackend, block_label
from app.ui.driving_controller import BlockSpec, DrivingController
from app.ui.participant import ScreenParticipant
from app.ui.settings import UiSettings
from app.ui.training_worker import TrainingThread, TrainingWorker
from app.ui.widgets.questionnaire import ItemSpec, QuestionnairePage
from app.ui.widgets.text_screen import Action, TextScreen

log = logging.getLogger("app.ui.flow")


class SessionFlow(QObject):
    """Runs one session through the window's screens."""

    sig_screen = Signal(str, object)
    """(name, widget): a new screen should be shown ('consent', 'driving', 'questionnaire', ...)."""
    sig_finished = Signal(str)
    """(status): 'completed' | 'declined' | 'interrupted'."""
    sig_training_error = Signal(str)
    """(message): background training failed; the operator must see it."""
    sig_evaluation = Signal(dict)
    """(summary): the held-out evaluation after a block (success rate, return, cost)."""
    sig_controller = Signal(object)
    """(DrivingController): a block started (the window wires the dashboard and pause)."""

    def __init__(self, backend: SessionBackend, window: Any, device: Any, keyboard: Any,
                 settings: UiSettings | None = None, train: bool = True,
                 overrides: dict[str, Any] | None = None) -> None:
        super().__init__()
        self.backend = backend
        self.window = window
        self.device = device
        self.keyboard = keyboard
        self.settings = settings or UiSettings()
        self.train = train
        self.overrides = overrides or {}
        """Launch options: 'block_steps', 'practice_steps', 'control_hz' (demos and tests)."""
        self.participant = ScreenParticipant()
        self.controller: DrivingController | None = None
        self.training: TrainingThread | None = None
        self.current_block: BlockPlan | None = None
        self.done = False
        self.input: Any = None
        """The session's ParticipantInput (device + latency + hot-plug monitor + device events)."""
        self._input_timer: Any = None

    # -- sequencing (the study core's state machine decides what comes next) ------------------
    def start(self) -> None:
        # As in the headless session: the budgets of the blocks not run yet; 0 practice steps drop the practice.
        self.backend.set_budgets(self.overrides.get("block_steps"), self.overrides.get("practice_steps"))
        self.next()

    def next(self) -> None:
        if self.done:
            return
        b = self.backend
        st = b.state
        if st == SessionState.CONSENT:
            self.show_consent()
        elif st == SessionState.INSTRUCTIONS:
            self.show_instructions()
        elif st == SessionState.READY:
            plan = b.next_block()
            assert plan is not None
            self.show_block_intro(plan)
        elif st in (SessionState.QUESTIONNAIRE, SessionState.CLOSING) and b.pending_instrument() is not None:
            inst = b.pending_instrument()
            assert inst is not None
            self.ask(inst, self.current_block if st == SessionState.QUESTIONNAIRE else None)
        elif st == SessionState.CLOSING:
            self.show_closing()
        else:
            self.finish(st.value)

    def finish(self, status: str) -> None:
        if self.done:
            return
        self.done = True
        self.stop_block()
        if status == "interrupted":
            self.backend.interrupt()
        self.sig_finished.emit(status)

    # -- screens --------------------------------------------------------------------------------
    def show_consent(self) -> None:
        text = self.backend.consent_text or "(The protocol's consent text is missing.)"
        screen = TextScreen("Consent", text, [
            Action("I do not agree", "decline", "D", button="no",
                   confirm="You chose not to take part; the session will end and nothing else is recorded."),
            Action("I agree", "agree", "A", primary=True),
        ], subtitle="Please read the text below. Ask the experimenter if anything is unclear.")
        screen.sig_chosen.connect(self._on_consent)
        self.sig_screen.emit("consent", screen)

    def _on_consent(self, value: str) -> None:
        agreed = value == "agree"
        if agreed:
            self._ask_consent_choices(list(self.backend.protocol.model.texts.consent_choices), {})
            return
        self.backend.record_consent(False)
        self.done = True
        screen = TextScreen("Thank you", "You chose not to take part. Nothing else has been recorded.\n\n"
                            "Please tell the experimenter.", [Action("Close", "close", "C", primary=True)])
        screen.sig_chosen.connect(lambda _v: self.sig_finished.emit("declined"))
        self.sig_screen.emit("declined", screen)

    def _ask_consent_choices(self, left: list[str], given: dict[str, bool]) -> None:
        """The protocol's extra consent choices, one yes/no screen each, before consent is recorded."""
        if not left:
            self.backend.record_consent(True, given)
            self.next()
            return
        from PySide6.QtWidgets import QVBoxLayout, QWidget

        from app.ui.widgets.choice import Choice, ChoicePrompt

        name = left[0]
        screen = QWidget()
        lay = QVBoxLayout(screen)
        lay.setContentsMargins(80, 80, 80, 80)
        prompt = ChoicePrompt(f"Do you agree to: {name}?",
                              [Choice("Yes", True, "Y", "yes"), Choice("No", False, "N", "no")],
                              hint="This choice is optional for taking part. Press Y or N (or the wheel's "
                                   "Yes / No button), then Enter (Confirm).")
        lay.addWidget(prompt)
        screen.setFocusProxy(prompt)
        prompt.sig_answered.connect(
            lambda v, _rt: self._ask_consent_choices(left[1:], {**given, name: bool(v)}))
        self.sig_screen.emit("consent_choice", screen)

    def show_instructions(self) -> None:
        text = self.backend.protocol.read_text("instructions") or "Drive safely and answer the questions."
        screen = TextScreen("Instructions", text, [Action("Continue", "next", "C", primary=True)])
        screen.sig_chosen.connect(lambda _v: (self.backend.instructions_done(), self.next()))
        self.sig_screen.emit("instructions", screen)

    def show_block_intro(self, plan: BlockPlan) -> None:
        gated = self._human_gated(plan)
        kb = self.window.key_of
        if plan.kind == "practice":
            body = ("This is a **practice** round to get used to the controls. It is not part of the study "
                    "data and the agent does not learn from it.\n\n")
        else:
            body = "A new round starts with a new driving agent.\n\n"
        if gated:
            body += (f"In this round **you decide** when to take over: hold **{kb('take_over')}** or just "
                     "steer. Let go to hand control back to the agent.\n\n")
        else:
            slowed = not self.backend.protocol.model.blocks.freeze_during_prompts
            scene = "slows down and the car rolls on" if slowed else "freezes"
            body += (f"The agent drives. When it asks for help, the scene {scene} with a red banner and a sound: "
                     f"press **{kb('take_over')}** and drive for a moment (the steps left are counted down on the "
                     f"road). Then answer two short questions "
                     f"with the keys shown on screen and confirm with **{kb('confirm')}**.\n\n")
        body += (f"Drive with **{kb('throttle')}** (accelerate), **{kb('brake')}** (brake), "
                 f"**{kb('steer_left')}** / **{kb('steer_right')}** (steer). Press **{kb('pause')}** to pause at "
                 "any time.")
        screen = TextScreen(block_label(self.backend.session, plan), body,
                            [Action("Start driving", "start", "S", primary=True)])
        screen.sig_chosen.connect(lambda _v: self.drive())
        self.sig_screen.emit("block_intro", screen)
        rest = self.backend.protocol.model.blocks.break_between_blocks_s
        if self.backend.session.blocks_done > 0 and rest > 0:  # the protocol's minimum rest between blocks
            screen.hold(int(round(rest)))

    def _human_gated(self, plan: BlockPlan) -> bool:
        return self.backend.human_gated(plan)

    def ask(self, inst: Instrument, plan: BlockPlan | None) -> None:
        import numpy as np

        items = inst.presented_order(np.random.default_rng([self.backend.seed, plan.index if plan else 99]))
        title = inst.title + (f" — {block_label(self.backend.session, plan)}" if plan else "")
        page = QuestionnairePage(title, [ItemSpec.from_any(i) for i in items], inst.instructions)
        page.sig_submitted.connect(lambda answers, meta: self._on_answers(inst, plan, answers, meta))
        self.sig_screen.emit("questionnaire", page)
        page.start()

    def _on_answers(self, inst: Instrument, plan: BlockPlan | None, answers: dict, meta: dict) -> None:
        self.backend.submit_questionnaire(inst, answers, meta)
        self.next()

    def show_closing(self) -> None:
        text = self.backend.protocol.read_text("debriefing") or ""
        body = "Thank you for taking part. The session is complete.\n\n" + text
        self.backend.finish()
        self.done = True
        self.stop_block()  # releases the devices too
        screen = TextScreen("Thank you!", body, [Action("Finish", "finish", "F", primary=True)])
        screen.sig_chosen.connect(lambda _v: self.sig_finished.emit("completed"))
        self.sig_screen.emit("closing", screen)

    # -- driving --------------------------------------------------------------------------------
    def _ensure_input(self) -> Any:
        """Drive through the devices core: protocol latency, force feedback, hot-plug, device events."""
        if self.input is not None:
            return self.input
        import numpy as np
        from PySide6.QtCore import QTimer

        from app.core.devices.session_input import ParticipantInput
        from app.core.devices.store_sink import StoreDeviceSink

        b = self.backend
        try:
            cfg = b.protocol.devices_config()
        except Exception as exc:  # a protocol without a usable [devices] table: poll the device directly
            log.warning("device settings unavailable (%s); driving without latency injection", exc)
            return None
        self.input = ParticipantInput(cfg, StoreDeviceSink(b.store, b.session_id),
                                      np.random.default_rng([b.seed, 11]), device=self.device, seed=b.seed)
        self.input.start()
        mon = self.input.monitor
        if mon is not None:
            mon.sig_device_lost.connect(lambda *_a: self.controller and self.controller.pause("device lost"))
            mon.sig_resume.connect(lambda *_a: self.controller and self.controller.resume("device"))
        self._input_timer = QTimer(self)
        self._input_timer.setInterval(50)
        self._input_timer.timeout.connect(self.input.tick)
        self._input_timer.start()
        return self.input

    def drive(self) -> None:
        inp = self._ensure_input()
        rt = self.backend.start_block(self.participant)
        plan = rt.plan
        self.current_block = plan
        proto = self.backend.protocol
        env_s, blk = proto.model.environment, proto.model.blocks
        spec = BlockSpec(
            label=block_label(self.backend.session, plan), env_steps=plan.env_steps,
            control_hz=float(self.overrides.get("control_hz") or env_s.control_hz * env_s.speedup),
            human_gated=rt.human_gated, freeze_during_prompts=blk.freeze_during_prompts,
            alert_slow_rate=blk.alert_slow_rate, prompt_timeout_s=blk.prompt_timeout_s,
            evaluation_at_alert=blk.evaluation_timing == "at-alert", practice=plan.kind == "practice",
        )
        worker = None
        if rt.train and self.train:
            # The block runner (rt.runner) schedules the updates; the worker thread runs them.
            worker = TrainingWorker(rt.trainer)
            rt.runner.updates = worker
            self.training = TrainingThread(worker)
            worker.sig_weights.connect(rt.loop.load_weights)
            worker.sig_progress.connect(self._on_train_stats)
            worker.sig_error.connect(self._on_train_error)
        c = DrivingController(rt.loop, self.backend.ensure_env(), self.device, self.participant, spec,
                              self.settings, training=worker, runner=rt.runner,
                              button_sources=[self.keyboard], input_source=inp)
        self.controller = c
        # Recorded before the runner applies the schedule to the same events (a checkpoint follows its steps).
        c.sig_events.connect(self.backend.record_events)
        c.sig_pause.connect(self._on_pause)
        c.sig_block_finished.connect(self._on_block_finished)
        c.sig_error.connect(self._on_train_error)
        c.sig_prompt_timeout.connect(self._on_prompt_timeout)
        self.sig_controller.emit(c)
        self.sig_screen.emit("driving", c)
        if self.training is not None:
            self.training.start()
        c.start()

    def _on_pause(self, paused: bool, by: str, _t: float) -> None:
        if paused:
            self.backend.pause(by)
            if self.training is not None:
                self.training.worker.pause()
        else:
            self.backend.resume_pause()
            if self.training is not None:
                self.training.worker.resume()

    def _on_train_stats(self, stats: Any) -> None:
        """A chunk's TrainStats (queued from the worker): the runner's next log row carries the latest."""
        c = self.controller
        if c is not None and c.runner is not None:
            c.runner.note_stats(stats)

    def _on_train_error(self, message: str) -> None:
        log.error("training error shown to the operator: %s", message.splitlines()[0] if message else "")
        self.backend.add_note(f"training error: {message.splitlines()[0] if message else ''}")
        self.sig_training_error.emit(message)

    def _on_prompt_timeout(self, phase: str, seconds: float) -> None:
        """The protocol's prompt_timeout_s passed: a note for the record (the window shows a banner)."""
        c = self.controller
        step = c.block_steps_done() if c is not None else None
        b = self.backend
        b.store.add_note(f"prompt '{phase}' unanswered after {seconds:g} s (env step {step}); "
                         "the prompt stays until the participant answers",
                         session_id=b.session_id, participant_id=b.participant_id, author="app",
                         kind="prompt_timeout")

    def _on_block_finished(self) -> None:
        c = self.controller
        steps = c.block_steps_done() if c else 0
        blk = self.backend.block
        self.stop_block()
        if blk is not None and blk.train and self.backend.test_episodes > 0:
            self._evaluate(blk, steps)
        else:
            self.backend.end_block(steps)
            self.next()

    def _evaluate(self, blk: Any, steps: int) -> None:
        """The learning agent alone on the held-out maps, one episode per event-loop turn.

        MetaDrive can only be rebuilt on the main thread, so this runs here, between events,
        while the participant sees a rest screen; the screen says how far it is.
        """
        from PySide6.QtCore import QTimer

        from agsa.evaluation import run_episode

        env = self.backend.ensure_env()
        # Snapshot now; the file is written while the agent is tested and registered before the
        # evaluation that references it (end_block waits for it if the evaluation fails).
        ckpt = blk.begin_final_checkpoint()
        seeds = self.backend.evaluation_seeds()
        screen = TextScreen("Short break", "Please rest for a moment while the agent is tested on new roads.\n\n"
                            "The next screen appears by itself.", [], subtitle="")
        self.sig_screen.emit("evaluation", screen)
        policy = blk.loop.agents.policy
        stats: list[Any] = []

        def one() -> None:
            if self.done:
                return
            try:
                if not stats:
                    env.use_split("test")
                stats.append(run_episode(env, lambda o, _t: policy.act(o, explore=False), seeds[len(stats)]))
                screen.subtitle.setText(f"Testing the agent: {len(stats)} of {len(seeds)}")
                screen.subtitle.setVisible(True)
                if len(stats) < len(seeds):
                    QTimer.singleShot(0, one)
                    return
                summary = self.backend.record_evaluation(stats, blk.checkpoint_id(ckpt))
                self.sig_evaluation.emit(summary)
            except Exception as exc:  # a failed evaluation must not lose the block
                log.exception("held-out evaluation failed")
                self.sig_training_error.emit(f"evaluation failed: {type(exc).__name__}: {exc}")
            env.use_split("train")
            self.backend.end_block(steps)
            self.next()

        QTimer.singleShot(50, one)

    def stop_block(self) -> None:
        """Stop the timer and join the training thread (quitting, errors, block end)."""
        if self.controller is not None:
            self.controller.stop()
        if self.training is not None:
            self.training.stop()
            self.training = None
        self.controller = None
        if self.done and self.input is not None:
            if self._input_timer is not None:
                self._input_timer.stop()
            self.input.stop()
            self.input = None
