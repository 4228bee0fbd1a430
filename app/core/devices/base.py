"""The one input interface every device implements.

A device produces `InputSample`s: steering and throttle/brake in [-1, 1] plus the
set of named buttons held, stamped on the monotonic clock. The session and the
takeover flow see only this interface and the three signals below; they never
know whether a keyboard, a pygame wheel or a CAN wheel is behind it.

Sign conventions follow MetaDrive's action space, so a sample is an action as is:
steering > 0 turns left, throttle > 0 accelerates, throttle < 0 brakes.

Threading: signals are emitted only from `start()`, `stop()` and `poll()` (and,
for the keyboard, from the key-event methods), i.e. on the caller's thread.
Devices that read on a background thread (CAN) hand data over under a lock and
emit on the next `poll()`, so a Qt slot connected to a signal runs where the
session polls.
"""

from __future__ import annotations

import logging
import time
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any

from psygnal import Signal

log = logging.getLogger(__name__)

Clock = Callable[[], float]
"""A monotonic clock in seconds; `time.monotonic` unless a test injects one."""


class Button(StrEnum):
    """Named buttons every device can map. The takeover flow uses only these names."""

    TAKE_OVER = "take_over"
    HAND_BACK = "hand_back"
    YES = "yes"
    NO = "no"
    BETTER = "better"
    SAME = "same"
    WORSE = "worse"
    PAUSE = "pause"
    CONFIRM = "confirm"


BUTTON_NAMES: frozenset[str] = frozenset(b.value for b in Button)
"""All valid button names (strings, as stored in samples and the database)."""


class ConnectionState(StrEnum):
    """Where a device is in its life: not started, delivering samples, or lost."""

    STOPPED = "stopped"
    CONNECTED = "connected"
    DISCONNECTED = "disconnected"


@dataclass(frozen=True, slots=True)
class InputSample:
    """One reading of a device, already mapped and calibrated."""

    t_mono: float
    """time.monotonic() seconds when the reading was taken (frame received, axis polled, key event)."""
    steering: float
    """[-1, 1]; > 0 steers left (MetaDrive convention)."""
    throttle: float
    """[-1, 1]; > 0 throttle, < 0 brake."""
    buttons: frozenset[str] = field(default_factory=frozenset)
    """Names from BUTTON_NAMES held (or tapped since the previous poll) at this reading."""

    @property
    def action(self) -> tuple[float, float]:
        """The (steering, throttle) pair MetaDrive takes as an action."""
        return (self.steering, self.throttle)

    @staticmethod
    def neutral(t_mono: float) -> InputSample:
        """Hands off: no steering, no throttle, no buttons (what a lost device reads)."""
        return InputSample(t_mono, 0.0, 0.0, frozenset())


@dataclass(frozen=True, slots=True)
class DeviceInfo:
    """Identity of a device as written with every device event."""

    kind: str
    """"keyboard", "joystick" or "can"."""
    device_id: str
    """Stable identifier within the session (e.g. "keyboard", "joystick:<guid>", "can:virtual:vcan0")."""
    name: str
    """Human-readable name reported by the device or the configuration."""
    guid: str = ""
    """SDL GUID for joysticks; empty for other kinds."""


def clamp(value: float, low: float = -1.0, high: float = 1.0) -> float:
    """Clip a value into [low, high]; NaN becomes 0 so a broken reading cannot steer."""
    if value != value:  # NaN: a garbled CAN field or a bad driver reading
        return 0.0
    return low if value < low else high if value > high else value


class InputDevice(ABC):
    """Base of all input devices: connection state, latest sample, button edges."""

    sig_connected = Signal(str)
    """Emitted when the device becomes available. Args: device_id."""
    sig_disconnected = Signal(str, str)
    """Emitted when a started device stops delivering. Args: device_id, reason
    ("unplugged", "stale", "stopped", "error: ...")."""
    sig_button = Signal(str, float)
    """Emitted on each button press edge. Args: button name (BUTTON_NAMES), t_mono of the press."""
    sig_warning = Signal(str, str, str)
    """Emitted once per problem the operator should see (e.g. a pedal not at rest). Args:
    device_id, code (e.g. "pedal_not_at_rest"), message."""

    kind: str = "device"

    def __init__(self, device_id: str, name: str, guid: str = "", clock: Clock = time.monotonic) -> None:
        self._info = DeviceInfo(self.kind, device_id, name, guid)
        self._clock = clock
        self._state = ConnectionState.STOPPED
        self._latest = InputSample.neutral(clock())
        self._held: frozenset[str] = frozenset()

    # -- public interface ---------------------------------------------------------------------
    @property
    def info(self) -> DeviceInfo:
        """Kind, id, name and GUID of this device."""
        return self._info

    @property
    def device_id(self) -> str:
        return self._info.device_id

    @property
    def state(self) -> ConnectionState:
        return self._state

    @property
    def connected(self) -> bool:
        return self._state is ConnectionState.CONNECTED

    def start(self) -> None:
        """Open the device. Emits sig_connected if it is there; a missing device stays DISCONNECTED."""
        self._open()

    def stop(self) -> None:
        """Close the device and release its resources; safe to call twice."""
        self._close()
        self._set_state(ConnectionState.STOPPED, "stopped")

    @abstractmethod
    def poll(self) -> InputSample:
        """Read the device now (one control step) and return the mapped sample.

        A device that is not connected returns a neutral sample stamped now.
        """

    def describe(self) -> dict[str, Any]:
        """Extra facts for the 'connected' device event (profile, calibration file ...)."""
        return {}

    def latest(self) -> InputSample:
        """The most recent sample returned by poll(), without reading the device."""
        return self._latest

    # -- for subclasses -----------------------------------------------------------------------
    def _open(self) -> None:
        """Acquire the device; default: always present."""
        self._set_state(ConnectionState.CONNECTED)

    def _close(self) -> None:
        """Release the device; default: nothing to release."""
        return None

    def _set_state(self, new: ConnectionState, reason: str = "") -> None:
        """Change connection state and emit the matching signal on a real transition."""
        old = self._state
        if new is old:
            return
        self._state = new
        # Every change is logged (the study database gets it too, through the event recorder).
        log.info("%s %s: %s -> %s %s", self.kind, self.device_id, old.value, new.value, reason)
        if new is ConnectionState.CONNECTED:
            self.sig_connected.emit(self.device_id)
        elif old is ConnectionState.CONNECTED:
            # Held buttons are forgotten so a reconnect does not replay stale presses.
            self._held = frozenset()
            self.sig_disconnected.emit(self.device_id, reason or new.value)

    def _publish(
        self,
        steering: float,
        throttle: float,
        buttons: Iterable[str],
        t_mono: float,
        emit_presses: bool = True,
    ) -> InputSample:
        """Clamp, remember and return a sample; emit sig_button for buttons newly held."""
        held = frozenset(buttons)
        if emit_presses:
            for name in sorted(held - self._held):
                self.sig_button.emit(name, t_mono)
        self._held = held
        sample = InputSample(t_mono, clamp(steering), clamp(throttle), held)
        self._latest = sample
        return sample

    def _neutral(self) -> InputSample:
        sample = InputSample.neutral(self._clock())
        self._latest = sample
        return sample
