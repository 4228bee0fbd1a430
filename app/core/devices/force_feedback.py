"""Optional centring force for wheels, through evdev on Linux.

MetaDrive's wheel controller writes FF_AUTOCENTER with a strength that grows
with speed, on the first input device evdev lists (not necessarily the wheel)
and crashes where evdev is missing. Here the device is found by name and by
its force-feedback capability, and any absence - evdev not installed, not
Linux, no matching device, a write that fails - is reported once (a log
line, `available=False` and `reason`, which the session writes as a
"force_feedback" device event) and never raised.
"""

from __future__ import annotations

import logging
import sys
from typing import Any

from app.core.devices.config import ForceFeedbackConfig

log = logging.getLogger(__name__)

FF_MAX = 0xFFFF
"""Full-scale FF_AUTOCENTER value."""


def centring_strength(speed_kmh: float, cfg: ForceFeedbackConfig) -> int:
    """FF_AUTOCENTER value for a speed: (speed + offset) / (full + offset) of full scale, clipped."""
    frac = (max(speed_kmh, 0.0) + cfg.speed_offset_kmh) / (cfg.speed_full_kmh + cfg.speed_offset_kmh)
    return int(FF_MAX * min(max(frac, 0.0), 1.0))


class ForceFeedback:
    """Speed-scaled centring force on a wheel, or a quiet no-op where unsupported."""

    def __init__(self, cfg: ForceFeedbackConfig, device_name: str) -> None:
        self.cfg = cfg
        self.device_name = cfg.device_name or device_name
        self.available = False
        self.reason = "not opened"
        self._dev: Any = None
        self._ecodes: Any = None
        self._last: int | None = None

    def status(self) -> dict[str, Any]:
        """For the 'force_feedback' device event."""
        return {"available": self.available, "reason": self.reason, "device": self.device_name}

    def _unavailable(self, reason: str) -> bool:
        self.available, self.reason = False, reason
        log.info("force feedback unavailable: %s", reason)  # reported once, here
        return False

    def open(self) -> bool:
        """Find the wheel's evdev node; returns whether force feedback is available."""
        if not self.cfg.enabled:
            return self._unavailable("disabled in the protocol")
        if not sys.platform.startswith("linux"):
            return self._unavailable(f"needs evdev on Linux (platform is {sys.platform})")
        try:
            import evdev  # optional dependency, not pinned: only labs with FF wheels install it
        except ImportError:
            return self._unavailable("the 'evdev' package is not installed")
        ecodes = evdev.ecodes
        want = self.device_name.lower()
        for path in evdev.list_devices():
            try:
                dev = evdev.InputDevice(path)
                caps = dev.capabilities()
            except OSError:  # no permission on this node: keep looking
                continue
            if want and want not in dev.name.lower():
                continue
            if ecodes.FF_AUTOCENTER in caps.get(ecodes.EV_FF, []):
                self._dev, self._ecodes = dev, ecodes
                self.available, self.reason = True, f"evdev {path}"
                log.info("force feedback on %s (%s)", dev.name, path)
                return True
        return self._unavailable(f"no evdev device named like '{self.device_name}' with FF_AUTOCENTER")

    def set_speed(self, speed_kmh: float) -> None:
        """Update the centring force for the current speed (no-op when unavailable)."""
        if not self.available:
            return
        value = centring_strength(speed_kmh, self.cfg)
        if value == self._last:
            return
        try:
            self._dev.write(self._ecodes.EV_FF, self._ecodes.FF_AUTOCENTER, value)
            self._last = value
        except OSError as exc:  # unplugged mid-session: stop trying, report once
            self._dev = None
            self._unavailable(f"write failed: {exc}")

    def close(self) -> None:
        if self._dev is not None:
            try:
                self._dev.write(self._ecodes.EV_FF, self._ecodes.FF_AUTOCENTER, 0)
                self._dev.close()
            except OSError:
                pass  # already gone; nothing to release
        self._dev = None
        self.available = False
