"""A steering wheel on a CAN bus, read through python-can.

A reader thread receives frames, decodes the configured byte fields and hands
the values to `poll()` under a lock; signals are emitted only from `poll()`,
on the caller's thread. Frames that do not decode (too short, error frames)
are counted as malformed, frames with an unmapped arbitration ID or remote
frames as unexpected; both are ignored, never raised. No valid frame for
`stale_timeout_s` means the wheel is treated as unplugged (reason "stale");
a bus error closes the bus and the reader reopens it every
`reopen_interval_s` (reason "error: ...").

Each sample is stamped with the monotonic time the reader received the frame
that produced it, so the input-to-effect latency can be measured and recorded.
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import can

from agsa.errors import ConfigError
from app.core.devices.base import BUTTON_NAMES, Clock, ConnectionState, InputDevice, InputSample, clamp
from app.core.devices.config import CanField, CanWheelConfig, from_mapping, load_toml

log = logging.getLogger(__name__)

RECV_TIMEOUT_S = 0.02
"""Reader wake-up period: bounds how long stop() waits and how late a bus error is noticed."""


class MalformedFrame(ValueError):
    """A frame with a mapped ID whose data cannot hold the configured fields."""


def decode_field(data: bytes | bytearray, f: CanField) -> float | bool:
    """The physical value of one field; a button field gives a bool."""
    end = f.byte_offset + f.byte_length
    if len(data) < end:
        raise MalformedFrame(
            f"0x{f.arbitration_id:X}: {len(data)} data bytes, field '{f.target}' needs {end}"
        )
    raw = int.from_bytes(bytes(data[f.byte_offset : end]), f.byte_order, signed=f.signed)
    if f.target in BUTTON_NAMES:
        return bool((raw >> f.bit) & 1) if f.bit >= 0 else raw != 0
    return raw * f.scale + f.value_offset


@dataclass(frozen=True)
class FrameCounts:
    """What the reader has seen since start()."""

    ok: int = 0
    malformed: int = 0
    unexpected: int = 0
    bus_errors: int = 0


def load_can_config(path: str | Path) -> CanWheelConfig:
    """A CAN wheel description from TOML: interface, channel, ... and `[[fields]]` tables."""
    return from_mapping(CanWheelConfig, load_toml(path), str(path))


class CanWheel(InputDevice):
    """Steering, pedals and buttons from CAN frames."""

    kind = "can"

    def __init__(self, cfg: CanWheelConfig | None = None, clock: Clock = time.monotonic) -> None:
        cfg = cfg or CanWheelConfig()
        super().__init__(f"can:{cfg.interface}:{cfg.channel}", cfg.name, clock=clock)
        self.cfg = cfg
        self._by_id: dict[int, list[CanField]] = {}
        for f in cfg.fields:
            self._by_id.setdefault(f.arbitration_id, []).append(f)
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._bus: can.BusABC | None = None
        # Shared with the reader thread; guarded by _lock.
        self._values: dict[str, float] = {}
        self._buttons: set[str] = set()
        self._presses: list[tuple[str, float]] = []  # press edges not yet emitted
        self._tapped: set[str] = set()  # pressed since the last poll (even if released again)
        self._last_valid: float | None = None
        self._last_by_id: dict[int, float] = {}
        self._counts = FrameCounts()
        self._error = ""

    # -- bus ----------------------------------------------------------------------------------
    def _make_bus(self) -> can.BusABC:
        kwargs: dict[str, Any] = {"interface": self.cfg.interface, "channel": self.cfg.channel}
        if self.cfg.bitrate:
            kwargs["bitrate"] = self.cfg.bitrate
        return can.Bus(**kwargs)

    def _open(self) -> None:
        try:
            self._bus = self._make_bus()
        except (can.CanInterfaceNotImplementedError, ImportError) as exc:
            raise ConfigError(
                f"devices.can.interface '{self.cfg.interface}' is not available: {exc}"
            ) from None
        except (can.CanError, OSError, ValueError) as exc:
            # A missing adapter or a down interface: wait for it like an unplugged wheel.
            self._note_error(exc)
        self._state = ConnectionState.DISCONNECTED  # connected only once a valid frame arrives
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name=f"can-reader {self.device_id}", daemon=True)
        self._thread.start()

    def _close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        self._shutdown_bus()

    def _shutdown_bus(self) -> None:
        bus, self._bus = self._bus, None
        if bus is not None:
            try:
                bus.shutdown()
            except (can.CanError, OSError) as exc:  # already broken; nothing more to release
                log.debug("CAN shutdown: %s", exc)

    def _note_error(self, exc: BaseException) -> None:
        text = f"{type(exc).__name__}: {exc}"
        with self._lock:
            repeated = text == self._error
            self._error = text
            c = self._counts
            self._counts = FrameCounts(c.ok, c.malformed, c.unexpected, c.bus_errors + 1)
        # Retries repeat the same error every reopen_interval_s: say it once, then quietly count.
        (log.debug if repeated else log.warning)("CAN bus %s: %s", self.device_id, text)

    # -- reader thread ----------------------------------------------------------------------------
    def _run(self) -> None:
        try:
            self._read_loop()
        except Exception as exc:  # a bug here must not pass silently: log it; poll() reports the error
            log.exception("CAN reader %s stopped", self.device_id)
            self._note_error(exc)

    def _read_loop(self) -> None:
        while not self._stop.is_set():
            if self._bus is None:
                if self._stop.wait(self.cfg.reopen_interval_s):
                    return
                try:
                    self._bus = self._make_bus()
                except (can.CanError, OSError, ValueError) as exc:
                    self._note_error(exc)
                continue
            try:
                msg = self._bus.recv(timeout=RECV_TIMEOUT_S)
            except (can.CanError, OSError, ValueError) as exc:
                self._note_error(exc)
                self._shutdown_bus()
                continue
            if msg is not None:
                self._handle(msg, self._clock())

    def _handle(self, msg: can.Message, t: float) -> None:
        """Decode one frame into the shared state; count and drop anything unusable."""
        c = self._counts
        if msg.is_error_frame:
            with self._lock:
                self._counts = FrameCounts(c.ok, c.malformed + 1, c.unexpected, c.bus_errors)
            return
        fields = self._by_id.get(msg.arbitration_id)
        if fields is None or msg.is_remote_frame:
            with self._lock:
                self._counts = FrameCounts(c.ok, c.malformed, c.unexpected + 1, c.bus_errors)
            return
        try:
            decoded = [(f.target, decode_field(msg.data, f)) for f in fields]
        except MalformedFrame:
            with self._lock:
                self._counts = FrameCounts(c.ok, c.malformed + 1, c.unexpected, c.bus_errors)
            return
        with self._lock:
            # After a gap (or on first sight) a frame sets the button baseline: a button held through
            # a reconnect is not a new press (a spurious "take over" is worse than a missed one).
            # Wheels send their button frame periodically, so only the very first frame is affected.
            # The gap is per arbitration ID: buttons may travel in a frame of their own.
            seen = self._last_by_id.get(msg.arbitration_id)
            gap = seen is None or t - seen > self.cfg.stale_timeout_s
            self._last_by_id[msg.arbitration_id] = t
            for target, value in decoded:
                if isinstance(value, bool):
                    if value and target not in self._buttons and not gap:
                        self._presses.append((target, t))
                        self._tapped.add(target)
                    (self._buttons.add if value else self._buttons.discard)(target)
                else:
                    self._values[target] = float(value)
            self._last_valid = t
            self._error = ""
            self._counts = FrameCounts(c.ok + 1, c.malformed, c.unexpected, c.bus_errors)

    # -- public -----------------------------------------------------------------------------------
    def counts(self) -> FrameCounts:
        with self._lock:
            return self._counts

    def describe(self) -> dict[str, Any]:
        c = self.counts()
        return {
            "interface": self.cfg.interface,
            "channel": self.cfg.channel,
            "frames_ok": c.ok,
            "frames_malformed": c.malformed,
            "frames_unexpected": c.unexpected,
            "bus_errors": c.bus_errors,
        }

    def poll(self) -> InputSample:
        if self._state is ConnectionState.STOPPED:
            return self._neutral()
        now = self._clock()
        with self._lock:
            last, error = self._last_valid, self._error
            values = dict(self._values)
            buttons = frozenset(self._buttons | self._tapped)
            presses, self._presses = self._presses, []
            self._tapped = set()
        if last is None or now - last > self.cfg.stale_timeout_s:
            self._set_state(ConnectionState.DISCONNECTED, f"error: {error}" if error else "stale")
            return self._neutral()
        self._set_state(ConnectionState.CONNECTED)
        for name, t in presses:  # emitted here, on the polling thread, with the frame's time
            self.sig_button.emit(name, t)
        if "throttle_brake" in values:
            throttle = clamp(values["throttle_brake"])
        else:
            throttle = clamp(values.get("throttle", 0.0), 0.0, 1.0) - clamp(
                values.get("brake", 0.0), 0.0, 1.0
            )
        return self._publish(values.get("steering", 0.0), throttle, buttons, last, emit_presses=False)
