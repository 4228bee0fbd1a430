"""A full screen of text with a few keyed actions: consent, instructions, breaks, closing.

The body is Markdown (the protocol's consent and instruction texts). Page Up/Down and the
arrow keys scroll; each action has a letter key, and Enter triggers the primary action.
An action marked ``confirm`` must be pressed twice (the first press asks "are you sure?"),
so a participant cannot decline consent with a stray key. Wheel buttons work too
(``press_button``): confirm is Enter, an action's own ``button`` triggers it (e.g. 'no'
declines consent, twice), hand_back / same scroll up / down.
"""

from __future__ import annotations

from dataclasses import dataclass

from PySide6.QtCore import Qt, Signal
from PySide6.QtGui import QKeyEvent
from PySide6.QtWidgets import QHBoxLayout, QLabel, QPushButton, QTextBrowser, QVBoxLayout, QWidget


@dataclass(frozen=True)
class Action:
    label: str
    value: str
    key: str
    primary: bool = False
    confirm: str | None = None
    """If set, the first press shows this text and a second press is needed."""
    button: str | None = None
    """A device button (app.core.devices.base.Button name) that triggers this action, e.g. 'no'."""


class TextScreen(QWidget):
    """Title, scrollable Markdown body and action buttons; emits sig_chosen(value)."""

    sig_chosen = Signal(str)
    """(value): the action the participant chose."""

    def __init__(self, title: str, body_md: str, actions: list[Action], subtitle: str = "", parent=None):
        super().__init__(parent)
        self.setFocusPolicy(Qt.StrongFocus)
        self.actions_ = list(actions)
        lay = QVBoxLayout(self)
        lay.setContentsMargins(60, 40, 60, 40)
        lay.setSpacing(16)
        self.title = QLabel(title)
        self.title.setObjectName("title")
        lay.addWidget(self.title)
        self.subtitle = QLabel(subtitle)
        self.subtitle.setObjectName("subtitle")
        self.subtitle.setVisible(bool(subtitle))
        self.subtitle.setWordWrap(True)
        lay.addWidget(self.subtitle)
        self.body = QTextBrowser()
        self.body.setOpenExternalLinks(False)
        self.body.setFocusPolicy(Qt.NoFocus)
        self.body.setMarkdown(body_md)
        lay.addWidget(self.body, 1)
        self.notice = QLabel("")
        self.notice.setObjectName("error")
        self.notice.setWordWrap(True)
        self.notice.setVisible(False)
        lay.addWidget(self.notice)
        row = QHBoxLayout()
        row.addStretch(1)
        self.buttons: dict[str, QPushButton] = {}
        for a in self.actions_:
            b = QPushButton(f"{a.label}  [{a.key}{' / Enter' if a.primary else ''}]")
            b.setFocusPolicy(Qt.NoFocus)
            if a.primary:
                b.setObjectName("primary")
            b.clicked.connect(lambda _=False, a=a: self.trigger(a.value))
            row.addWidget(b)
            self.buttons[a.value] = b
        lay.addLayout(row)
        hint = QLabel("Page Up / Page Down scroll the text.")
        hint.setObjectName("hint")
        lay.addWidget(hint)
        self._armed: str | None = None
        self._done = False

    def hold(self, seconds: int, text: str = "Please rest. You can continue in {s} s.") -> None:
        """Disable the actions for a minimum rest (between blocks), showing a countdown."""
        from PySide6.QtCore import QTimer

        self._hold_left = int(seconds)
        if self._hold_left <= 0:
            return
        self._done = True
        for b in self.buttons.values():
            b.setEnabled(False)
        self.subtitle.setVisible(True)
        self.subtitle.setText(text.format(s=self._hold_left))
        timer = QTimer(self)
        timer.setInterval(1000)

        def tick() -> None:
            self._hold_left -= 1
            if self._hold_left > 0:
                self.subtitle.setText(text.format(s=self._hold_left))
                return
            timer.stop()
            self.subtitle.setText("You can continue now.")
            self._done = False
            for b in self.buttons.values():
                b.setEnabled(True)

        timer.timeout.connect(tick)
        timer.start()

    def reset(self) -> None:
        self._armed = None
        self._done = False
        self.notice.setVisible(False)

    def trigger(self, value: str) -> None:
        if self._done:
            return
        action = next(a for a in self.actions_ if a.value == value)
        if action.confirm and self._armed != value:
            self._armed = value
            again = f"[{action.key}]" + (f" (or the {action.button.upper()} button)" if action.button else "")
            self.notice.setText(f"{action.confirm}  Press {again} again to confirm.")
            self.notice.setVisible(True)
            return
        self._done = True
        self.sig_chosen.emit(value)

    def press_button(self, name: str) -> bool:
        """A wheel / gamepad button; returns True when it was used."""
        bar = self.body.verticalScrollBar()
        if name in ("hand_back", "same"):
            bar.setValue(bar.value() + (-1 if name == "hand_back" else 1) * bar.singleStep() * 3)
            return True
        action = next((a for a in self.actions_ if a.button == name), None)
        if action is None and name == "confirm":
            action = next((a for a in self.actions_ if a.primary), None)
        if action is None:
            return False
        if self._armed and self._armed != action.value:
            self._armed = None  # another action disarms a pending "are you sure"
            self.notice.setVisible(False)
        self.trigger(action.value)
        return True

    def keyPressEvent(self, event: QKeyEvent) -> None:  # noqa: N802 (Qt API)
        key, text = event.key(), event.text().upper()
        bar = self.body.verticalScrollBar()
        if key in (Qt.Key_PageDown, Qt.Key_Down):
            bar.setValue(bar.value() + (bar.pageStep() if key == Qt.Key_PageDown else bar.singleStep() * 3))
            return
        if key in (Qt.Key_PageUp, Qt.Key_Up):
            bar.setValue(bar.value() - (bar.pageStep() if key == Qt.Key_PageUp else bar.singleStep() * 3))
            return
        if key in (Qt.Key_Return, Qt.Key_Enter):
            primary = next((a for a in self.actions_ if a.primary), None)
            if primary:
                self.trigger(primary.value)
            return
        for a in self.actions_:
            if text and text == a.key.upper():
                self.trigger(a.value)
                return
        if self._armed:  # any other key disarms a pending "are you sure"
            self._armed = None
            self.notice.setVisible(False)
        super().keyPressEvent(event)
