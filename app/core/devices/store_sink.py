"""Device events into the study database (StudyStore.add_device_event)."""

from __future__ import annotations

from typing import Any, Protocol

from app.core.devices.events import DeviceEvent


class _DeviceEventTable(Protocol):
    """The part of app.core.storage.StudyStore this adapter uses."""

    def add_device_event(
        self,
        session_id: int,
        device: str,
        kind: str,
        detail: dict[str, Any] | None = None,
        t_mono: float | None = None,
    ) -> None: ...


class StoreDeviceSink:
    """A DeviceEventSink writing each event as one device_events row of a session.

    Row: device = device_id, kind, t_mono (the event's monotonic time), t_utc (set by the
    store at write time), detail = the payload plus device_kind, device_name, guid and the
    event's own UTC time (`event_utc`), so a row is self-describing after export.
    """

    def __init__(self, store: _DeviceEventTable, session_id: int) -> None:
        self.store = store
        self.session_id = session_id

    def record_device_event(self, event: DeviceEvent) -> None:
        detail = {
            **event.payload,
            "device_kind": event.device_kind,
            "device_name": event.device_name,
            "guid": event.guid,
            "event_utc": event.utc,
        }
        self.store.add_device_event(self.session_id, event.device_id, event.kind, detail, t_mono=event.t_mono)
