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
    """Remote-operation effects injected between the participant's input and its effect (paper §4.2)."""

    distribution: Literal["none", "fixed", "uniform", "normal", "lognormal"] = "none"
    """How each input's delay is drawn; "none" passes input through undelayed."""
    fixed_ms: float = 0.0
    """Delay for "fixed"."""
    low_ms: float = 0.0
    """Lower bound for "uniform"."""
    high_ms: float = 0.0
    """Upper bound for "uniform"."""
    mean_ms: float = 0.0
    """Mean for "normal"; for "lognormal" the mean of the delay itself (not of its log)."""
    std_ms: float = 0.0
    """Standard deviation for "normal" and "lognormal" (of the delay itself)."""
    max_ms: float = 2000.0
    """Every drawn delay is clipped into [0, max_ms] so a tail draw cannot freeze control."""
    speedup: float = 1.0
    """Simulation speed-up factor: control steps run this many times faster than real time."""

    def __post_init__(self) -> None:
        where = "devices.latency"
        for name in ("fixed_ms", "low_ms", "high_ms", "mean_ms", "std_ms", "max_ms"):
            if getattr(self, name) < 0:
                raise ConfigError(f"{where}.{name} must be >= 0, got {getattr(self, name)}")
        if self.distribution == "uniform" and self.high_ms < self.low_ms:
            raise ConfigError(f"{where}.high_ms ({self.high_ms}) must be >= low_ms ({self.low_ms})")
        if self.distribution == "lognormal" and self.mean_ms <= 0:
            raise ConfigError(f"{where}.mean_ms must be > 0 for a lognormal delay, got {self.mean_ms}")
        if not 0.1 <= self.speedup <= 20.0:
            raise ConfigError(f"{where}.speedup must be in [0.1, 20], got {self.speedup}")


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

    A `keys`-style dict field is merged over its default, so a profile can rebind one key.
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
        if isinstance(checked, dict) and f.default_factory is not MISSING:
            default = f.default_factory()
            if isinstance(default, dict):
                checked = {**default, **checked}
        kwargs[key] = checked
    try:
        return cls(**kwargs)
    except TypeError as exc:  # a required field is missing
        raise ConfigError(f"{where}: {exc}") from None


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
