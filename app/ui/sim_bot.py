"""A simulated participant who uses the real screens: key presses, not core calls.

``--participant sim:<profile>`` runs a whole session with one of agsa/participants'
simulated participants. Its *answers* (consent, take-over, the two takeover questions,
questionnaires, the closing screen) are delivered as key events (QTest.keyClick) to the
widget on screen, exactly as a person's keyboard would deliver them, so the same
widgets, signals and recording paths run. Its *driving* comes through an InputDevice
(``SimDriverDevice``) in place of a wheel: continuous expert actions cannot be typed,
and a device is the boundary a wheel would cross too.
"""

from __future__ import annotations

import logging
from typing import Any

import numpy as np
import shiboken6
from PySide6.QtCore import QObject, Qt, QTimer
from PySide6.QtTest import QTest
from PySide6.QtWidgets import QWidget

from agsa.events import StepRecord
from agsa.participants.base import DriveContext, Segment
from agsa.participants.simulated import SimulatedParticipant, make_participant
from app.core.devices.base import Button, InputDevice, InputSample
from app.ui.widgets.questionnaire import QuestionnairePage

log = logging.getLogger("app.ui.sim")


class SimDriverDevice(InputDevice):
    """An input device whose samples are the simulated participant's actions."""

    kind = "simulated"

    def __init__(self, sim: SimulatedParticipant) -> None:
        super().__init__("simulated", sim.name)
        self.sim = sim
        self.loop: Any = None
        """The running InteractionLoop (set per block), to see the scene as the participant does."""

    def poll(self) -> InputSample:
        now = self._clock()
        loop = self.loop
        if not self.connected or loop is None or loop.obs is None:
            return self._neutral()
        obs = loop.obs
        a_pi = loop.agents.policy.act(obs, explore=False)  # what the car is about to do, as seen
        ctx = DriveContext(loop.env, obs, a_pi, loop.stats.env_steps)
        state = loop.state.name
        buttons: set[str] = set()
        if loop.condition.human_gated and state == "AGENT" and self.sim.wants_takeover(ctx):
            buttons.add(Button.TAKE_OVER.value)
        if state == "HUMAN" or buttons:
            steer, throttle = (float(x) for x in self.sim.act(ctx))
            if loop.condition.human_gated:
                buttons.add(Button.TAKE_OVER.value)  # keep holding while driving; release hands back
                if state == "HUMAN" and not self.sim.wants_takeover(ctx):
                    buttons.discard(Button.TAKE_OVER.value)
                    steer, throttle = 0.0, 0.0
            return self._publish(steer, throttle, buttons, now)
        return self._publish(0.0, 0.0, buttons, now)


