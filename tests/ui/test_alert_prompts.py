"""The takeover alert's protocol options and wheel-only participant screens.

Real window, real MetaDrive, real sqlite file, on the offscreen platform: a slowed alert
(``freeze_during_prompts = false``) keeps the scene moving without training on it,
``prompt_timeout_s`` reaches the operator without answering for the participant, and the
consent screen can be declined with the wheel's buttons alone.
"""

from __future__ import annotations

import pytest
from PySide6.QtCore import Qt

from app.ui.main_window import MainWindow
from app.ui.settings import UiSettings
from tests.ui.test_start_screen import wheel_session

FAST = UiSettings(countdown_tick_ms=40, dashboard_refresh_ms=200)


def _slowed(protocol_file, extra: str) -> None:
    text = protocol_file.read_text().replace("test_episodes = 1", "test_episodes = 0\n" + extra)
    protocol_file.write_text(text)


@pytest.mark.slow
def test_slowed_alert_coasts_then_times_out_to_the_operator(qtbot, store, protocol_file):
    _slowed(protocol_file, "freeze_during_prompts = false\nalert_slow_rate = 0.5\nprompt_timeout_s = 0.6")
    # A practice long enough for the coasting alert and a whole segment (a block's budget cuts a segment).
    protocol_file.write_text(protocol_file.read_text().replace("practice_steps = 10", "practice_steps = 60"))
    w = MainWindow(store, [protocol_file], settings=FAST, seed=1, confirm=lambda _t, _m: True)
    qtbot.addWidget(w)
    w.show()
    w.start_screen.start_button.click()
    for key in (Qt.Key_A, Qt.Key_Return, Qt.Key_Return):  # consent, instructions, block intro (practice)
        qtbot.keyClick(w._flow_widget, key)
    c, d = w.flow.controller, w.driving
    assert c.slow_alert and c.block.prompt_timeout_s == 0.6
    qtbot.waitUntil(lambda: c.phase == "alert", timeout=20_000)
    buf = c.loop.buffers
    sizes = (len(buf.d_l), len(buf.d_g), len(buf.d_h), len(buf.d_p))
    assert c.timer.isActive() and c.timer.interval() == round(1000 / (40.0 * 0.5))  # half the control rate
    assert "slowly" in d.detail.text()
    at_alert = c.loop._takeover.start_step  # the step the gate asked at
    qtbot.waitUntil(lambda: c.loop.stats.env_steps >= at_alert + 5, timeout=5_000)  # the scene moves on
    assert c.phase == "alert" and c.loop.state.name == "ALERT"
    assert (len(buf.d_l), len(buf.d_g), len(buf.d_h), len(buf.d_p)) == sizes  # nothing trains on coasting
    # No answer within prompt_timeout_s: the operator is told, the prompt stays, nothing is answered.
    notice = w.dashboard.notice
    qtbot.waitUntil(lambda: notice.isVisible(), timeout=5_000)
    assert "has not taken over" in notice.text() and c.phase == "alert"
    assert w.dashboard.isVisible() and not w.operator_banner.isVisible()  # the operator's window only
    sid = w.flow.backend.session_id
    notes = [n for n in store.notes(session_id=sid) if n["kind"] == "prompt_timeout"]
    assert len(notes) == 1 and "'alert'" in notes[0]["text"]
    qtbot.keyClick(d, Qt.Key_Space)  # take over
    assert c.phase == "human" and c.timer.interval() == round(1000 / 40.0)
    assert not notice.isVisible()  # answered: the notice goes away
    alert_steps = c.loop._takeover.alert_steps
    assert alert_steps >= 5
    qtbot.waitUntil(lambda: c.phase == "ask_evaluation", timeout=10_000)
    assert not c.timer.isActive()  # the feedback prompts freeze the scene either way
    qtbot.waitUntil(lambda: notice.isVisible(), timeout=5_000)  # this prompt is timed too
    assert "evaluation" in notice.text() and c.phase == "ask_evaluation"
    qtbot.keyClick(d, Qt.Key_Y)
    qtbot.keyClick(d, Qt.Key_Return)
    assert c.phase == "handback" and not notice.isVisible()
    # D_g's takeover transition spans the alert: gamma is bootstrapped over j + k steps.
    assert len(buf.d_g) == sizes[1] + 1 and buf.d_g.all().steps[-1] == alert_steps + c.loop.T
    assert len(buf.d_h) == sizes[2] + c.loop.T
    store.flush()
    block_id = w.flow.backend.block.plan.block_id
    rows = store.steps(block_id)
    coast = [r for r in rows if r["controller"] == "alert"]
    assert len(coast) == alert_steps and all(r["exec_throttle"] <= 0.0 for r in coast)
    assert [r["env_step"] for r in coast] == list(range(at_alert, at_alert + alert_steps))
    tk = store.takeovers(block_id)[0]
    assert tk["start_step"] == at_alert + alert_steps and tk["evaluation"] == 1  # the participant's own answer
    kinds = [n["kind"] for n in store.notes(session_id=sid)]
    assert kinds.count("prompt_timeout") == 2
    w.flow.finish("interrupted")
    w.close()


