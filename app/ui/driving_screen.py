"""The driving screen: the simulation view, what to do now, and the takeover prompts.

Layout: the square top-down view on the left; on the right a panel that always says what
the participant should do now, the current question (if any) and the keys. Key events go
to the keyboard device immediately; the device's button presses (from any device) pick
prompt answers and take over, so wheel buttons work exactly like keys.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from PySide6.QtCore import Qt
from PySide6.QtGui import QFocusEvent, QKeyEvent
from PySide6.QtWidgets import QHBoxLayout, QLabel, QStackedWidget, QVBoxLayout, QWidget

from agsa.events import StepRecord, TakeoverRequested
from app.ui.driving_controller import BlockSpec, DrivingController
from app.ui.keys import key_label, qt_key_name
from app.ui.widgets.choice import ChoicePrompt, evaluation_prompt, preference_prompt
from app.ui.widgets.sim_view import SimView


def nav_command(env: Any) -> str:
    """'forward' | 'left' | 'right' from the route's next two lane headings (MetaDrive's rule)."""
    try:
        h0, h1 = env.vehicle.navigation.navi_arrow_dir
    except (AttributeError, TypeError, ValueError):
        return "forward"
    d = (h0 - h1 + np.pi) % (2 * np.pi) - np.pi
    if abs(d) < np.radians(10):
        return "forward"
    cross = np.cos(h1) * np.sin(h0) - np.sin(h1) * np.cos(h0)
    return "left" if cross < 0 else "right"


class DrivingScreen(QWidget):
    """View + instructions + prompts for one block; owns no simulation state."""

    def __init__(self, keyboard: Any, parent=None):
        super().__init__(parent)
        self.keyboard = keyboard
        self.controller: DrivingController | None = None
        self.setFocusPolicy(Qt.StrongFocus)
        lay = QHBoxLayout(self)
        lay.setContentsMargins(12, 12, 12, 12)
        self.view = SimView()
        lay.addWidget(self.view, 3)
        side = QWidget()
        side.setMinimumWidth(420)
        sl = QVBoxLayout(side)
        self.block_title = QLabel("")
        self.block_title.setObjectName("subtitle")
        sl.addWidget(self.block_title)
        self.headline = QLabel("")
        self.headline.setObjectName("prompt")
        self.headline.setWordWrap(True)
        sl.addWidget(self.headline)
        self.detail = QLabel("")
        self.detail.setWordWrap(True)
        sl.addWidget(self.detail)
        self.prompts = QStackedWidget()
        self.prompts.addWidget(QWidget())
        self.eval_prompt = evaluation_prompt(self._key_of, vertical=True)
        self.pref_prompt = preference_prompt(self._key_of, vertical=True)
        self.eval_prompt.sig_answered.connect(self._on_eval)
        self.pref_prompt.sig_answered.connect(self._on_pref)
        self.prompts.addWidget(self.eval_prompt)
        self.prompts.addWidget(self.pref_prompt)
        sl.addWidget(self.prompts, 1)
        self.keys_help = QLabel("")
        self.keys_help.setObjectName("hint")
        self.keys_help.setWordWrap(True)
        sl.addWidget(self.keys_help)
        lay.addWidget(side, 2)
        self._block: BlockSpec | None = None

    def _key_of(self, control: str) -> str:
        keys = getattr(getattr(self.keyboard, "cfg", None), "keys", {}).get(control, ())
        labels = list(dict.fromkeys(key_label(k) for k in keys))  # 'return' and 'enter' both print Enter
        return " / ".join(labels[:2]) or control

    # -- wiring -----------------------------------------------------------------------------
    def attach(self, controller: DrivingController) -> None:
        if self.controller is not None:
            self.detach()
        self.controller = controller
        self._block = controller.block
        controller.sig_phase.connect(self.on_phase)
        controller.sig_frame.connect(self.on_frame)
        controller.sig_events.connect(self.on_events)
        controller.device.sig_button.connect(self.on_button)
        if controller.device is not self.keyboard:
            self.keyboard.sig_button.connect(self.on_button)
        self.block_title.setText(controller.block.label)
        k = self._key_of
        drive = f"{k('throttle')} accelerate · {k('brake')} brake · {k('steer_left')} / {k('steer_right')} steer"
        if controller.block.human_gated:
            take = f"Hold {k('take_over')} (or just steer) to take over; let go to hand back."
        else:
            take = f"When the agent asks, press {k('take_over')} to take over."
        self.keys_help.setText(f"{drive}\n{take}\n{k('pause')} pause")
        self.view.set_state(
            block_label=controller.block.label,
            tendency=None if controller.block.human_gated else 0.0,
            footer=f"{k('pause')}: pause",
        )

    def detach(self) -> None:
        c = self.controller
        if c is None:
            return
        for sig, slot in ((c.sig_phase, self.on_phase), (c.sig_frame, self.on_frame), (c.sig_events, self.on_events)):
            try:
                sig.disconnect(slot)
            except (RuntimeError, TypeError):
                pass
        for dev in {id(c.device): c.device, id(self.keyboard): self.keyboard}.values():
            try:
                dev.sig_button.disconnect(self.on_button)
            except (TypeError, ValueError, RuntimeError):
                pass
        self.controller = None

    # -- controller -> screen ---------------------------------------------------------------
    def on_frame(self, frame: np.ndarray) -> None:
        c = self.controller
        state = c.env.vehicle_state() if c is not None else {}
        self.view.show_frame(frame, None)
        self.view.set_state(speed_kmh=float(state.get("speed_kmh", 0.0)), nav=nav_command(c.env) if c else "forward")

    def on_events(self, events: list) -> None:
        gated = self._block is not None and not self._block.human_gated
        for ev in events:
            if isinstance(ev, StepRecord):
                if gated:
                    self.view.set_state(tendency=float(ev.gate_tendency))
                self.view.set_state(controller=ev.controller)
            elif isinstance(ev, TakeoverRequested) and gated:
                self.view.set_state(tendency=float(ev.tendency))

    def on_phase(self, phase: str, info: dict) -> None:
        k = self._key_of
        v = self.view
        show = 0
        if phase == "agent":
            self._say("The agent is driving.",
                      "Watch the road." + ("" if self._block and self._block.human_gated
                                            else " The agent will ask when it wants you to take over."))
            v.set_state(banner="", countdown="", veil="", controller="agent")
        elif phase == "alert":
            if info.get("ask_evaluation"):
                self._say("The agent asks you to take over.", "First: is taking over needed here?")
                show = 1
                self.eval_prompt.start()
            else:
                slowed = bool(self._block and not self._block.freeze_during_prompts)
                self._say(f"Take over now: press {k('take_over')}.",
                          "The car rolls on slowly until you take control." if slowed
                          else "The scene is frozen until you take control.")
            v.set_state(banner=f"TAKE OVER — press {k('take_over')}", countdown="", veil="")
        elif phase == "human":
            left = info.get("steps_left")
            self._say("You are driving.", "Drive safely; control returns to the agent after a few steps."
                      if not (self._block and self._block.human_gated) else "Let go to hand back to the agent.")
            v.set_state(banner="", veil="", controller="human",
                        countdown="" if left is None else f"You drive · {left} step{'s' if left != 1 else ''} left")
        elif phase == "ask_evaluation":
            self._say("Your takeover is over.", "Answer the question below.")
            v.set_state(banner="", countdown="", veil="Answer the question →", controller="human")
            show = 1
            self.eval_prompt.start()
        elif phase == "ask_preference":
            self._say("One more question.", "Compare this takeover with your previous one.")
            v.set_state(banner="", countdown="", veil="Answer the question →")
            show = 2
            self.pref_prompt.start()
        elif phase == "handback":
            self._say("Thank you.", "The agent drives again in a moment.")
            v.set_state(veil="", banner="", countdown=f"Agent drives in {info.get('countdown', '')}")
        elif phase == "paused":
            self._say("Paused.", f"Press {k('pause')} or {k('confirm')} to continue.")
            v.set_state(veil=f"PAUSED\nPress {k('pause')} or {k('confirm')} to continue", banner="", countdown="")
        elif phase == "resuming":
            self._say("Get ready…", "Driving continues when the countdown ends.")
            v.set_state(veil="", countdown=f"{info.get('countdown', '')}")
        elif phase == "finished":
            self._say("Block finished.", "Well done. Please wait for the next screen.")
            v.set_state(banner="", countdown="", veil="Block finished")
        self.prompts.setCurrentIndex(show)

    def _say(self, headline: str, detail: str) -> None:
        self.headline.setText(headline)
        self.detail.setText(detail)

    # -- answers ------------------------------------------------------------------------------
    def _on_eval(self, value: object, rt_s: float) -> None:
        if self.controller is not None:
            self.controller.answer_evaluation(int(value), rt_s)

    def _on_pref(self, value: object, rt_s: float) -> None:
        if self.controller is not None:
            self.controller.answer_preference(float(value), rt_s)

    def current_prompt(self) -> ChoicePrompt | None:
        w = self.prompts.currentWidget()
        return w if isinstance(w, ChoicePrompt) else None

    def on_button(self, name: str, t_mono: float = 0.0) -> None:
        c = self.controller
        prompt = self.current_prompt()
        if prompt is not None and c is not None and not c.paused:
            prompt.press_button(name)

    # -- keyboard -----------------------------------------------------------------------------
    def keyPressEvent(self, event: QKeyEvent) -> None:  # noqa: N802 (Qt API)
        if event.isAutoRepeat():
            return
        name = qt_key_name(event)
        prompt = self.current_prompt()
        if prompt is not None and event.key() in (Qt.Key_Left, Qt.Key_Right):
            prompt.move(-1 if event.key() == Qt.Key_Left else 1)
        if self.keyboard.handles(name):
            self.keyboard.key_press(name)
            return
        if prompt is not None and prompt.handle_key(event):
            return
        super().keyPressEvent(event)

    def keyReleaseEvent(self, event: QKeyEvent) -> None:  # noqa: N802 (Qt API)
        if event.isAutoRepeat():
            return
        if not self.keyboard.key_release(qt_key_name(event)):
            super().keyReleaseEvent(event)

    def focusOutEvent(self, event: QFocusEvent) -> None:  # noqa: N802 (Qt API)
        self.keyboard.release_all()  # Qt will not deliver the releases of keys held now
        super().focusOutEvent(event)

    def focusNextPrevChild(self, _next: bool) -> bool:  # noqa: N802 - Tab is not a driving key
        return False


