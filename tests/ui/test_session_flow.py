"""The session's sequence of screens under launch options, without driving (fast: no simulator)."""

from __future__ import annotations

from PySide6.QtCore import Qt

from app.ui.main_window import MainWindow
from app.ui.settings import UiSettings


def start_to_first_block(qtbot, store, protocol_file, overrides: dict) -> MainWindow:
    """Start a session and answer consent and instructions from the keyboard: the first block's intro."""
    w = MainWindow(store, [protocol_file], settings=UiSettings(countdown_tick_ms=40), overrides=overrides,
                   confirm=lambda _t, _m: True)
    qtbot.addWidget(w)
    w.show()
    w.start_screen.start_button.click()
    for key in (Qt.Key_A, Qt.Key_Return):  # consent, instructions
        qtbot.keyClick(w._flow_widget, key)
    assert w.screen_name == "block_intro"
    return w


def test_practice_steps_0_drops_the_practice_block(qtbot, store, protocol_file):
    """``--practice-steps 0`` runs no practice (as the headless session): the first block is a condition."""
    w = start_to_first_block(qtbot, store, protocol_file, {"practice_steps": 0, "block_steps": 30})
    session = w.flow.backend.session
    assert [(p.kind, p.env_steps) for p in session.plans] == [("condition", 30), ("condition", 30)]
    assert w._flow_widget.title.text() == "Block 1 of 2"
    w.close()
    assert store.blocks(session.session_id) == []  # no block was started, not even a 0-step practice


def test_practice_steps_override_sets_the_practice_length(qtbot, store, protocol_file):
    w = start_to_first_block(qtbot, store, protocol_file, {"practice_steps": 4})
    plans = w.flow.backend.session.plans
    assert [(p.kind, p.env_steps) for p in plans] == [("practice", 4), ("condition", 50), ("condition", 50)]
    assert w._flow_widget.title.text() == "Practice"
    w.close()
