"""Whole sessions through the real window: real MetaDrive, real sqlite file, real widgets.

The simulated participant answers by key presses on the screens (app/ui/sim_bot.py); the
keyboard-only test presses the keys itself, as a participant would.
"""

from __future__ import annotations

import time

import pytest
from PySide6.QtCore import Qt

from app.ui.main_window import MainWindow
from app.ui.settings import UiSettings

pytestmark = pytest.mark.slow

FAST = UiSettings(countdown_tick_ms=40, dashboard_refresh_ms=200)


def make_window(store, protocol_file, **kw) -> MainWindow:
    kw.setdefault("confirm", lambda _t, _m: True)
    return MainWindow(store, [protocol_file], settings=FAST, seed=1, **kw)


def flow_widget(w: MainWindow):
    return w._flow_widget


def test_simulated_participant_whole_session(qtbot, store, protocol_file, tmp_path):
    from app.ui.sim_bot import SimBot

    w = make_window(store, protocol_file)
    bot = SimBot(w, "sim:expert-medium", seed=3, delay_ms=20)
    w.device = bot.device
    qtbot.addWidget(w)
    w.show()
    status = []
    w.sig_flow_started.connect(lambda f: f.sig_finished.connect(status.append))
    qtbot.mouseClick(w.start_screen.start_button, Qt.LeftButton)  # the operator starts the session
    qtbot.waitUntil(lambda: bool(status), timeout=150_000)
    assert status == ["completed"]
    assert bot.keys_sent > 20
    sid = store.sessions()[0]["session_id"]
    assert store.session(sid)["status"] == "completed"
    assert [c["agreed"] for c in store.consents(sid)] == [1]
    blocks = store.blocks(sid)
    assert [(b["kind"], b["condition"], b["status"]) for b in blocks] == [
        ("practice", "agsa", "completed"), ("condition", "agsa", "completed"), ("condition", "pvp", "completed")]
    agsa_takeovers = store.takeovers(blocks[1]["block_id"])
    assert len(agsa_takeovers) >= 3
    finished = [t for t in agsa_takeovers if t["status"] == "finished"]
    assert len(finished) >= len(agsa_takeovers) - 1  # only one left open at the block's end, at most
    assert all(t["evaluation"] in (0, 1) and t["evaluation_rt_s"] > 0 for t in finished)
    with_pref = [t for t in finished if t["preference"] is not None]
    assert with_pref and all(t["preference"] in (0.0, 0.5, 1.0) and t["preference_rt_s"] > 0 for t in with_pref)
    assert finished[0]["preference"] is None  # no comparison for the first takeover
    answers = store.answers(sid)
    assert {(a["condition"], a["item_id"]) for a in answers} == {
        (c, i) for c in ("agsa", "pvp") for i in ("performance", "anxiety", "devotion")}
    assert len(store.steps(blocks[1]["block_id"])) >= 50
    assert all(r["latency_ms"] is not None and r["speedup"] == 1.0 for r in store.steps(blocks[1]["block_id"]))
    evals = store.query("SELECT * FROM evaluations WHERE block_id IN (?, ?)", (blocks[1]["block_id"],
                                                                          blocks[2]["block_id"]))
    assert len(evals) == 2 and all(e["episodes"] == 1 for e in evals)  # held-out test after each block
    assert "success" in w.dashboard.last_eval
    assert w.dashboard.env_steps >= 100 and w.dashboard.takeovers >= 3 and w.dashboard.updates > 0
    kinds = {r["kind"] for r in store.query("SELECT kind FROM device_events WHERE session_id = ?", (sid,))}
    assert {"connected", "latency_setting"} <= kinds  # driving went through the devices core
    out = w.export()
    assert out is not None and (out / "participants.tsv").exists()
    assert "Exported 1 participant" in w.start_screen.status.text()
    index = w.report()
    assert index is not None and index.exists(), w.start_screen.status.text()
    w.close()


