"""Device settings with their defaults in one place (the devices' counterpart of agsa/config.py).

A protocol's `[devices]` table or a device profile TOML is turned into these
frozen dataclasses with `from_mapping`, which rejects unknown keys and wrong
types with the dotted path of the field, so a lab's typo is one clear line.
"""

from __future__ import annotations

import tomllib
import types
import typing
from dataclasses import MISSING, dataclass, field, fields
from pathlib import Path
from typing import Any, Literal, TypeVar

from agsa.errors import ConfigError
from app.core.devices.base import BUTTON_NAMES

T = TypeVar("T")

DRIVE_CONTROLS: frozenset[str] = frozenset({"steer_left", "steer_right", "throttle", "brake"})
"""Keyboard controls that drive; the rest of a key map are button names."""


def _default_keys() -> dict[str, tuple[str, ...]]:
    # WASD as MetaDrive, arrows as an alternative; Space for takeover as MetaDrive's TakeoverPolicy.
    return {
        "steer_left": ("a", "left"),
        "steer_right": ("d", "right"),
        "throttle": ("w", "up"),
        "brake": ("s", "down"),
        "take_over": ("space",),
        "hand_back": ("h",),
        "yes": ("y",),
        "no": ("n",),
        "better": ("1",),
        "same": ("2",),
        "worse": ("3",),
        "pause": ("p", "escape"),
        "confirm": ("return", "enter"),
    }


@dataclass(frozen=True)
class KeyboardConfig:
    """Keyboard feel and key map. Defaults reproduce MetaDrive's KeyboardController per control step."""

    steering_increment: float = 0.04
    """Steering added per step while a steer key is held and the wheel already points that way."""
    steering_increment_reverse: float = 0.25
    """Steering added per step while steering back across the centre (MetaDrive: faster)."""
    steering_decay: float = 0.25
    """Steering moved back toward 0 per step with no steer key held."""
    throttle_increment: float = 0.1
    """Throttle added per step while the throttle key is held."""
    throttle_decay: float = 0.2
    """Throttle removed per step with no pedal key held."""
    brake_increment: float = 0.5
    """Brake added per step while the brake key is held."""
    brake_decay: float = 0.5
    """Brake removed per step with no pedal key held."""
    keys: dict[str, tuple[str, ...]] = field(default_factory=_default_keys)
    """Control or button name -> key names (lower-case Qt key names: "a", "left", "space", "return")."""

    def __post_init__(self) -> None:
        for f in fields(self):
            if f.name != "keys" and not 0.0 < getattr(self, f.name) <= 2.0:
                raise ConfigError(f"devices.keyboard.{f.name} must be in (0, 2], got {getattr(self, f.name)}")
        owner: dict[str, str] = {}
        for control, keys in self.keys.items():
            if control not in DRIVE_CONTROLS | BUTTON_NAMES:
                raise ConfigError(
                    f"devices.keyboard.keys.{control}: unknown control; expected one of "
                    f"{sorted(DRIVE_CONTROLS | BUTTON_NAMES)}"
                )
            for key in keys:
                k = key.lower()
                if k in owner and owner[k] != control:
                    raise ConfigError(
                        f"devices.keyboard.keys.{control}: key '{key}' is already bound to '{owner[k]}'"
                    )
                owner[k] = control


