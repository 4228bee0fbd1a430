"""Joystick device over recorded samples: profiles, calibration files, hot-plug pause/resume, pygame."""

import pytest

from app.core.devices.base import ConnectionState
from app.core.devices.calibration import CalibrationStore
from app.core.devices.config import AxisMapping, JoystickConfig, JoystickProfile
from app.core.devices.events import DeviceEventRecorder, ListSink
from app.core.devices.joystick import JoystickDevice, PygameBackend, ReplayBackend, match_profile
from app.core.devices.mapping import Calibration, PedalRange, SteeringRange
from app.core.devices.monitor import DeviceMonitor, MonitorStatus

G29 = "030000006d0400004fc2000011010000"
REST = (0.0, 0.0, -1.0, 0.0, 0.0, -1.0)  # a gamepad at rest: triggers at -1


class Clock:
    def __init__(self):
        self.t = 50.0

    def __call__(self):
        return self.t


@pytest.fixture
def rig(tmp_path):
    clock = Clock()
    backend = ReplayBackend(clock)
    dev = JoystickDevice(JoystickConfig(calibration_dir=str(tmp_path)), backend, clock=clock)
    return clock, backend, dev


def test_profile_matching_by_guid_then_name_then_builtin():
    lab = (JoystickProfile(name="by name", match_name="g29"), JoystickProfile(name="by guid", match_guid=G29))
    assert match_profile(lab, G29, "Logitech G29 Driving Force").name == "by guid"
    assert match_profile(lab, "x", "Logitech G29 Driving Force").name == "by name"
    assert match_profile((), "x", "Thrustmaster T300RS Racing Wheel").name == "generic wheel"
    assert match_profile((), "x", "Xbox 360 Controller").name == "generic gamepad"


def test_recorded_samples_map_and_buttons_emit_once(rig):
    clock, backend, dev = rig
    iid = backend.plug("pad-guid", "Xbox 360 Controller")
    presses = []
    dev.sig_button.connect(lambda name, t: presses.append((name, t)))
    dev.start()
    assert dev.connected and dev.info.guid == "pad-guid"
    backend.set_state(iid, (-1.0, 0.0, -1.0, 0.0, 0.0, 1.0))  # full left, full throttle
    s = dev.poll()
    assert (s.steering, s.throttle) == (1.0, 1.0)
    clock.t = 51.0
    backend.set_state(iid, (0.0, 0.0, -1.0, 0.0, 0.0, -1.0), buttons=(False, False, False, False, True))
    s = dev.poll()
    assert "take_over" in s.buttons and s.t_mono == 51.0
    dev.poll()
    assert presses == [("take_over", 51.0)]


def test_pedal_not_at_rest_warns_on_connect(rig):
    clock, backend, dev = rig
    iid = backend.plug(G29, "Logitech G29 Driving Force Racing Wheel")
    backend.set_state(iid, (0.0, 0.0, 1.0, 0.6))  # brake rests at 0.6 instead of +1
    warnings = []
    dev.sig_warning.connect(lambda d, code, msg: warnings.append(code))
    dev.start()
    dev.poll()
    dev.poll()
    assert warnings == ["pedal_not_at_rest"]


def test_saved_calibration_is_used_and_recorded(rig, tmp_path):
    clock, backend, dev = rig
    CalibrationStore(tmp_path).save(
        Calibration(
            guid=G29,
            name="G29",
            steering_axis=0,
            steering=SteeringRange(0.8, 0.0, -0.8),
            throttle_axis=2,
            throttle=PedalRange(0.95, -1.0),
            brake_axis=3,
            brake=PedalRange(1.0, -1.0),
        )
    )
    sink = ListSink()
    DeviceEventRecorder(sink, clock=clock).attach(dev)
    iid = backend.plug(G29, "Logitech G29 Driving Force Racing Wheel")
    backend.set_state(iid, (0.8, 0.0, 0.95, 1.0))
    dev.start()
    s = dev.poll()
    assert s.steering == 1.0 and s.throttle == 0.0
    assert sink.kinds() == ["connected", "calibration_used"]
    assert sink.events[1].payload["file"].endswith(".json")
    assert sink.events[0].payload["profile"] == "generic wheel"


