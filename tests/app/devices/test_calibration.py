"""Calibration wizard on recorded wheel readings: axes found, ranges measured, file round trip."""

import pytest

from agsa.errors import ConfigError, UserError
from app.core.devices.calibration import CalibrationStep, CalibrationStore, CalibrationWizard
from app.core.devices.config import wheel_profile
from app.core.devices.mapping import AxisMapper, RawJoystickState


def r(steer=0.02, throttle=1.0, brake=0.8, buttons=(), hats=((0, 0),)):
    # A worn wheel: centre reads 0.02, brake pedal rests at 0.8 (residual), both pedals rest high.
    b = [False] * 10
    for i in buttons:
        b[i] = True
    return RawJoystickState(0.0, (steer, 0.0, throttle, brake), tuple(b), tuple(hats))


def run_wizard(wiz):
    wiz.feed(r())
    wiz.next()  # centre
    for v in (0.3, 0.7, 0.93, 0.92):  # turning to full left: pygame axis goes positive on this wheel
        wiz.feed(r(steer=v))
    wiz.next()
    for v in (-0.5, -0.88):
        wiz.feed(r(steer=v))
    wiz.next()
    wiz.feed(r())
    wiz.next()  # throttle released
    for v in (0.0, -1.0):
        wiz.feed(r(throttle=v))
    wiz.next()
    wiz.feed(r())
    wiz.next()  # brake released
    wiz.feed(r(brake=-1.0))
    wiz.next()


def test_wizard_measures_axes_ranges_and_warns_on_residual_brake():
    wiz = CalibrationWizard("guid-1", "Worn Wheel", buttons=("take_over", "yes", "better"))
    steps, warnings = [], []
    wiz.sig_step.connect(steps.append)
    wiz.sig_warning.connect(lambda code, msg: warnings.append(code))
    assert "full lock" not in wiz.instruction
    run_wizard(wiz)
    assert wiz.step is CalibrationStep.BUTTONS and wiz.current_button == "take_over"
    assert "take_over" in wiz.instruction
    wiz.feed(r(buttons=[0]))  # held as the step began: ignored
    wiz.feed(r())
    wiz.feed(r(buttons=[5]))
    assert wiz.current_button == "yes"
    wiz.feed(r(buttons=[5]))  # still held: not a new press
    wiz.feed(r(hats=((0, 1),)))
    wiz.skip()  # better keeps its default
    assert wiz.step is CalibrationStep.DONE
    cal = wiz.result()
    assert cal.steering_axis == 0 and cal.steering.left == 0.93 and cal.steering.right == -0.88
    assert cal.steering.centre == pytest.approx(0.02)
    assert (cal.throttle_axis, cal.throttle.released, cal.throttle.pressed) == (2, 1.0, -1.0)
    assert (cal.brake_axis, cal.brake.released, cal.brake.pressed) == (3, 0.8, -1.0)
    assert cal.buttons == {"take_over": (5,), "yes": ("hat0:up",)}
    assert warnings == ["pedal_not_at_rest"] and "brake pedal reads +0.80" in cal.warnings[0]
    assert steps[-1] == "done"

    # Applied: the residual brake reads 0, full lock reads +-1, centre 0.
    m = AxisMapper(wheel_profile(), cal)
    assert m.throttle(r()) == 0.0 and m.steering(r()) == 0.0
    assert m.steering(r(steer=0.93)) == 1.0 and m.steering(r(steer=-0.88)) == -1.0
    assert m.throttle(r(brake=-1.0)) == -1.0
    assert "take_over" in m.pressed(r(buttons=[5]))


def test_wizard_rejects_unmoved_controls_and_unfinished_result():
    wiz = CalibrationWizard("g", "n")
    with pytest.raises(UserError, match="no reading"):
        wiz.next()
    wiz.feed(r())
    wiz.next()
    wiz.feed(r(steer=0.05))
    with pytest.raises(UserError, match="no axis moved"):
        wiz.next()
    assert wiz.step is CalibrationStep.LEFT
    wiz.feed(r(steer=0.9))
    wiz.next()
    wiz.feed(r(steer=0.6))  # same side as left
    with pytest.raises(UserError, match="other way"):
        wiz.next()
    with pytest.raises(UserError, match="not finished"):
        wiz.result()
    with pytest.raises(UserError, match="cannot be skipped"):
        wiz.skip()


def test_no_brake_pedal_can_be_skipped_and_store_round_trip(tmp_path):
    wiz = CalibrationWizard("030000006d04/xx", "Wheel", buttons=())
    wiz.feed(r())
    wiz.next()
    wiz.feed(r(steer=0.9))
    wiz.next()
    wiz.feed(r(steer=-0.9))
    wiz.next()
    wiz.feed(r(brake=1.0))
    wiz.next()
    wiz.feed(r(throttle=-1.0, brake=1.0))
    wiz.next()
    wiz.skip()  # no brake pedal
    assert wiz.step is CalibrationStep.DONE
    cal = wiz.result()
    assert cal.brake is None and cal.brake_axis == -1
    store = CalibrationStore(tmp_path / "devices")
    path = store.save(cal)
    assert path.parent == tmp_path / "devices" and "/" not in path.name
    assert store.load(cal.guid, cal.name) == cal
    assert store.load("other", "Other") is None
    path.write_text("{not json")
    with pytest.raises(ConfigError, match="unreadable calibration file"):
        store.load(cal.guid, cal.name)


def test_saved_calibration_is_recorded_as_an_event(tmp_path):
    from app.core.devices.base import DeviceInfo
    from app.core.devices.events import DeviceEventRecorder, ListSink

    wiz = CalibrationWizard("g2", "Pad", buttons=())
    wiz.feed(r())
    wiz.next()
    wiz.feed(r(steer=0.9))
    wiz.next()
    wiz.feed(r(steer=-0.9))
    wiz.next()
    wiz.skip()  # no pedals
    cal = wiz.result()
    path = CalibrationStore(tmp_path).save(cal)
    sink = ListSink()
    ev = DeviceEventRecorder(sink).record_calibration_saved(
        DeviceInfo("joystick", "joystick", "Pad", "g2"), str(path), cal
    )
    assert sink.events == [ev] and ev.payload["steering"]["left"] == 0.9 and ev.payload["throttle"] is None
    assert '"steering_axis": 0' in ev.payload_json()
