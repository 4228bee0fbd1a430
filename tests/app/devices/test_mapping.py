"""Mapping, dead zones, curves and calibration applied to recorded axis samples."""

import pytest

from agsa.errors import ConfigError
from app.core.devices.config import AxisMapping, JoystickConfig, JoystickProfile, from_mapping, wheel_profile
from app.core.devices.mapping import (
    AxisMapper,
    Calibration,
    PedalRange,
    RawJoystickState,
    SteeringRange,
    normalise_bipolar,
    normalise_pedal,
    shape,
)


def raw(*axes, buttons=(), hats=((0, 0),)):
    return RawJoystickState(0.0, tuple(axes), tuple(buttons), tuple(hats))


def test_dead_zone_is_rescaled_without_a_jump():
    m = AxisMapping(dead_zone=0.1)
    assert shape(0.05, m, bipolar=True) == 0.0
    assert shape(-0.1, m, bipolar=True) == 0.0
    assert shape(0.1 + 1e-9, m, bipolar=True) == pytest.approx(0.0, abs=1e-6)
    assert shape(0.55, m, bipolar=True) == pytest.approx(0.5)
    assert shape(-1.0, m, bipolar=True) == -1.0


def test_expo_curve_softens_the_centre_and_keeps_sign_and_ends():
    m = AxisMapping(dead_zone=0.0, curve="expo", exponent=2.0)
    assert shape(0.5, m, bipolar=True) == pytest.approx(0.25)
    assert shape(-0.5, m, bipolar=True) == pytest.approx(-0.25)
    assert shape(1.0, m, bipolar=True) == 1.0
    m3 = AxisMapping(dead_zone=0.2, curve="expo", exponent=3.0, scale=2.0)
    assert shape(0.6, m3, bipolar=True) == pytest.approx(2 * 0.5**3)


def test_bipolar_and_pedal_normalisation_with_asymmetric_calibration():
    # A wheel whose centre reads 0.1 and whose ends are -0.8 (left) and 0.9 (right).
    assert normalise_bipolar(-0.8, left=-0.8, centre=0.1, right=0.9) == pytest.approx(1.0)
    assert normalise_bipolar(-0.35, left=-0.8, centre=0.1, right=0.9) == pytest.approx(0.5)
    assert normalise_bipolar(0.5, left=-0.8, centre=0.1, right=0.9) == pytest.approx(-0.5)
    assert normalise_bipolar(0.1, -0.8, 0.1, 0.9) == 0.0
    # Pedals resting at either end.
    assert normalise_pedal(1.0, released=1.0, pressed=-1.0) == 0.0
    assert normalise_pedal(0.0, released=1.0, pressed=-1.0) == pytest.approx(0.5)
    assert normalise_pedal(-1.0, released=-1.0, pressed=1.0) == 0.0
    assert normalise_pedal(1.5, released=-1.0, pressed=1.0) == 1.0  # clipped


def test_gamepad_profile_on_recorded_samples():
    m = AxisMapper(JoystickProfile())  # steering axis 0; triggers 5 (throttle) / 2 (brake) rest low
    rest = raw(0.0, 0.0, -1.0, 0.0, 0.0, -1.0)
    assert (m.steering(rest), m.throttle(rest)) == (0.0, 0.0)
    right_full_throttle = raw(1.0, 0.0, -1.0, 0.0, 0.0, 1.0)
    assert m.steering(right_full_throttle) == -1.0  # pygame right -> MetaDrive negative
    assert m.throttle(right_full_throttle) == 1.0
    braking = raw(-0.5, 0.0, 0.0, 0.0, 0.0, -1.0)
    assert m.steering(braking) == pytest.approx((0.5 - 0.05) / 0.95)
    assert m.throttle(braking) == pytest.approx(-(0.5 - 0.05) / 0.95)


