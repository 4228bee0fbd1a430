"""The operator start screen against a real study database (no simulator needed)."""

from __future__ import annotations

from psygnal import Signal
from PySide6.QtCore import Qt

from app.ui.start_screen import StartScreen, suggest_id


def test_suggest_id_matches_pattern():
    assert suggest_id(r"^P[0-9]{3,6}$", 7) == "P007"
    assert suggest_id(r"^S[0-9]{4}$", 12) == "S0012"


def test_new_participant_pattern_duplicates_and_withdraw(qtbot, themed, store, protocol_file):
    answers = []
    screen = StartScreen(store, [protocol_file], confirm=lambda _t, _m: answers.pop(0))
    qtbot.addWidget(screen)
    assert screen.id_edit.text() == "P001" and screen.start_button.isEnabled()
    screen.id_edit.clear()
    qtbot.keyClicks(screen.id_edit, "Anna")  # a name, not a code
    assert not screen.start_button.isEnabled() and "must match" in screen.error.text()
    screen.id_edit.clear()
    qtbot.keyClicks(screen.id_edit, "P010")
    assert screen.start_button.isEnabled()
    qtbot.keyClicks(screen.operator_edit, "AB")
    started = []
    screen.sig_start.connect(started.append)
    screen.start_button.setFocus()
    qtbot.keyClick(screen.start_button, Qt.Key_Space)  # keyboard only
    assert len(started) == 1 and started[0].participant_id == "P010" and started[0].operator == "AB"
    assert store.participant("P010")["condition_order"] == ["agsa", "pvp"]
    screen.refresh()
    assert screen.id_edit.text() == "P002"  # next free number
    screen.id_edit.setText("P010")
    assert not screen.start_button.isEnabled() and "already exists" in screen.error.text()
    assert screen.participants.count() == 1
    screen.participants.setCurrentRow(0)
    answers[:] = [False]
    screen.withdraw()  # the operator says no: nothing happens
    assert store.participant("P010") is not None
    answers[:] = [True]
    screen.withdraw()
    assert store.participant("P010") is None and "withdrawn" in screen.status.text()
    assert screen.participants.count() == 0


class ButtonBox:
    """Stands in for a wheel's buttons (no USB/CAN hardware here): only the InputDevice surface."""

    kind = "joystick"
    sig_button = Signal(str, float)

    def __init__(self):
        self.connected = True
        self.polls = 0
        self._pending: list[str] = []

    def press(self, name: str) -> None:
        self._pending.append(name)

    def poll(self):
        self.polls += 1
        for name in self._pending:
            self.sig_button.emit(name, 0.0)
        self._pending.clear()


def wheel_session(qtbot, store, protocol_file):
    """A window whose only input device is a ButtonBox, with a session started: (window, box)."""
    from app.ui.main_window import MainWindow

    w = MainWindow(store, [protocol_file], confirm=lambda _t, _m: True)
    box = ButtonBox()
    w.device = box
    qtbot.addWidget(w)
    w.show()
    w.start_screen.start_button.click()
    return w, box


def test_wheel_buttons_answer_participant_screens(qtbot, themed, store, protocol_file):
    w, box = wheel_session(qtbot, store, protocol_file)
    assert w.screen_name == "consent"
    box.press("confirm")  # the wheel's confirm button agrees (the primary action)
    qtbot.waitUntil(lambda: w.screen_name == "instructions", timeout=2000)
    assert box.polls > 0 and store.consents(w.flow.backend.session_id)[0]["agreed"] == 1
    w.flow.finish("interrupted")
    w.close()


def test_consent_choices_then_decline_path(qtbot, themed, store, protocol_file):
    from app.ui.main_window import MainWindow

    text = protocol_file.read_text().replace('consent_version = "1"',
                                             'consent_version = "1"\nconsent_choices = ["video recording"]')
    protocol_file.write_text(text)
    w = MainWindow(store, [protocol_file], confirm=lambda _t, _m: True)
    qtbot.addWidget(w)
    w.show()
    w.start_screen.start_button.click()
    qtbot.keyClick(w._flow_widget, Qt.Key_A)
    assert w.screen_name == "consent_choice"
    prompt = w._flow_widget.focusProxy()
    qtbot.keyClick(prompt, Qt.Key_N)
    qtbot.keyClick(prompt, Qt.Key_Return)
    assert w.screen_name == "instructions"
    sid = w.flow.backend.session_id
    assert store.consents(sid)[0]["choices"] == {"video recording": False}
    w.flow.finish("interrupted")
    # a second participant declines: only the refusal is stored, the session ends
    w.start_screen.refresh()
    w.start_screen.start_button.click()
    sid2 = w.flow.backend.session_id
    qtbot.keyClick(w._flow_widget, Qt.Key_D)
    qtbot.keyClick(w._flow_widget, Qt.Key_D)
    assert w.screen_name == "declined"
    assert [c["agreed"] for c in store.consents(sid2)] == [0]
    assert store.session(sid2)["status"] == "aborted" and store.blocks(sid2) == []
    qtbot.keyClick(w._flow_widget, Qt.Key_Return)
    assert w.screen_name == "start"
    w.close()