def test_keyboard_only_takeover_pause_quit_and_resume(qtbot, store, protocol_file):
    w = make_window(store, protocol_file)
    qtbot.addWidget(w)
    w.show()
    s = w.start_screen
    assert s.id_edit.text() == "P001" and s.order_label.text() == "agsa → pvp"
    s.start_button.setFocus()
    qtbot.keyClick(s.start_button, Qt.Key_Space)
    assert w.screen_name == "consent"
    qtbot.keyClick(flow_widget(w), Qt.Key_A)
    assert w.screen_name == "instructions"
    qtbot.keyClick(flow_widget(w), Qt.Key_Return)
    assert w.screen_name == "block_intro"
    qtbot.keyClick(flow_widget(w), Qt.Key_Return)
    assert w.screen_name == "driving"
    c = w.flow.controller
    d = w.driving
    # The biased gate asks at once: the scene freezes until the participant takes over.
    qtbot.waitUntil(lambda: c.phase == "alert", timeout=20_000)
    frozen = c.loop.stats.env_steps
    qtbot.wait(300)
    assert c.loop.stats.env_steps == frozen and "TAKE OVER" in d.view.state.banner
    qtbot.keyPress(d, Qt.Key_W)  # hold the throttle before taking over
    qtbot.keyClick(d, Qt.Key_Space)
    assert c.phase == "human"
    qtbot.waitUntil(lambda: c.phase == "ask_evaluation", timeout=10_000)
    qtbot.keyRelease(d, Qt.Key_W)
    assert len(c.participant.applied) == c.loop.T  # the participant drove exactly T steps
    sid_block = w.flow.backend.block.plan.block_id
    store.flush()
    human = [r for r in store.steps(sid_block) if r["controller"] == "human"]
    assert len(human) == c.loop.T and human[-1]["exec_throttle"] > 0  # the held W key was applied
    # Every step row carries what the participant experienced under the injected latency.
    rows = store.steps(sid_block)
    assert rows and all(r["speedup"] == 1.0 and r["latency_ms"] in (0.0, 25.0) for r in rows)  # 0: no input due yet
    assert all(r["latency_ms"] == 25.0 and r["input_age_ms"] >= 25.0 for r in human)
    # Step 3: no answer preselected; Enter alone does nothing.
    qtbot.keyClick(d, Qt.Key_Return)
    assert c.phase == "ask_evaluation"
    qtbot.keyClick(d, Qt.Key_Y)
    qtbot.keyClick(d, Qt.Key_Return)
    assert c.phase == "handback"  # first takeover: no comparison question
    qtbot.waitUntil(lambda: c.phase in ("agent", "alert"), timeout=5_000)
    # Pause from the keyboard: the simulation clock stops.
    qtbot.keyClick(d, Qt.Key_P)
    assert c.paused and c.phase == "paused"
    t0_steps, t0_sim = c.loop.stats.env_steps, c.sim_steps
    qtbot.wait(400)
    assert (c.loop.stats.env_steps, c.sim_steps) == (t0_steps, t0_sim)
    sid = w.flow.backend.session_id
    pauses = store.pauses(sid)
    assert len(pauses) == 1 and pauses[0]["ended_mono"] is None
    qtbot.keyClick(d, Qt.Key_P)
    assert c.phase == "resuming"
    qtbot.waitUntil(lambda: not c.paused, timeout=5_000)
    assert store.pauses(sid)[0]["ended_mono"] is not None
    # Quit mid-block (confirmed): the session stays resumable.
    w.close()
    assert store.session(sid)["status"] == "interrupted"
    assert [r["session_id"] for r in store.interrupted_sessions()] == [sid]
    # Resume in a new window: consent is not asked again; the interrupted block restarts.
    w2 = make_window(store, protocol_file)
    qtbot.addWidget(w2)
    w2.show()
    assert w2.start_screen.interrupted.count() == 1
    w2.start_screen.interrupted.setCurrentRow(0)
    qtbot.mouseClick(w2.start_screen.resume_button, Qt.LeftButton)
    assert w2.screen_name == "block_intro"
    qtbot.keyClick(flow_widget(w2), Qt.Key_Return)
    assert w2.screen_name == "driving"
    blocks = store.blocks(sid)
    assert [(b["block_index"], b["attempt"]) for b in blocks] == [(0, 1), (0, 2)]
    assert blocks[0]["status"] == "interrupted"
    w2.close()
    assert store.session(sid)["status"] == "interrupted"