class SimBot(QObject):
    """Answers whatever screen is shown, with the profile's judgement, through key presses."""

    def __init__(self, window: Any, profile: str, seed: int = 0, delay_ms: int = 150) -> None:
        super().__init__(window)
        self.window = window
        self.sim = make_participant(profile, seed)
        self.device = SimDriverDevice(self.sim)
        self.device.start()
        self.rng = np.random.default_rng([seed, 7])
        self.delay_ms = delay_ms
        """Simulated reading/reaction time before each answer."""
        self._segment = Segment()
        self._previous: Segment | None = None
        self._evaluation: int | None = None
        self.keys_sent = 0
        window.sig_flow_started.connect(self._on_flow)

    # -- wiring ---------------------------------------------------------------------------------
    def _on_flow(self, flow: Any) -> None:
        flow.sig_screen.connect(self._on_screen)
        flow.sig_controller.connect(self._on_controller)

    def _on_controller(self, c: Any) -> None:
        self.device.loop = c.loop
        self.sim.begin_episode()
        self._previous = None
        c.sig_phase.connect(self._on_phase)
        c.sig_events.connect(self._on_events)

    def _later(self, fn, ms: int | None = None) -> None:
        # The bot is the timer's context: when the window (and with it the bot) goes, so does the timer.
        QTimer.singleShot(self.delay_ms if ms is None else ms, self, fn)

    def press(self, widget: QWidget, key: Qt.Key, text: str = "") -> None:
        if not shiboken6.isValid(widget):  # the screen was replaced meanwhile
            return
        self.keys_sent += 1
        QTest.keyClick(widget, key)

    # -- screens --------------------------------------------------------------------------------
    def _on_screen(self, name: str, widget: Any) -> None:
        if name == "consent":
            self._later(lambda: self.press(widget, Qt.Key_A))
        elif name == "consent_choice":
            prompt = widget.focusProxy()
            self._later(lambda: (self.press(prompt, Qt.Key_Y), self.press(prompt, Qt.Key_Return)))
        elif name in ("instructions", "block_intro", "closing", "declined"):
            self._later(lambda: self._press_until_gone(widget, Qt.Key_Return))
        elif name == "questionnaire" and isinstance(widget, QuestionnairePage):
            self._later(lambda: self._fill(widget))

    def _press_until_gone(self, widget: QWidget, key: Qt.Key) -> None:
        """Press, and press again later while the same screen is still up (e.g. a rest countdown)."""
        if self.window._flow_widget is not widget or not shiboken6.isValid(widget) or not widget.isVisible():
            return
        self.press(widget, key)
        self._later(lambda: self._press_until_gone(widget, key), 500)

    def _fill(self, page: QuestionnairePage) -> None:
        for k, bar in enumerate(page.bars):
            values = bar.spec.values
            target = int(self.rng.integers(len(values)))
            if len(values) <= 10 and all(0 <= v <= 9 for v in values):
                self.press(page, getattr(Qt, f"Key_{values[target]}"))  # a digit answers and moves on
            else:
                self.press(page, Qt.Key_Right)  # first press selects the middle tick
                mid = len(values) // 2
                for _ in range(abs(target - mid)):
                    self.press(page, Qt.Key_Right if target > mid else Qt.Key_Left)
                if k < len(page.bars) - 1:
                    self.press(page, Qt.Key_Down)
        self.press(page, Qt.Key_Return)

    # -- driving --------------------------------------------------------------------------------
    def _on_events(self, events: list) -> None:
        for ev in events:
            if isinstance(ev, StepRecord) and ev.controller == "human":
                self._segment.append(np.zeros(1, np.float32), ev.executed_action, ev.reward, ev.cost)

    def _on_phase(self, phase: str, info: dict) -> None:
        screen = self.window.driving
        if phase == "alert":
            loop = self.device.loop
            if not info.get("ask_evaluation", False):
                a_pi = loop.agents.policy.act(loop.obs, explore=False)
                self._evaluation = int(self.sim.evaluate(DriveContext(loop.env, loop.obs, a_pi,
                                                                      loop.stats.env_steps)))
                self._segment = Segment()
                self._later(lambda: self.press(screen, Qt.Key_Space))
            else:
                self._later(lambda: self._answer_eval(screen))
        elif phase == "ask_evaluation":
            self._later(lambda: self._answer_eval(screen))
        elif phase == "ask_preference":
            prev = self._previous if self._previous is not None else self._segment
            p = self.sim.prefer(self._segment, prev)
            key = {1.0: Qt.Key_1, 0.5: Qt.Key_2, 0.0: Qt.Key_3}[float(p)]
            self._later(lambda: (self.press(screen, key), self.press(screen, Qt.Key_Return)))
        elif phase == "handback":
            if self._segment.actions:
                self._previous = self._segment
                self._segment = Segment()

    def _answer_eval(self, screen: QWidget) -> None:
        if self._evaluation is None:
            loop = self.device.loop
            a_pi = loop.agents.policy.act(loop.obs, explore=False)
            self._evaluation = int(self.sim.evaluate(DriveContext(loop.env, loop.obs, a_pi, loop.stats.env_steps)))
        self.press(screen, Qt.Key_Y if self._evaluation else Qt.Key_N)
        self.press(screen, Qt.Key_Return)
        self._evaluation = None
        if self.device.loop is not None and self.device.loop.state.name == "ALERT":
            self._later(lambda: self.press(screen, Qt.Key_Space))