@dataclass(frozen=True)
class LatencyConfig:
    """Remote-operation effects injected between the participant's input and its effect (paper §4.2).

    Field names match the protocol's `[latency]` section, so the session builds it as
    `LatencyConfig(**protocol.latency.model_dump(), speedup=protocol.environment.speedup)`.
    """

    distribution: Literal["none", "constant", "uniform", "normal", "lognormal"] = "none"
    """How each input's delay is drawn; "none" passes input through undelayed."""
    mean_ms: float = 0.0
    """constant: the delay; normal: its mean; lognormal: the mean of the delay itself (not of its log)."""
    std_ms: float = 0.0
    """normal and lognormal: standard deviation of the delay."""
    min_ms: float = 0.0
    """uniform: lower bound; normal/lognormal: draws are truncated below at this value."""
    max_ms: float = 0.0
    """uniform: upper bound; normal/lognormal: truncated above (0 = only the cap_ms limit)."""
    cap_ms: float = 5000.0
    """No delay ever exceeds this, so a tail draw cannot freeze control (the protocol's limit)."""
    speedup: float = 1.0
    """Simulation speed-up factor: control steps run this many times faster than real time."""

    def __post_init__(self) -> None:
        where = "latency"
        for name in ("mean_ms", "std_ms", "min_ms", "max_ms", "cap_ms"):
            if getattr(self, name) < 0:
                raise ConfigError(f"{where}.{name} must be >= 0, got {getattr(self, name)}")
        if self.distribution == "uniform" and self.max_ms < self.min_ms:
            raise ConfigError(f"{where}.max_ms ({self.max_ms}) must be >= min_ms ({self.min_ms})")
        if self.distribution == "lognormal" and self.mean_ms <= 0:
            raise ConfigError(f"{where}.mean_ms must be > 0 for a lognormal delay, got {self.mean_ms}")
        if not 0.0 < self.speedup <= 20.0:
            raise ConfigError(f"environment.speedup must be in (0, 20], got {self.speedup}")

    @property
    def upper_ms(self) -> float:
        """Upper truncation bound actually applied."""
        return min(self.max_ms, self.cap_ms) if self.max_ms > 0 else self.cap_ms


def _check_type(value: Any, hint: Any, where: str) -> Any:
    """Validate (and lightly coerce: int -> float, list -> tuple) one TOML value against a hint."""
    origin = typing.get_origin(hint)
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"{where} must be a number, got {value!r}")
        return float(value)
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where} must be an integer, got {value!r}")
        return value
    if hint is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where} must be true or false, got {value!r}")
        return value
    if hint is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where} must be a string, got {value!r}")
        return value
    if origin is Literal:
        if value not in typing.get_args(hint):
            raise ConfigError(f"{where} must be one of {list(typing.get_args(hint))}, got {value!r}")
        return value
    if origin is tuple:
        if not isinstance(value, list | tuple):
            raise ConfigError(f"{where} must be a list, got {value!r}")
        item = typing.get_args(hint)[0]
        return tuple(_check_type(v, item, f"{where}[{i}]") for i, v in enumerate(value))
    if origin is dict:
        if not isinstance(value, dict):
            raise ConfigError(f"{where} must be a table, got {value!r}")
        _, vt = typing.get_args(hint)
        return {str(k): _check_type(v, vt, f"{where}.{k}") for k, v in value.items()}
    if origin in (typing.Union, types.UnionType):
        errors = []
        for alt in typing.get_args(hint):
            if alt is type(None):
                if value is None:
                    return None
                continue
            try:
                return _check_type(value, alt, where)
            except ConfigError as exc:
                errors.append(str(exc))
        raise ConfigError(errors[0] if errors else f"{where}: invalid value {value!r}")
    if isinstance(hint, type) and hasattr(hint, "__dataclass_fields__"):
        return from_mapping(hint, value, where)
    return value


def from_mapping(cls: type[T], data: Any, where: str) -> T:
    """Build the dataclass `cls` from a TOML table; unknown keys and bad types name `where.field`.

    The keyboard's `keys` table is merged over its default, so a profile can rebind one key;
    every other table replaces its default.
    """
    if not isinstance(data, dict):
        raise ConfigError(f"{where} must be a table, got {data!r}")
    hints = typing.get_type_hints(cls)
    known = {f.name: f for f in fields(cls)}  # type: ignore[arg-type]
    kwargs: dict[str, Any] = {}
    for key, value in data.items():
        if key not in known:
            raise ConfigError(f"{where}.{key}: unknown setting; expected one of {sorted(known)}")
        checked = _check_type(value, hints[key], f"{where}.{key}")
        f = known[key]
        if key == "keys" and isinstance(checked, dict) and f.default_factory is not MISSING:
            default = f.default_factory()
            if isinstance(default, dict):
                checked = {**default, **checked}
        kwargs[key] = checked
    try:
        return cls(**kwargs)
    except TypeError as exc:  # a required field is missing
        raise ConfigError(f"{where}: {exc}") from None
    except ConfigError as exc:  # a range check in __post_init__: make sure the path is in front
        msg = str(exc)
        raise ConfigError(msg if msg.startswith(where) else f"{where}: {msg}") from None


