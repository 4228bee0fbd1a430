"""The app's "Resume selected" refuses a session another live process owns."""

from __future__ import annotations

import sqlite3

from app.core.protocol import PROTOCOL_DIR
from app.core.storage import StudyStore
from tests.app.test_session_lease import owner  # noqa: F401 - the fixture: a live session process


def test_app_resume_selected_refuses_a_live_owner(owner, qtbot) -> None:  # noqa: F811
    from app.ui.main_window import MainWindow

    db, proc, sid, bid = owner
    with StudyStore(db) as store:
        window = MainWindow(store=store, protocol_paths=[PROTOCOL_DIR / "pilot.toml"], train=False)
        qtbot.addWidget(window)
        screen = window.start_screen
        assert screen.interrupted.count() == 1 and f"pid {proc.pid}" in screen.interrupted.item(0).text()
        screen.resume_button.click()
        assert f"in use by pid {proc.pid}" in screen.error.text()
        assert window.flow is None and window.screen_name == "start"
        window.shutdown()
    with sqlite3.connect(f"file:{db}?mode=ro", uri=True) as con:
        assert con.execute("SELECT status FROM blocks WHERE block_id = ?", (bid,)).fetchone() == ("running",)