def test_training_error_reaches_the_operator(qtbot, store, protocol_file, monkeypatch):
    from agsa.trainer import Trainer
    from app.ui.sim_bot import SimBot

    real_train = Trainer.train
    calls = {"n": 0}

    def failing_train(self, n):
        calls["n"] += 1
        if calls["n"] > 2:
            raise RuntimeError("injected training failure")
        return real_train(self, n)

    monkeypatch.setattr(Trainer, "train", failing_train)
    w = make_window(store, protocol_file, overrides={"practice_steps": 0, "block_steps": 200})
    bot = SimBot(w, "sim:expert-high", seed=1, delay_ms=20)
    w.device = bot.device
    qtbot.addWidget(w)
    w.show()
    qtbot.mouseClick(w.start_screen.start_button, Qt.LeftButton)
    qtbot.waitUntil(lambda: w.dashboard.banner.isVisible(), timeout=60_000)
    assert "injected training failure" in w.dashboard.banner.text()
    assert w.dashboard.notice.isVisible() and "training failed" in w.dashboard.notice.text()
    assert not w.operator_banner.isVisible()  # not on the participant's screen by default
    assert "FAILED" in w.dashboard.training_label.text()
    notes = store.notes(session_id=w.flow.backend.session_id)
    assert any("injected training failure" in n["text"] for n in notes)
    # The thread ended by itself after the error; driving goes on.
    qtbot.waitUntil(lambda: not w.flow.training.running, timeout=5_000)
    steps = w.flow.controller.sim_steps
    qtbot.waitUntil(lambda: w.flow.controller is None or w.flow.controller.sim_steps > steps + 3, timeout=10_000)
    t = time.monotonic()
    w.close()
    assert time.monotonic() - t < 10


def test_evaluation_at_alert_and_quit_needs_confirmation(qtbot, store, protocol_file):
    text = protocol_file.read_text().replace("test_episodes = 1", 'test_episodes = 0\nevaluation_timing = "at-alert"')
    protocol_file.write_text(text)
    answers = [False, True]
    w = make_window(store, protocol_file, confirm=lambda _t, _m: answers.pop(0))
    qtbot.addWidget(w)
    w.show()
    w.start_screen.start_button.click()
    for key in (Qt.Key_A, Qt.Key_Return, Qt.Key_Return):  # consent, instructions, block intro
        qtbot.keyClick(flow_widget(w), key)
    c, d = w.flow.controller, w.driving
    qtbot.waitUntil(lambda: c.phase == "alert", timeout=20_000)
    assert d.current_prompt() is d.eval_prompt  # asked at the alert, before driving
    qtbot.keyClick(d, Qt.Key_Space)
    assert c.phase == "alert"  # the answer comes first
    qtbot.keyClick(d, Qt.Key_N)
    qtbot.keyClick(d, Qt.Key_Return)
    assert c.phase == "alert" and d.current_prompt() is None
    qtbot.keyClick(d, Qt.Key_Space)
    assert c.phase == "human"
    qtbot.waitUntil(lambda: c.phase in ("handback", "agent", "alert") and c.phase != "human", timeout=10_000)
    store.flush()
    tk = store.takeovers(w.flow.backend.block.plan.block_id)[0]
    assert tk["status"] == "finished" and tk["evaluation"] == 0 and tk["evaluation_rt_s"] > 0
    sid = w.flow.backend.session_id
    w.close()  # the operator answers "no": the session goes on
    assert w.flow is not None and not w.flow.done and answers == [True]
    w.close()
    assert store.session(sid)["status"] == "interrupted"