def load_toml(path: str | Path) -> dict[str, Any]:
    """Read a TOML file; a missing or malformed file is a ConfigError naming it."""
    p = Path(path)
    try:
        with p.open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError(f"device file not found: {p}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{p}: invalid TOML: {exc}") from None


# -- joystick / USB wheel ---------------------------------------------------------------------------
@dataclass(frozen=True)
class AxisMapping:
    """How one raw pygame axis becomes steering or a pedal."""

    axis: int = -1
    """pygame axis index; -1 = not used."""
    invert: bool = False
    """Flip the direction. Uncalibrated, a bipolar axis maps pygame's -1 (left / stick forward) to
    +1 (MetaDrive: steer left / throttle), as MetaDrive's `-get_axis(0)`; invert devices that differ."""
    dead_zone: float = 0.05
    """Fraction of the range around the centre (steering) or the rest end (pedal) read as 0;
    the rest of the range is rescaled so the output does not jump (MetaDrive's Xbox path: 0.05)."""
    curve: Literal["linear", "expo"] = "linear"
    """Response curve after the dead zone: linear, or sign(v)*|v|**exponent."""
    exponent: float = 2.0
    """Exponent of the "expo" curve (> 1 softens the centre)."""
    rest: Literal["centre", "low", "high"] = "centre"
    """Where the axis rests: centre (stick, wheel, combined pedal axis) or at the low (-1) or
    high (+1) end (pedals differ between vendors)."""
    scale: float = 1.0
    """Gain applied last, before clipping to [-1, 1]."""

    def __post_init__(self) -> None:
        if not 0.0 <= self.dead_zone < 0.9:
            raise ConfigError(f"dead_zone must be in [0, 0.9), got {self.dead_zone}")
        if not 0.1 <= self.exponent <= 10.0:
            raise ConfigError(f"exponent must be in [0.1, 10], got {self.exponent}")


@dataclass(frozen=True)
class JoystickProfile:
    """Mapping for one device model, matched by SDL GUID or by a name substring."""

    name: str = "generic gamepad"
    """Label of the profile (recorded with the device events)."""
    match_guid: str = ""
    """SDL GUID this profile is for; an exact match beats a name match."""
    match_name: str = ""
    """Case-insensitive substring of the device name (e.g. "G29")."""
    steering: AxisMapping = field(default_factory=lambda: AxisMapping(axis=0))
    """Steering axis (default: left stick X)."""
    throttle: AxisMapping = field(default_factory=lambda: AxisMapping(axis=5, rest="low"))
    """Throttle pedal/trigger; with rest="centre" and no brake axis it is a combined throttle/brake axis."""
    brake: AxisMapping = field(default_factory=lambda: AxisMapping(axis=2, rest="low"))
    """Brake pedal/trigger; axis -1 when the throttle axis also brakes."""
    buttons: dict[str, tuple[int | str, ...]] = field(
        default_factory=lambda: {
            # Xbox layout under SDL: A0 B1 X2 Y3 LB4 RB5 Back6 Start7. A button may carry several
            # names; prompts are modal, so "yes" and "better" on A do not collide.
            "take_over": (4, 5),
            "hand_back": (3,),
            "yes": (0,),
            "no": (1,),
            "better": (0, "hat0:up"),
            "same": (2, "hat0:left", "hat0:right"),
            "worse": (1, "hat0:down"),
            "pause": (7,),
            "confirm": (0,),
        }
    )
    """Button name -> pygame button indices or hat directions ("hat0:up|down|left|right")."""

    def __post_init__(self) -> None:
        for name, items in self.buttons.items():
            if name not in BUTTON_NAMES:
                raise ConfigError(f"buttons.{name}: unknown button; expected one of {sorted(BUTTON_NAMES)}")
            for item in items:
                if isinstance(item, str) and not _is_hat_spec(item):
                    raise ConfigError(
                        f"buttons.{name}: '{item}' is neither a button index nor 'hatN:up|down|left|right'"
                    )