def test_hot_plug_pauses_and_resumes_after_countdown(rig):
    clock, backend, dev = rig
    iid = backend.plug("pad", "Gamepad", axes=REST)
    sink = ListSink()
    rec = DeviceEventRecorder(sink, clock=clock)
    rec.attach(dev)
    dev.start()
    mon = DeviceMonitor(dev, countdown_s=3.0, clock=clock)
    rec.attach_monitor(mon)
    backend.set_state(iid, (0.0, 0.0, -1.0, 0.0, 0.0, 1.0))
    assert dev.poll().throttle == 1.0 and not mon.paused

    backend.unplug(iid)
    clock.t += 0.1
    s = dev.poll()
    assert (s.throttle, s.steering) == (0.0, 0.0)  # a lost device reads hands-off
    assert mon.paused and mon.status is MonitorStatus.LOST
    clock.t += 5.0
    assert mon.tick() is MonitorStatus.LOST  # nothing plugged: stays paused

    iid2 = backend.plug("pad", "Gamepad", axes=REST)
    mon.tick()  # the monitor polls while paused and sees it come back
    assert mon.status is MonitorStatus.COUNTDOWN and mon.remaining_s() == pytest.approx(3.0)
    clock.t += 1.0
    backend.unplug(iid2)  # drops again during the countdown: back to lost
    mon.tick()
    assert mon.status is MonitorStatus.LOST
    backend.plug("pad", "Gamepad", axes=REST)
    mon.tick()
    clock.t += 2.9
    assert mon.tick() is MonitorStatus.COUNTDOWN
    clock.t += 0.2
    assert mon.tick() is MonitorStatus.OK and not mon.paused
    kinds = sink.kinds()
    assert kinds == [
        "connected",
        "disconnected",
        "device_lost",
        "connected",
        "device_restored",
        "disconnected",
        "device_lost",
        "connected",
        "device_restored",
        "resumed",
    ]
    assert sink.events[1].payload["reason"] == "unplugged"
    assert sink.events[1].payload["profile"] == "generic gamepad"
    assert all(e.utc.endswith("+00:00") for e in sink.events)
    dev.stop()
    assert dev.state is ConnectionState.STOPPED and not mon.paused  # stopping is not a loss


def test_select_waits_for_the_chosen_device(rig):
    clock, backend, _ = rig
    dev = JoystickDevice(JoystickConfig(select="G29"), backend, clock=clock)
    backend.plug("pad", "Xbox 360 Controller")
    dev.start()
    assert dev.state is ConnectionState.DISCONNECTED
    backend.plug(G29, "Logitech G29 Driving Force Racing Wheel")
    dev.poll()
    assert dev.connected and dev.info.guid == G29


def test_axis_missing_warning():
    clock = Clock()
    backend = ReplayBackend(clock)
    prof = JoystickProfile(name="x", match_name="tiny", throttle=AxisMapping(axis=7, rest="low"))
    dev = JoystickDevice(JoystickConfig(profiles=(prof,)), backend, clock=clock)
    warnings = []
    dev.sig_warning.connect(lambda d, code, msg: warnings.append(code))
    backend.plug("t", "tiny stick", num_axes=2)
    dev.start()
    assert warnings[0] == "axis_missing"


def test_real_pygame_backend_without_a_window(monkeypatch, tmp_path):
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    backend = PygameBackend()
    dev = JoystickDevice(JoystickConfig(calibration_dir=str(tmp_path)), backend)
    dev.start()
    try:
        # No joystick exists on this machine: the device waits, polls cleanly, reads neutral.
        assert backend.devices() == [] or dev.connected
        for _ in range(3):
            s = dev.poll()
        if not dev.connected:
            assert s.action == (0.0, 0.0) and dev.state is ConnectionState.DISCONNECTED
    finally:
        dev.stop()


def test_a_button_tap_between_polls_is_not_lost(rig):
    clock, backend, dev = rig
    iid = backend.plug("pad", "Xbox 360 Controller", axes=REST)
    presses = []
    dev.sig_button.connect(lambda name, t: presses.append((name, t)))
    dev.start()
    dev.poll()
    clock.t = 60.03
    backend.tap(iid, 5)  # RB pressed and released again before the next control step
    clock.t = 60.1
    s = dev.poll()
    assert "take_over" in s.buttons and presses == [("take_over", 60.03)]
    assert "take_over" not in dev.poll().buttons
    assert presses == [("take_over", 60.03)]


def test_damaged_calibration_file_warns_and_drives_uncalibrated(rig, tmp_path):
    clock, backend, dev = rig
    CalibrationStore(tmp_path).path_for("pad", "Pad").write_text("{broken")
    warnings = []
    dev.sig_warning.connect(lambda d, code, msg: warnings.append((code, msg)))
    iid = backend.plug("pad", "Pad", axes=REST)
    dev.start()
    assert dev.connected and warnings[0][0] == "calibration_unreadable" and "recalibrate" in warnings[0][1]
    backend.set_state(iid, (-1.0, 0.0, -1.0, 0.0, 0.0, -1.0))
    assert dev.poll().steering == 1.0  # the profile's nominal mapping
