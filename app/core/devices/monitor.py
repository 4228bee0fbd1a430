"""Hot-plug tracking: a lost device pauses the session, a restored one resumes it after a countdown.

The monitor listens to one device's signals and turns them into three
session-level events: `sig_device_lost` (pause now and tell the operator),
`sig_device_restored` (the device is back, the countdown starts) and
`sig_resume` (the countdown elapsed with the device still there: resume).
If the device drops again during the countdown, the countdown is cancelled
and `sig_device_lost` fires again.

While paused the session takes no control steps, so nobody would poll the
device and a reconnect would go unseen; `tick()` therefore polls the device
itself whenever the monitor is not in the OK state. Call `tick()` from the
UI timer (or the headless loop) every few tens of milliseconds.
"""

from __future__ import annotations

import time
from enum import StrEnum

from psygnal import Signal

from app.core.devices.base import Clock, InputDevice


class MonitorStatus(StrEnum):
    OK = "ok"
    LOST = "lost"
    COUNTDOWN = "countdown"


class DeviceMonitor:
    """Pause/resume decisions for one input device."""

    sig_device_lost = Signal(str, str, float)
    """The device disappeared: pause the session. Args: device_id, reason, t_mono."""
    sig_device_restored = Signal(str, float)
    """The device is back; the resume countdown starts. Args: device_id, t_mono."""
    sig_resume = Signal(str, float)
    """The countdown elapsed with the device connected: resume. Args: device_id, t_mono."""

    def __init__(self, device: InputDevice, countdown_s: float, clock: Clock = time.monotonic) -> None:
        self.device = device
        self.countdown_s = countdown_s
        self._clock = clock
        self.status = MonitorStatus.OK if device.connected else MonitorStatus.LOST
        self._resume_at = 0.0
        device.sig_disconnected.connect(self._on_disconnected)
        device.sig_connected.connect(self._on_connected)

    @property
    def paused(self) -> bool:
        """True while the session must not take control steps."""
        return self.status is not MonitorStatus.OK

    def remaining_s(self) -> float:
        """Seconds left on the resume countdown (0 unless counting down)."""
        if self.status is not MonitorStatus.COUNTDOWN:
            return 0.0
        return max(0.0, self._resume_at - self._clock())

    def tick(self) -> MonitorStatus:
        """Poll the device while paused (to see it come back) and finish an elapsed countdown."""
        if self.status is not MonitorStatus.OK:
            self.device.poll()
        if self.status is MonitorStatus.COUNTDOWN and self._clock() >= self._resume_at:
            self.status = MonitorStatus.OK
            self.sig_resume.emit(self.device.device_id, self._clock())
        return self.status

    def disconnect(self) -> None:
        """Stop listening to the device (end of session)."""
        self.device.sig_disconnected.disconnect(self._on_disconnected)
        self.device.sig_connected.disconnect(self._on_connected)

    def _on_disconnected(self, device_id: str, reason: str) -> None:
        if reason == "stopped":  # the session closed the device itself: not a loss
            return
        self.status = MonitorStatus.LOST
        self.sig_device_lost.emit(device_id, reason, self._clock())

    def _on_connected(self, device_id: str) -> None:
        if self.status is MonitorStatus.OK:
            return
        now = self._clock()
        self.status = MonitorStatus.COUNTDOWN
        self._resume_at = now + self.countdown_s
        self.sig_device_restored.emit(device_id, now)