def _is_hat_spec(spec: str) -> bool:
    head, _, direction = spec.partition(":")
    return head.startswith("hat") and head[3:].isdigit() and direction in ("up", "down", "left", "right")


def wheel_profile() -> JoystickProfile:
    """Built-in profile for pedal wheels (Logitech G29/G920 layout as MetaDrive reads it)."""
    return JoystickProfile(
        name="generic wheel",
        match_name="wheel",
        steering=AxisMapping(axis=0, dead_zone=0.0),
        # Logitech pedals read +1 released and -1 pressed (MetaDrive: -get_axis(2) + get_axis(3)).
        throttle=AxisMapping(axis=2, rest="high", dead_zone=0.02),
        brake=AxisMapping(axis=3, rest="high", dead_zone=0.02),
        buttons={
            "take_over": (4, 5),
            "yes": (0,),
            "no": (1,),
            "better": ("hat0:up",),
            "same": ("hat0:left", "hat0:right"),
            "worse": ("hat0:down",),
            "pause": (9,),
            "confirm": (0,),
            "hand_back": (3,),
        },
    )


@dataclass(frozen=True)
class JoystickConfig:
    """Which pygame joystick to use and how to map it."""

    select: str = ""
    """GUID or case-insensitive name substring of the device to use; empty = the first one found."""
    profiles: tuple[JoystickProfile, ...] = ()
    """Lab profiles, tried before the built-in wheel and gamepad profiles."""
    calibration_dir: str = "data/devices"
    """Folder of per-device calibration files written by the calibration wizard."""
    pedal_rest_tolerance: float = 0.05
    """A pedal reading above this (mapped, 0..1) when it should rest triggers a warning."""


# -- CAN-bus wheel ----------------------------------------------------------------------------------
CAN_TARGETS: frozenset[str] = frozenset({"steering", "throttle", "brake", "throttle_brake"})
"""Drive targets of a CAN field; any button name is also a valid target."""


@dataclass(frozen=True)
class CanField:
    """One signal in a CAN frame: bytes [byte_offset, byte_offset+byte_length) of frames with arbitration_id."""

    target: str
    """"steering", "throttle", "brake", "throttle_brake" (signed, brake < 0) or a button name."""
    arbitration_id: int
    """CAN arbitration ID of the frame carrying the field."""
    byte_offset: int = 0
    """First byte of the field in the data."""
    byte_length: int = 1
    """Number of bytes (1-8)."""
    byte_order: Literal["little", "big"] = "little"
    """Endianness of the multi-byte field."""
    signed: bool = False
    """Two's complement signed integer."""
    scale: float = 1.0
    """Physical value = raw * scale + value_offset (steering/pedals are then clipped to their range)."""
    value_offset: float = 0.0
    """Added after scaling."""
    bit: int = -1
    """Buttons: test this bit of the raw integer (0 = least significant); -1 = pressed when value != 0."""

    def __post_init__(self) -> None:
        if self.target not in CAN_TARGETS | BUTTON_NAMES:
            raise ConfigError(f"target '{self.target}' is not one of {sorted(CAN_TARGETS | BUTTON_NAMES)}")
        if not 0 <= self.arbitration_id <= 0x1FFFFFFF:
            raise ConfigError(f"arbitration_id must be a 29-bit CAN ID, got {self.arbitration_id}")
        if not 1 <= self.byte_length <= 8 or not 0 <= self.byte_offset <= 63:
            raise ConfigError(f"byte_offset/byte_length out of range: {self.byte_offset}/{self.byte_length}")
        if self.bit >= 8 * self.byte_length:
            raise ConfigError(f"bit {self.bit} lies outside a {self.byte_length}-byte field")