@pytest.mark.slow
def test_freeze_is_the_default_and_no_timeout_without_the_field(qtbot, store, protocol_file):
    w = MainWindow(store, [protocol_file], settings=FAST, seed=1, confirm=lambda _t, _m: True)
    qtbot.addWidget(w)
    w.show()
    w.start_screen.start_button.click()
    for key in (Qt.Key_A, Qt.Key_Return, Qt.Key_Return):
        qtbot.keyClick(w._flow_widget, key)
    c = w.flow.controller
    assert not c.slow_alert and c.block.prompt_timeout_s is None
    qtbot.waitUntil(lambda: c.phase == "alert", timeout=20_000)
    frozen = c.loop.stats.env_steps
    qtbot.wait(500)
    assert c.loop.stats.env_steps == frozen and not c.timer.isActive()
    assert not w.dashboard.notice.isVisible() and not w.operator_banner.isVisible()
    assert [n for n in store.notes(session_id=w.flow.backend.session_id) if n["kind"] == "prompt_timeout"] == []
    w.flow.finish("interrupted")
    w.close()


def test_wheel_buttons_alone_decline_consent(qtbot, themed, store, protocol_file):
    w, box = wheel_session(qtbot, store, protocol_file)
    assert w.screen_name == "consent"
    sid = w.flow.backend.session_id
    box.press("no")  # first press: "are you sure?"
    qtbot.waitUntil(lambda: w._flow_widget.notice.isVisible(), timeout=2000)
    assert w.screen_name == "consent" and "NO button" in w._flow_widget.notice.text()
    box.press("same")  # scrolling the text in between keeps the question pending
    box.press("no")  # second press declines
    qtbot.waitUntil(lambda: w.screen_name == "declined", timeout=2000)
    assert [c["agreed"] for c in store.consents(sid)] == [0]
    box.press("confirm")  # Close
    qtbot.waitUntil(lambda: w.screen_name == "start", timeout=2000)
    w.close()


def test_wheel_buttons_answer_consent_choices(qtbot, themed, store, protocol_file):
    text = protocol_file.read_text().replace('consent_version = "1"',
                                             'consent_version = "1"\nconsent_choices = ["video recording"]')
    protocol_file.write_text(text)
    w, box = wheel_session(qtbot, store, protocol_file)
    box.press("confirm")  # agree
    qtbot.waitUntil(lambda: w.screen_name == "consent_choice", timeout=2000)
    box.press("no")
    box.press("confirm")
    qtbot.waitUntil(lambda: w.screen_name == "instructions", timeout=2000)
    assert store.consents(w.flow.backend.session_id)[0]["choices"] == {"video recording": False}
    w.flow.finish("interrupted")
    w.close()


@pytest.mark.parametrize("on_participant_screen", [False, True])
def test_operator_notices_stay_off_the_participants_screen_unless_asked(qtbot, store, protocol_file,
                                                                         on_participant_screen):
    from dataclasses import replace

    settings = replace(FAST, operator_notices_on_participant_screen=on_participant_screen)
    w = MainWindow(store, [protocol_file], settings=settings, seed=1, confirm=lambda _t, _m: True)
    qtbot.addWidget(w)
    w.show()
    assert not w.dashboard.isVisible()
    w.show_prompt_timeout("ask_preference", 30.0)
    assert w.dashboard.isVisible() and "comparison question for 30 s" in w.dashboard.notice.text()
    assert w.dashboard.testAttribute(Qt.WA_ShowWithoutActivating)  # the participant keeps the keyboard
    assert w.operator_banner.isVisible() is on_participant_screen
    w._clear_prompt_timeout("ask_preference", {})  # still the same prompt: the notice stays
    assert w.dashboard.notice.isVisible()
    w._clear_prompt_timeout("handback", {})
    assert not w.dashboard.notice.isVisible() and not w.operator_banner.isVisible()
    w.close()
