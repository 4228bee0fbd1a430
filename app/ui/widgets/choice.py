"""A required single-choice prompt: no answer preselected, confirmed explicitly, timed.

Used for the takeover prompts (was it needed? better than last time?) and anywhere the
participant picks one of a few answers. Keyboard (and wheel buttons mapped to the same
calls): the option's key or digit selects, arrows move, Enter/Space confirms. The response
time runs from ``start()`` (the moment the question appeared) to the confirming key press.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

from PySide6.QtCore import Qt, Signal
from PySide6.QtGui import QKeyEvent
from PySide6.QtWidgets import QButtonGroup, QHBoxLayout, QLabel, QPushButton, QVBoxLayout, QWidget


@dataclass(frozen=True)
class Choice:
    """One answer option."""

    label: str
    value: object
    key: str
    """Key shown in brackets and accepted as a shortcut, e.g. 'Y'."""
    button: str = ""
    """Device button name (app.core.devices.Button) that picks this option, e.g. 'yes'."""


class ChoicePrompt(QWidget):
    """A question with buttons; emits sig_answered once per ``start()``."""

    sig_answered = Signal(object, float)
    """(value, response_time_s): the confirmed answer and seconds since the question appeared."""

    def __init__(self, question: str, choices: list[Choice], hint: str | None = None, vertical: bool = False,
                 parent=None):
        super().__init__(parent)
        self.choices = list(choices)
        self.setFocusPolicy(Qt.StrongFocus)
        lay = QVBoxLayout(self)
        lay.setSpacing(18)
        self.question = QLabel(question)
        self.question.setObjectName("prompt")
        self.question.setWordWrap(True)
        self.question.setAlignment(Qt.AlignCenter)
        lay.addWidget(self.question)
        row = QVBoxLayout() if vertical else QHBoxLayout()
        row.setSpacing(12 if vertical else 16)
        self.group = QButtonGroup(self)
        self.group.setExclusive(True)
        self.buttons: list[QPushButton] = []
        for i, c in enumerate(self.choices):
            b = QPushButton(f"[{c.key}]   {c.label}" if vertical else f"{c.label}\n[{c.key}]")
            b.setCheckable(True)
            b.setMinimumSize(200, 64 if vertical else 90)
            b.setFocusPolicy(Qt.NoFocus)  # keys go to the prompt, which routes them
            b.setAccessibleName(c.label)
            self.group.addButton(b, i)
            b.clicked.connect(lambda _=False, i=i: self._select(i))
            row.addWidget(b)
            self.buttons.append(b)
        lay.addLayout(row)
        self.confirm_button = QPushButton("Confirm  [Enter]")
        self.confirm_button.setObjectName("primary")
        self.confirm_button.setFocusPolicy(Qt.NoFocus)
        self.confirm_button.clicked.connect(self.confirm)
        lay.addWidget(self.confirm_button, alignment=Qt.AlignCenter)
        self.hint = QLabel(hint or self._default_hint())
        self.hint.setObjectName("hint")
        self.hint.setAlignment(Qt.AlignCenter)
        self.hint.setWordWrap(True)
        lay.addWidget(self.hint)
        self._t0 = time.monotonic()
        self._selected: int | None = None
        self._done = True
        self.start()

    def _default_hint(self) -> str:
        keys = " / ".join(c.key for c in self.choices)
        return f"Press {keys} (or the arrow keys) to choose, then Enter to confirm. An answer is required."

    # -- state ----------------------------------------------------------------------------
    def start(self, t0: float | None = None) -> None:
        """Clear any selection and start timing (t0: monotonic time the question appeared)."""
        self._t0 = time.monotonic() if t0 is None else t0
        self._selected = None
        self._done = False
        self.group.setExclusive(False)
        for b in self.buttons:
            b.setChecked(False)
        self.group.setExclusive(True)
        self.confirm_button.setEnabled(False)

    @property
    def selected(self) -> object | None:
        return None if self._selected is None else self.choices[self._selected].value

    def _select(self, i: int) -> None:
        if self._done:
            return
        self._selected = i
        self.buttons[i].setChecked(True)
        self.confirm_button.setEnabled(True)

    def move(self, delta: int) -> None:
        """Move the selection left/right (wheel buttons and arrow keys)."""
        n = len(self.choices)
        i = (0 if delta > 0 else n - 1) if self._selected is None else (self._selected + delta) % n
        self._select(i)

    def confirm(self) -> bool:
        """Emit the selected answer; returns False (and does nothing) when nothing is selected."""
        if self._done or self._selected is None:
            return False
        self._done = True
        self.confirm_button.setEnabled(False)
        self.sig_answered.emit(self.choices[self._selected].value, time.monotonic() - self._t0)
        return True

    # -- input ----------------------------------------------------------------------------
    def press_button(self, name: str) -> bool:
        """A device button (keyboard through the device, wheel, CAN): pick an option or confirm."""
        if name == "confirm":
            self.confirm()
            return True
        for i, c in enumerate(self.choices):
            if c.button and c.button == name:
                self._select(i)
                return True
        return False

    def handle_key(self, event: QKeyEvent) -> bool:
        """Route a key press; returns True when it was used (so parents can share keys)."""
        key = event.key()
        text = event.text().upper()
        if key in (Qt.Key_Return, Qt.Key_Enter, Qt.Key_Space):
            self.confirm()
            return True
        if key in (Qt.Key_Left, Qt.Key_Up):
            self.move(-1)
            return True
        if key in (Qt.Key_Right, Qt.Key_Down):
            self.move(+1)
            return True
        for i, c in enumerate(self.choices):
            if text and (text == c.key.upper() or text == str(i + 1)):
                self._select(i)
                return True
        return False

    def keyPressEvent(self, event: QKeyEvent) -> None:  # noqa: N802 (Qt API)
        if not self.handle_key(event):
            super().keyPressEvent(event)


KeyLabel = Callable[[str], str]
"""Maps a device button name to the key printed for it (from the keyboard's key map)."""


def evaluation_prompt(key_of: KeyLabel, vertical: bool = False) -> ChoicePrompt:
    """Step 3 of the takeover: I(s_t) in {0, 1}."""
    return ChoicePrompt(
        "Was taking over needed here?",
        [
            Choice("Yes, it was needed", 1, key_of("yes"), "yes"),
            Choice("No, the car was fine", 0, key_of("no"), "no"),
        ],
        hint=f"Choose with {key_of('yes')} or {key_of('no')}, then press {key_of('confirm')} to confirm.",
        vertical=vertical,
    )


def preference_prompt(key_of: KeyLabel, vertical: bool = False) -> ChoicePrompt:
    """Step 4 of the takeover: p_t versus the previous segment (1 better, 0.5 same, 0 worse)."""
    k = [key_of(b) for b in ("better", "same", "worse")]
    return ChoicePrompt(
        "Was this takeover better than your previous one?",
        [
            Choice("Better", 1.0, k[0], "better"),
            Choice("About the same", 0.5, k[1], "same"),
            Choice("Worse", 0.0, k[2], "worse"),
        ],
        hint=f"Choose with {' / '.join(k)}, then press {key_of('confirm')} to confirm.",
        vertical=vertical,
    )