def _default_can_fields() -> tuple[CanField, ...]:
    # A simple wheel protocol (also what the tests and the benchmark send):
    # 0x100: int16 LE steering (+32767 = full left), uint8 throttle, uint8 brake; 0x101: button bits.
    return (
        CanField("steering", 0x100, 0, 2, "little", True, 1 / 32767),
        CanField("throttle", 0x100, 2, 1, scale=1 / 255),
        CanField("brake", 0x100, 3, 1, scale=1 / 255),
        CanField("take_over", 0x101, 0, 1, bit=0),
        CanField("hand_back", 0x101, 0, 1, bit=1),
        CanField("yes", 0x101, 0, 1, bit=2),
        CanField("no", 0x101, 0, 1, bit=3),
        CanField("better", 0x101, 0, 1, bit=4),
        CanField("same", 0x101, 0, 1, bit=5),
        CanField("worse", 0x101, 0, 1, bit=6),
        CanField("pause", 0x101, 0, 1, bit=7),
    )


@dataclass(frozen=True)
class CanWheelConfig:
    """python-can bus settings and the frame-to-control mapping."""

    interface: str = "virtual"
    """python-can interface: socketcan, virtual, slcan, serial, pcan, kvaser ..."""
    channel: str = "vcan0"
    """Channel of the interface (e.g. can0, /dev/ttyACM0, or a virtual bus name)."""
    bitrate: int = 0
    """Bus bitrate in bit/s; 0 leaves it to the interface (socketcan sets it with `ip link`)."""
    name: str = "CAN wheel"
    """Name recorded with the device events."""
    stale_timeout_s: float = 0.5
    """No valid frame for this long = the wheel is treated as unplugged."""
    reopen_interval_s: float = 1.0
    """After a bus error, try to reopen the bus this often."""
    fields: tuple[CanField, ...] = field(default_factory=_default_can_fields)
    """The mapping; may also come from a TOML file (`load_can_mapping`)."""

    def __post_init__(self) -> None:
        if self.stale_timeout_s <= 0:
            raise ConfigError(f"devices.can.stale_timeout_s must be > 0, got {self.stale_timeout_s}")


# -- hot-plug, force feedback, and the whole [devices] table ------------------------------------------
@dataclass(frozen=True)
class ForceFeedbackConfig:
    """Centring force through evdev (Linux), scaled by speed as MetaDrive's wheel controller does."""

    enabled: bool = True
    """Try force feedback when the platform supports it; absence is reported once, never an error."""
    device_name: str = ""
    """Case-insensitive substring of the evdev device name; empty = the joystick's name."""
    speed_offset_kmh: float = 30.0
    """Centring strength = (speed + offset) / (full + offset) of the maximum (MetaDrive: 30)."""
    speed_full_kmh: float = 120.0
    """Speed at which the centring force is at its maximum (MetaDrive: 120)."""


@dataclass(frozen=True)
class DevicesConfig:
    """The `[devices]` table of a protocol."""

    kind: Literal["keyboard", "joystick", "can"] = "keyboard"
    """Which input device participants drive with."""
    resume_countdown_s: float = 3.0
    """After a lost device comes back, the session resumes after this countdown."""
    keyboard: KeyboardConfig = field(default_factory=KeyboardConfig)
    joystick: JoystickConfig = field(default_factory=JoystickConfig)
    can: CanWheelConfig = field(default_factory=CanWheelConfig)
    latency: LatencyConfig = field(default_factory=LatencyConfig)
    force_feedback: ForceFeedbackConfig = field(default_factory=ForceFeedbackConfig)