def test_wheel_pedals_resting_high_and_combined_stick_axis():
    m = AxisMapper(wheel_profile())
    assert m.throttle(raw(0.0, 0.0, 1.0, 1.0)) == 0.0  # both pedals released at +1
    assert m.throttle(raw(0.0, 0.0, -1.0, 1.0)) == 1.0
    assert m.throttle(raw(0.0, 0.0, 1.0, -1.0)) == -1.0
    combined = JoystickProfile(throttle=AxisMapping(axis=1, rest="centre"), brake=AxisMapping(axis=-1))
    mc = AxisMapper(combined)
    assert mc.throttle(raw(0.0, -1.0)) == 1.0  # stick forward (SDL -1) = throttle
    assert mc.throttle(raw(0.0, 1.0)) == -1.0
    assert mc.throttle(raw(0.0, 0.03)) == 0.0  # inside the dead zone


def test_inverted_pedal_and_missing_axis_reads_rest():
    p = JoystickProfile(
        throttle=AxisMapping(axis=1, rest="low", invert=True, dead_zone=0.0), brake=AxisMapping(axis=9)
    )
    m = AxisMapper(p)
    assert m.throttle(raw(0.0, 1.0)) == 0.0
    assert m.throttle(raw(0.0, -1.0)) == 1.0  # axis 9 does not exist: brake reads released


def test_calibration_overrides_nominal_ranges_and_buttons():
    cal = Calibration(
        guid="g",
        name="Wheel",
        steering_axis=1,
        steering=SteeringRange(left=0.7, centre=-0.05, right=-0.8),
        throttle_axis=3,
        throttle=PedalRange(released=0.9, pressed=-1.0),
        brake_axis=2,
        brake=PedalRange(released=-0.85, pressed=1.0),
        buttons={"take_over": (7,)},
    )
    m = AxisMapper(wheel_profile(), cal)
    rest = raw(0.0, -0.05, -0.85, 0.9, buttons=[False] * 8)
    assert m.steering(rest) == 0.0
    assert m.throttle(rest) == 0.0  # residual pedal readings are zero after calibration
    s = raw(0.0, 0.7, -0.85, -0.1, buttons=[False] * 7 + [True])
    assert m.steering(s) == 1.0
    assert m.throttle(s) == pytest.approx((0.5263 - 0.02) / 0.98, abs=1e-3)
    assert "take_over" in m.pressed(s)
    assert "yes" not in m.pressed(s)


def test_buttons_and_hats_map_to_names():
    m = AxisMapper(JoystickProfile())
    s = raw(0.0, buttons=[True, False, False, False, False, True], hats=((0, 1),))
    assert {"yes", "better", "confirm", "take_over"} <= m.pressed(s)
    assert "worse" in m.pressed(raw(0.0, buttons=[False] * 6, hats=((0, -1),)))
    assert m.pressed(raw(0.0, buttons=[False] * 12)) == frozenset()


def test_profiles_load_from_toml_tables_with_field_paths():
    cfg = from_mapping(
        JoystickConfig,
        {
            "select": "G29",
            "profiles": [
                {
                    "name": "lab wheel",
                    "match_guid": "abc",
                    "steering": {"axis": 0, "dead_zone": 0.01},
                    "buttons": {"take_over": [4, "hat0:up"]},
                }
            ],
        },
        "devices.joystick",
    )
    assert cfg.profiles[0].steering.dead_zone == 0.01
    assert cfg.profiles[0].buttons == {"take_over": (4, "hat0:up")}
    with pytest.raises(ConfigError, match=r"devices.joystick.profiles\[0\].steering: dead_zone"):
        from_mapping(JoystickConfig, {"profiles": [{"steering": {"dead_zone": 1.5}}]}, "devices.joystick")
    with pytest.raises(ConfigError, match=r"profiles\[0\].steering.curve must be one of"):
        from_mapping(JoystickConfig, {"profiles": [{"steering": {"curve": "cubic"}}]}, "devices.joystick")
    with pytest.raises(ConfigError, match=r"buttons.take_over: 'hat0:north'"):
        from_mapping(
            JoystickConfig, {"profiles": [{"buttons": {"take_over": ["hat0:north"]}}]}, "devices.joystick"
        )
