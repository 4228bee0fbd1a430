"""Keyboard driving as a Qt-free state machine fed key events by the UI.

The UI forwards Qt key events as lower-case key names (`"a"`, `"left"`, `"space"`,
`"return"`; see `qt_key_name` in app/ui for the mapping) to `key_press` /
`key_release`, ignoring auto-repeat events, and calls `release_all()` when the
window loses focus so no key stays stuck. The session calls `poll()` once per
control step; each poll advances the ramp by one step, as MetaDrive's
`KeyboardController.process_input` does, so the feel is defined in simulated
time and does not change with the speed-up factor.

Two differences from MetaDrive, both deliberate:
- a key tapped between two polls still counts for the next step (MetaDrive
  samples the key state at the poll and misses short taps);
- with both steer keys (or both pedals) held, the one pressed last wins,
  rather than MetaDrive's fixed left/throttle priority, so rolling from one
  key to the other responds at once.
MetaDrive also adds a 1e-4 random offset to steering to dodge its own
takeover test (`abs(sum(action)) > 0.01`); we do not need it and leave it out.
"""

from __future__ import annotations

import time

from app.core.devices.base import BUTTON_NAMES, Clock, InputDevice, InputSample
from app.core.devices.config import KeyboardConfig


class KeyboardDevice(InputDevice):
    """Steering and throttle that ramp while keys are held and decay when released."""

    kind = "keyboard"

    def __init__(
        self,
        cfg: KeyboardConfig | None = None,
        clock: Clock = time.monotonic,
        device_id: str = "keyboard",
        name: str = "Keyboard",
    ) -> None:
        super().__init__(device_id, name, clock=clock)
        self.cfg = cfg or KeyboardConfig()
        self._control_of: dict[str, str] = {
            key.lower(): control for control, keys in self.cfg.keys.items() for key in keys
        }
        self._held_keys: dict[str, str] = {}  # key -> control, in press order (dicts keep order)
        self._tapped: list[str] = []  # controls pressed since the last poll, in press order
        self.steering = 0.0
        self.throttle = 0.0

    # -- fed by the UI --------------------------------------------------------------------------
    def handles(self, key: str) -> bool:
        """True if the key is bound, so the UI can accept the event instead of passing it on."""
        return key.lower() in self._control_of

    def key_press(self, key: str, t_mono: float | None = None) -> bool:
        """A key went down. Emits sig_button at once for a button key. Returns whether it is bound."""
        k = key.lower()
        control = self._control_of.get(k)
        if control is None:
            return False
        if k in self._held_keys:  # auto-repeat that slipped through: not a new press
            return True
        self._held_keys[k] = control
        self._tapped.append(control)
        if control in BUTTON_NAMES and self.connected:
            # Emitted at the key event, not at the next poll, so response times are exact.
            self.sig_button.emit(control, self._clock() if t_mono is None else t_mono)
        return True

    def key_release(self, key: str, t_mono: float | None = None) -> bool:
        """A key went up. Returns whether it is bound."""
        k = key.lower()
        if k not in self._control_of:
            return False
        self._held_keys.pop(k, None)
        return True

    def release_all(self) -> None:
        """Forget every held key (window lost focus: Qt will not send the releases)."""
        self._held_keys.clear()

    # -- one control step -----------------------------------------------------------------------
    def _active(self, a: str, b: str) -> str | None:
        """Which of two opposing controls acts this step: the last pressed among tapped, else held."""
        for control in reversed(self._tapped):  # a press since the last poll, even if released again
            if control in (a, b):
                return control
        for control in reversed(list(self._held_keys.values())):  # held keys, newest press first
            if control in (a, b):
                return control
        return None

    def poll(self) -> InputSample:
        """Advance steering and throttle by one control step and return the sample."""
        if not self.connected:
            self._tapped.clear()
            return self._neutral()
        cfg = self.cfg
        steer = self._active("steer_left", "steer_right")
        if steer is None:
            if self.steering > 0.0:
                self.steering = max(0.0, self.steering - cfg.steering_decay)
            elif self.steering < 0.0:
                self.steering = min(0.0, self.steering + cfg.steering_decay)
        elif steer == "steer_left":
            self.steering += (
                cfg.steering_increment if self.steering >= 0.0 else cfg.steering_increment_reverse
            )
        else:
            self.steering -= (
                cfg.steering_increment if self.steering <= 0.0 else cfg.steering_increment_reverse
            )

        pedal = self._active("throttle", "brake")
        if pedal is None:
            if self.throttle > 0.0:
                self.throttle = max(0.0, self.throttle - cfg.throttle_decay)
            elif self.throttle < 0.0:
                self.throttle = min(0.0, self.throttle + cfg.brake_decay)
        elif pedal == "throttle":
            self.throttle = max(self.throttle, 0.0) + cfg.throttle_increment
        else:
            self.throttle = min(self.throttle, 0.0) - cfg.brake_increment

        self.steering = min(max(self.steering, -1.0), 1.0)
        self.throttle = min(max(self.throttle, -1.0), 1.0)
        buttons = {c for c in self._held_keys.values() if c in BUTTON_NAMES}
        buttons.update(c for c in self._tapped if c in BUTTON_NAMES)
        self._tapped.clear()
        # Presses were already emitted at the key event; do not emit them a second time here.
        return self._publish(self.steering, self.throttle, buttons, self._clock(), emit_presses=False)

    def _close(self) -> None:
        self.release_all()
        self._tapped.clear()
        self.steering = 0.0
        self.throttle = 0.0
