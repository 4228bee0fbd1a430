"""From raw joystick axes and buttons to steering, throttle and button names.

Pure functions over recorded axis samples, so mapping, dead zones, curves and
calibration are tested without a device. The order for every axis is:
normalise with the calibrated (or nominal) end points -> dead zone (rescaled, so
the output does not jump at its edge) -> response curve -> gain -> clip.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from app.core.devices.base import clamp
from app.core.devices.config import AxisMapping, JoystickProfile


@dataclass(frozen=True, slots=True)
class RawJoystickState:
    """One reading of a pygame joystick, before any mapping."""

    t_mono: float
    """time.monotonic() of the reading."""
    axes: tuple[float, ...]
    """pygame axis values, nominally in [-1, 1]."""
    buttons: tuple[bool, ...] = ()
    """pygame button states."""
    hats: tuple[tuple[int, int], ...] = ()
    """pygame hat positions (x, y), each in {-1, 0, 1}."""


@dataclass(frozen=True)
class SteeringRange:
    """Raw steering values at full left lock, centre and full right lock (from calibration)."""

    left: float
    centre: float
    right: float


@dataclass(frozen=True)
class PedalRange:
    """Raw pedal values released and fully pressed (from calibration)."""

    released: float
    pressed: float


@dataclass(frozen=True)
class Calibration:
    """What the calibration wizard measured for one device; overrides the profile's nominal ranges."""

    guid: str
    name: str
    steering_axis: int
    steering: SteeringRange
    throttle_axis: int = -1
    throttle: PedalRange | None = None
    brake_axis: int = -1
    brake: PedalRange | None = None
    buttons: dict[str, tuple[int | str, ...]] = field(default_factory=dict)
    """Button assignment from the wizard; names not assigned keep the profile's mapping."""
    created_utc: str = ""
    warnings: tuple[str, ...] = ()


def shape(v: float, m: AxisMapping, bipolar: bool) -> float:
    """Dead zone, curve and gain on a normalised value (bipolar in [-1, 1], pedal in [0, 1])."""
    if bipolar:
        v = clamp(v)
    else:
        v = clamp(v, 0.0, 1.0)
    mag = abs(v)
    if mag <= m.dead_zone:
        return 0.0
    # Rescale the live range so the output starts at 0 at the dead-zone edge (no jump).
    mag = (mag - m.dead_zone) / (1.0 - m.dead_zone)
    if m.curve == "expo":
        mag = mag**m.exponent
    out = math.copysign(mag, v) * m.scale
    return clamp(out) if bipolar else clamp(out, 0.0, 1.0)


def normalise_bipolar(raw: float, left: float, centre: float, right: float) -> float:
    """Map raw to [-1, 1] with `left` -> +1 (MetaDrive: positive steers left), `right` -> -1."""
    d = raw - centre
    toward_left = (d > 0) == (left - centre > 0)
    span = (left if toward_left else right) - centre
    if span == 0.0 or d == 0.0:
        return 0.0
    value = d / span
    return value if toward_left else -value


def normalise_pedal(raw: float, released: float, pressed: float) -> float:
    """Map raw to [0, 1] with `released` -> 0 and `pressed` -> 1, whichever end a pedal rests at."""
    span = pressed - released
    if span == 0.0:
        return 0.0
    return clamp((raw - released) / span, 0.0, 1.0)


def nominal_steering(m: AxisMapping) -> SteeringRange:
    """End points of an uncalibrated bipolar axis: pygame's -1 is left unless inverted."""
    return SteeringRange(left=1.0, centre=0.0, right=-1.0) if m.invert else SteeringRange(-1.0, 0.0, 1.0)


def nominal_pedal(m: AxisMapping) -> PedalRange:
    """End points of an uncalibrated pedal from where it rests (and the inversion flag)."""
    released, pressed = (1.0, -1.0) if m.rest == "high" else (-1.0, 1.0)
    return PedalRange(pressed, released) if m.invert else PedalRange(released, pressed)


def _axis(raw: RawJoystickState, index: int) -> float | None:
    return raw.axes[index] if 0 <= index < len(raw.axes) else None


class AxisMapper:
    """A profile with its calibration applied: raw state -> (steering, throttle, buttons)."""

    def __init__(self, profile: JoystickProfile, calibration: Calibration | None = None) -> None:
        self.profile = profile
        self.calibration = calibration
        p, c = profile, calibration
        self.steer_axis = c.steering_axis if c else p.steering.axis
        self.steer_range = c.steering if c else nominal_steering(p.steering)
        self.throttle_axis = c.throttle_axis if c and c.throttle else p.throttle.axis
        self.brake_axis = c.brake_axis if c and c.throttle else p.brake.axis
        # A throttle axis resting at the centre with no brake axis is a combined throttle/brake axis.
        self.combined = p.throttle.rest == "centre" and self.brake_axis < 0 and not (c and c.throttle)
        self.throttle_range = (c.throttle if c and c.throttle else None) or nominal_pedal(p.throttle)
        self.brake_range = (c.brake if c and c.brake else None) or nominal_pedal(p.brake)
        self.buttons = {**p.buttons, **(c.buttons if c else {})}

    def used_axes(self) -> list[int]:
        """Axis indices this mapping reads (to warn when the device has fewer)."""
        return [a for a in (self.steer_axis, self.throttle_axis, self.brake_axis) if a >= 0]

    def steering(self, raw: RawJoystickState) -> float:
        v = _axis(raw, self.steer_axis)
        if v is None:
            return 0.0
        r = self.steer_range
        return shape(normalise_bipolar(v, r.left, r.centre, r.right), self.profile.steering, bipolar=True)

    def pedals(self, raw: RawJoystickState) -> tuple[float, float]:
        """(throttle 0..1, brake 0..1); a combined axis gives its negative part as brake."""
        p = self.profile
        t = _axis(raw, self.throttle_axis)
        if self.combined:
            if t is None:
                return 0.0, 0.0
            rng = nominal_steering(p.throttle)
            # The nominal bipolar map sends pygame's -1 to +1; a stick pushed forward reads -1 in SDL.
            v = shape(normalise_bipolar(t, rng.left, rng.centre, rng.right), p.throttle, bipolar=True)
            return max(v, 0.0), max(-v, 0.0)
        throttle = 0.0
        if t is not None:
            tr = self.throttle_range
            throttle = shape(normalise_pedal(t, tr.released, tr.pressed), p.throttle, bipolar=False)
        b = _axis(raw, self.brake_axis)
        brake = 0.0
        if b is not None:
            br = self.brake_range
            brake = shape(normalise_pedal(b, br.released, br.pressed), p.brake, bipolar=False)
        return throttle, brake

    def throttle(self, raw: RawJoystickState) -> float:
        t, b = self.pedals(raw)
        return clamp(t - b)

    def names_for(self, item: int | str) -> list[str]:
        """Button names mapped to one button index or hat spec."""
        return [name for name, items in self.buttons.items() if item in items]

    def pressed(self, raw: RawJoystickState) -> frozenset[str]:
        """Button names whose button or hat direction is active."""
        names: set[str] = set()
        for name, items in self.buttons.items():
            if any(_item_active(raw, item) for item in items):
                names.add(name)
        return frozenset(names)


def _item_active(raw: RawJoystickState, item: int | str) -> bool:
    if isinstance(item, int):
        return 0 <= item < len(raw.buttons) and bool(raw.buttons[item])
    head, _, direction = item.partition(":")
    index = int(head[3:])
    if index >= len(raw.hats):
        return False
    x, y = raw.hats[index]
    return {"up": y == 1, "down": y == -1, "left": x == -1, "right": x == 1}[direction]
