"""Device events for the study data: one record type, one sink protocol, one recorder.

Every connect/disconnect, hot-plug pause/resume, calibration used, latency
setting, warning and button press becomes a `DeviceEvent` and goes to a
`DeviceEventSink` as it happens - in the app the study database
(`StoreDeviceSink` over `StudyStore`), in tests and headless runs a `ListSink`.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from datetime import UTC, datetime
from typing import Any, Protocol

from app.core.devices.base import Clock, DeviceInfo, InputDevice
from app.core.devices.mapping import Calibration
from app.core.devices.monitor import DeviceMonitor

EVENT_KINDS: frozenset[str] = frozenset(
    {
        "connected",  # payload: describe() of the device (profile, calibration file)
        "disconnected",  # payload: reason ("unplugged", "stale", "stopped", "error: ..."), describe()
        "device_lost",  # session paused; payload: reason
        "device_restored",  # resume countdown started; payload: countdown_s
        "resumed",  # countdown elapsed, session resumes
        "calibration_used",  # payload: file, created_utc
        "calibration_saved",  # payload: file, the measured ranges, warnings
        "latency_setting",  # payload: the LatencyConfig fields and the seed
        "button",  # payload: button
        "warning",  # payload: code, message
        "frame_counts",  # CAN: payload: ok, malformed, unexpected counts
        "force_feedback",  # payload: available, reason
    }
)
"""The kinds a DeviceEvent may have (the `kind` column of the store's device_events)."""


def utc_now() -> str:
    """ISO 8601 UTC wall time with milliseconds (the monotonic clock has no calendar)."""
    return datetime.now(UTC).isoformat(timespec="milliseconds")


@dataclass(frozen=True)
class DeviceEvent:
    """One device event as written to the study database."""

    kind: str
    """One of EVENT_KINDS."""
    device_kind: str
    """"keyboard", "joystick", "can" (or "session" for settings not tied to a device)."""
    device_id: str
    device_name: str
    guid: str
    t_mono: float
    """time.monotonic() of the event (same clock as InputSample.t_mono and the step records)."""
    utc: str
    """Wall-clock time, ISO 8601 UTC."""
    payload: dict[str, Any] = field(default_factory=dict)
    """Kind-specific details (JSON-serialisable)."""

    def __post_init__(self) -> None:
        if self.kind not in EVENT_KINDS:
            raise ValueError(f"unknown device event kind {self.kind!r}")

    def payload_json(self) -> str:
        return json.dumps(self.payload, sort_keys=True, default=str)

    def as_row(self) -> dict[str, Any]:
        """Flat dict with the payload as JSON text (a database row)."""
        row = asdict(self)
        row["payload"] = self.payload_json()
        return row


class DeviceEventSink(Protocol):
    """Where device events go. StudyStore's adapter and ListSink implement it."""

    def record_device_event(self, event: DeviceEvent) -> None: ...


class ListSink:
    """Keeps events in memory (tests, headless runs without a database)."""

    def __init__(self) -> None:
        self.events: list[DeviceEvent] = []

    def record_device_event(self, event: DeviceEvent) -> None:
        self.events.append(event)

    def kinds(self) -> list[str]:
        return [e.kind for e in self.events]


class DeviceEventRecorder:
    """Subscribes to device and monitor signals and writes each as a DeviceEvent."""

    def __init__(
        self, sink: DeviceEventSink, clock: Clock = time.monotonic, wall: Callable[[], str] = utc_now
    ) -> None:
        self.sink = sink
        self._clock = clock
        self._wall = wall

    def record(
        self, kind: str, info: DeviceInfo, payload: dict[str, Any] | None = None, t_mono: float | None = None
    ) -> DeviceEvent:
        event = DeviceEvent(
            kind,
            info.kind,
            info.device_id,
            info.name,
            info.guid,
            self._clock() if t_mono is None else t_mono,
            self._wall(),
            payload or {},
        )
        self.sink.record_device_event(event)
        return event

    def attach(self, device: InputDevice) -> None:
        """Record the device's connects, disconnects, warnings and button presses from now on."""
        # Closures (held strongly by psygnal) bind the device, so one recorder serves several.
        device.sig_connected.connect(lambda _id: self._on_connected(device))
        device.sig_disconnected.connect(
            lambda _id, reason: self.record(
                "disconnected", device.info, {"reason": reason, **device.describe()}
            )
        )
        device.sig_button.connect(lambda name, t: self.record("button", device.info, {"button": name}, t))
        device.sig_warning.connect(
            lambda _id, code, msg: self.record("warning", device.info, {"code": code, "message": msg})
        )
        if device.connected:  # attached after start(): record the state it is already in
            self._on_connected(device)

    def record_calibration_saved(self, info: DeviceInfo, path: str, cal: Calibration) -> DeviceEvent:
        """The wizard's result was saved: file, measured ranges and warnings."""
        return self.record("calibration_saved", info, {"file": path, **asdict(cal)})

    def attach_monitor(self, monitor: DeviceMonitor) -> None:
        """Record pauses and resumes caused by hot-plug."""
        dev = monitor.device
        monitor.sig_device_lost.connect(
            lambda _id, reason, t: self.record("device_lost", dev.info, {"reason": reason}, t)
        )
        monitor.sig_device_restored.connect(
            lambda _id, t: self.record("device_restored", dev.info, {"countdown_s": monitor.countdown_s}, t)
        )
        monitor.sig_resume.connect(lambda _id, t: self.record("resumed", dev.info, {}, t))

    def _on_connected(self, dev: InputDevice) -> None:
        facts = dev.describe()
        self.record("connected", dev.info, facts)
        if facts.get("calibration_file"):
            self.record(
                "calibration_used",
                dev.info,
                {"file": facts["calibration_file"], "created_utc": facts.get("calibration_created_utc", "")},
            )
