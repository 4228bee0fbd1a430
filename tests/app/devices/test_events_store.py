"""Device events reach the real study database; force feedback absence is reported, not raised."""

import json
import logging

import numpy as np

from app.core.devices.config import ForceFeedbackConfig, LatencyConfig
from app.core.devices.events import DeviceEventRecorder
from app.core.devices.force_feedback import ForceFeedback, centring_strength
from app.core.devices.keyboard import KeyboardDevice
from app.core.devices.latency import LatencyInjector
from app.core.devices.store_sink import StoreDeviceSink
from app.core.storage import StudyStore


def test_keyboard_events_and_latency_setting_written_to_the_study_store(tmp_path):
    store = StudyStore(tmp_path / "study.sqlite")
    try:
        store.add_participant("P001", 1, "pilot", ["agsa"])
        sid = store.start_session("P001", "pilot", "1", "0" * 64, "", "0.1")
        rec = DeviceEventRecorder(StoreDeviceSink(store, sid))
        kb = KeyboardDevice()
        rec.attach(kb)
        kb.start()
        inj = LatencyInjector(
            LatencyConfig(distribution="normal", mean_ms=120, std_ms=30), np.random.default_rng(5)
        )
        rec.record("latency_setting", kb.info, {**inj.settings(), "seed": 5})
        kb.key_press("space", t_mono=1234.5)
        kb.key_release("space")
        kb.key_press("y", t_mono=1236.0)
        kb.stop()
        rows = store.query("SELECT * FROM device_events WHERE session_id = ? ORDER BY rowid", (sid,))
    finally:
        store.close()
    assert [r["kind"] for r in rows] == ["connected", "latency_setting", "button", "button", "disconnected"]
    press = rows[2]
    assert press["device"] == "keyboard" and press["t_mono"] == 1234.5
    detail = json.loads(press["detail"])
    assert detail["button"] == "take_over" and detail["device_kind"] == "keyboard"
    assert json.loads(rows[3]["detail"])["button"] == "yes"
    setting = json.loads(rows[1]["detail"])
    assert setting["distribution"] == "normal" and setting["mean_ms"] == 120 and setting["seed"] == 5
    assert json.loads(rows[4]["detail"])["reason"] == "stopped"


def test_force_feedback_absent_is_reported_once(caplog):
    ff = ForceFeedback(ForceFeedbackConfig(), "Logitech G29")
    with caplog.at_level(logging.INFO, logger="app.core.devices.force_feedback"):
        assert ff.open() is False
        for speed in (0, 50, 120):
            ff.set_speed(speed)  # no-op, no error, no more log lines
        ff.close()
    assert len([r for r in caplog.records if "unavailable" in r.message]) == 1
    assert ff.status()["available"] is False and ff.status()["reason"]
    disabled = ForceFeedback(ForceFeedbackConfig(enabled=False), "x")
    assert disabled.open() is False and "disabled" in disabled.reason


def test_centring_strength_scales_with_speed_as_metadrive():
    cfg = ForceFeedbackConfig()
    assert centring_strength(0, cfg) == int(65535 * 30 / 150)
    assert centring_strength(60, cfg) == int(65535 * 90 / 150)
    assert centring_strength(200, cfg) == 65535
    assert centring_strength(-10, cfg) == centring_strength(0, cfg)
