"""Gamepads and USB wheels through pygame's joystick API, with no pygame window.

`JoystickBackend` is the thin boundary to the hardware: pygame in the app
(`PygameBackend`, SDL's dummy video driver, background joystick events
allowed because the focused window is Qt's), or `ReplayBackend`, which plays
recorded axis samples and scripted plug/unplug events (tests, the benchmark,
replaying a session). Everything above it - profile matching by GUID/name,
calibration, dead zones, curves, hot-plug - is the same for both.
"""

from __future__ import annotations

import logging
import os
import time
from dataclasses import dataclass, replace
from typing import Any, Protocol

from agsa.errors import ConfigError
from app.core.devices.base import Clock, ConnectionState, InputDevice, InputSample
from app.core.devices.calibration import CalibrationStore
from app.core.devices.config import JoystickConfig, JoystickProfile, wheel_profile
from app.core.devices.mapping import AxisMapper, Calibration, RawJoystickState

log = logging.getLogger(__name__)

WHEEL_NAME_HINTS = ("wheel", "g29", "g920", "g923", "g27", "t300", "t150", "fanatec", "racing")
"""Name fragments that select the built-in wheel profile when no lab profile matches."""


@dataclass(frozen=True, slots=True)
class JoystickEvent:
    """A device change or a press the backend saw between two polls."""

    kind: str
    """"added", "removed", "button" (a button went down) or "hat" (a hat moved)."""
    instance_id: int
    item: int | str = -1
    """button: the button index; hat: the active "hatN:dir" spec ("" when centred)."""
    t_mono: float = 0.0
    """When the backend took the event off the OS queue."""


@dataclass(frozen=True, slots=True)
class JoystickInfo:
    """A joystick as the backend enumerates it."""

    instance_id: int
    """SDL instance id (stable while plugged in; a replug gets a new one)."""
    guid: str
    name: str
    num_axes: int
    num_buttons: int
    num_hats: int = 0


class JoystickBackend(Protocol):
    """What JoystickDevice needs from pygame (or a recording)."""

    def open(self) -> None: ...
    def close(self) -> None: ...
    def pump(self) -> list[JoystickEvent]:
        """Process pending OS events; returns them in order (device changes and button presses)."""
        ...

    def devices(self) -> list[JoystickInfo]: ...
    def read(self, instance_id: int) -> RawJoystickState | None:
        """Current axes/buttons/hats of a device, or None if it is gone."""
        ...


class PygameBackend:
    """pygame 2 joystick API; hot-plug through JOYDEVICEADDED / JOYDEVICEREMOVED events.

    Call it from one thread (the UI thread): SDL's event pump is not thread-safe.
    """

    def __init__(self, clock: Clock = time.monotonic) -> None:
        self._clock = clock
        self._pg: Any = None
        self._sticks: dict[int, Any] = {}

    def open(self) -> None:
        # No window: the dummy video driver still runs SDL's event pump, which updates joysticks.
        os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
        # The focused window is Qt's, not SDL's; without this hint SDL drops joystick input.
        os.environ.setdefault("SDL_JOYSTICK_ALLOW_BACKGROUND_EVENTS", "1")
        os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
        import pygame

        self._pg = pygame
        try:
            pygame.display.init()
            pygame.joystick.init()
        except pygame.error as exc:
            raise ConfigError(
                f"devices.kind = 'joystick': SDL could not start its joystick support ({exc})"
            ) from None
        # Only device events reach the queue: axis-motion floods would otherwise fill it and
        # SDL would drop the add/remove events we rely on. Axis state is read directly.
        pygame.event.set_blocked(None)
        # Button and hat events are few and let a tap shorter than a control step count.
        pygame.event.set_allowed(
            [pygame.JOYDEVICEADDED, pygame.JOYDEVICEREMOVED, pygame.JOYBUTTONDOWN, pygame.JOYHATMOTION]
        )
        for i in range(pygame.joystick.get_count()):
            self._add(i)

    def _add(self, device_index: int) -> int:
        js = self._pg.joystick.Joystick(device_index)
        js.init()
        self._sticks[js.get_instance_id()] = js
        return js.get_instance_id()

    def close(self) -> None:
        if self._pg is not None:
            self._sticks.clear()
            self._pg.joystick.quit()

    def pump(self) -> list[JoystickEvent]:
        pg = self._pg
        out: list[JoystickEvent] = []
        now = self._clock()
        for ev in pg.event.get():
            if ev.type == pg.JOYDEVICEADDED:
                out.append(JoystickEvent("added", self._add(ev.device_index), t_mono=now))
            elif ev.type == pg.JOYDEVICEREMOVED:
                self._sticks.pop(ev.instance_id, None)
                out.append(JoystickEvent("removed", ev.instance_id, t_mono=now))
            elif ev.type == pg.JOYBUTTONDOWN:
                out.append(JoystickEvent("button", ev.instance_id, ev.button, now))
            elif ev.type == pg.JOYHATMOTION:
                out.append(JoystickEvent("hat", ev.instance_id, hat_spec(ev.hat, ev.value), now))
        return out

    def devices(self) -> list[JoystickInfo]:
        return [
            JoystickInfo(
                iid, js.get_guid(), js.get_name(), js.get_numaxes(), js.get_numbuttons(), js.get_numhats()
            )
            for iid, js in self._sticks.items()
        ]

    def read(self, instance_id: int) -> RawJoystickState | None:
        js = self._sticks.get(instance_id)
        if js is None:
            return None
        try:
            return RawJoystickState(
                self._clock(),
                tuple(js.get_axis(i) for i in range(js.get_numaxes())),
                tuple(bool(js.get_button(i)) for i in range(js.get_numbuttons())),
                tuple(tuple(js.get_hat(i)) for i in range(js.get_numhats())),
            )
        except self._pg.error:  # unplugged between the event pump and the read
            return None


class ReplayBackend:
    """Recorded axis samples and scripted hot-plug: the only stand-in for a USB device here."""

    def __init__(self, clock: Clock = time.monotonic) -> None:
        self._clock = clock
        self._devices: dict[int, JoystickInfo] = {}
        self._state: dict[int, RawJoystickState] = {}
        self._events: list[JoystickEvent] = []
        self._next_id = 0

    def plug(
        self,
        guid: str,
        name: str,
        num_axes: int = 6,
        num_buttons: int = 12,
        num_hats: int = 1,
        axes: tuple[float, ...] | None = None,
    ) -> int:
        """A device appears (reading `axes`, default all 0) and an "added" event is queued."""
        iid = self._next_id
        self._next_id += 1
        self._devices[iid] = JoystickInfo(iid, guid, name, num_axes, num_buttons, num_hats)
        self._state[iid] = RawJoystickState(
            self._clock(), tuple(axes or (0.0,) * num_axes), (False,) * num_buttons, ((0, 0),) * num_hats
        )
        self._events.append(JoystickEvent("added", iid, t_mono=self._clock()))
        return iid

    def unplug(self, instance_id: int) -> None:
        self._devices.pop(instance_id, None)
        self._state.pop(instance_id, None)
        self._events.append(JoystickEvent("removed", instance_id, t_mono=self._clock()))

    def set_state(
        self,
        instance_id: int,
        axes: tuple[float, ...],
        buttons: tuple[bool, ...] = (),
        hats: tuple[tuple[int, int], ...] = (),
    ) -> None:
        info = self._devices[instance_id]
        buttons = tuple(buttons) + (False,) * (info.num_buttons - len(buttons))
        hats = tuple(hats) + ((0, 0),) * (info.num_hats - len(hats))
        self._state[instance_id] = RawJoystickState(self._clock(), tuple(axes), buttons, hats)

    def open(self) -> None:
        return None

    def close(self) -> None:
        return None

    def tap(self, instance_id: int, button: int) -> None:
        """A button pressed and released between two polls (only the event remains)."""
        self._events.append(JoystickEvent("button", instance_id, button, self._clock()))

    def pump(self) -> list[JoystickEvent]:
        out, self._events = self._events, []
        return out

    def devices(self) -> list[JoystickInfo]:
        return list(self._devices.values())

    def read(self, instance_id: int) -> RawJoystickState | None:
        s = self._state.get(instance_id)
        return None if s is None else replace(s, t_mono=self._clock())


def hat_spec(hat: int, value: tuple[int, int]) -> str:
    """The "hatN:dir" spec of a hat position ("" when centred; a diagonal gives its vertical part)."""
    x, y = value
    direction = "up" if y == 1 else "down" if y == -1 else "left" if x == -1 else "right" if x == 1 else ""
    return f"hat{hat}:{direction}" if direction else ""


def match_profile(profiles: tuple[JoystickProfile, ...], guid: str, name: str) -> JoystickProfile:
    """Lab profile by exact GUID, then by name substring; else the built-in wheel or gamepad profile."""
    for p in profiles:
        if p.match_guid and p.match_guid.lower() == guid.lower():
            return p
    for p in profiles:
        if p.match_name and p.match_name.lower() in name.lower():
            return p
    if any(h in name.lower() for h in WHEEL_NAME_HINTS):
        return wheel_profile()
    return JoystickProfile()


class JoystickDevice(InputDevice):
    """A pygame joystick or wheel, mapped by its profile and calibration; survives unplugging."""

    kind = "joystick"

    def __init__(
        self,
        cfg: JoystickConfig | None = None,
        backend: JoystickBackend | None = None,
        calibrations: CalibrationStore | None = None,
        clock: Clock = time.monotonic,
    ) -> None:
        super().__init__("joystick", "joystick (none attached)", clock=clock)
        self.cfg = cfg or JoystickConfig()
        self.backend: JoystickBackend = backend or PygameBackend(clock)
        self.calibrations = calibrations or CalibrationStore(self.cfg.calibration_dir)
        self._attached: JoystickInfo | None = None
        self.mapper: AxisMapper | None = None
        self.calibration_path: str = ""
        self._raw: RawJoystickState | None = None

    # -- selection and hot-plug -------------------------------------------------------------------
    def _wanted(self, info: JoystickInfo) -> bool:
        sel = self.cfg.select.lower()
        return not sel or sel == info.guid.lower() or sel in info.name.lower()

    def _try_attach(self) -> None:
        for info in self.backend.devices():
            if self._wanted(info):
                self._attach(info)
                return

    def _attach(self, info: JoystickInfo) -> None:
        profile = match_profile(self.cfg.profiles, info.guid, info.name)
        cal: Calibration | None = None
        problem = ""
        try:
            cal = self.calibrations.load(info.guid, info.name)
        except ConfigError as exc:  # a damaged file must not stop the session: drive uncalibrated
            problem = str(exc)
        self.calibration_path = str(self.calibrations.path_for(info.guid, info.name)) if cal else ""
        self.mapper = AxisMapper(profile, cal)
        self._attached = info
        self._info = replace(self._info, name=info.name, guid=info.guid)
        self._set_state(ConnectionState.CONNECTED)
        if problem:
            self.sig_warning.emit(self.device_id, "calibration_unreadable", problem)
        self._check_pedals_at_rest(info)
        missing = [a for a in self.mapper.used_axes() if a >= info.num_axes]
        if missing:
            self.sig_warning.emit(
                self.device_id,
                "axis_missing",
                f"{info.name} has {info.num_axes} axes; profile '{profile.name}' reads {missing}",
            )

    def _check_pedals_at_rest(self, info: JoystickInfo) -> None:
        """Warn when a pedal reads pressed at connect (residual pressure, or a wrong rest end)."""
        raw = self.backend.read(info.instance_id)
        if raw is None or self.mapper is None:
            return
        t, b = self.mapper.pedals(raw)
        tol = self.cfg.pedal_rest_tolerance
        if t > tol or b > tol:
            self.sig_warning.emit(
                self.device_id,
                "pedal_not_at_rest",
                f"{info.name}: pedals read throttle {t:.2f} / brake {b:.2f} at connect; "
                "release them, check the profile's rest end, or recalibrate",
            )

    def describe(self) -> dict[str, Any]:
        """Profile and calibration in use (written with the 'connected' device event)."""
        if self.mapper is None:
            return {}
        cal = self.mapper.calibration
        return {
            "profile": self.mapper.profile.name,
            "calibration_file": self.calibration_path,
            "calibration_created_utc": cal.created_utc if cal else "",
        }

    def _open(self) -> None:
        self.backend.open()
        self._state = ConnectionState.DISCONNECTED  # started, nothing attached yet
        self._try_attach()
        if not self.connected:
            log.info("no joystick matching %r found; waiting for one to be plugged in", self.cfg.select)

    def _close(self) -> None:
        self.backend.close()
        self._attached = None

    def raw_state(self) -> RawJoystickState | None:
        """The last unmapped reading (the calibration wizard is fed from this)."""
        return self._raw

    def poll(self) -> InputSample:
        if self._state is ConnectionState.STOPPED:
            return self._neutral()
        taps: dict[str, float] = {}  # button names pressed since the last poll -> press time
        for ev in self.backend.pump():
            mine = self._attached is not None and ev.instance_id == self._attached.instance_id
            if ev.kind == "removed" and mine:
                self._attached = None
                self._set_state(ConnectionState.DISCONNECTED, "unplugged")
            elif ev.kind in ("button", "hat") and mine and self.mapper is not None and ev.item != "":
                for name in self.mapper.names_for(ev.item):
                    taps.setdefault(name, ev.t_mono)
        if self._attached is None:
            self._try_attach()
        if self._attached is None or self.mapper is None:
            return self._neutral()
        raw = self.backend.read(self._attached.instance_id)
        if raw is None:
            self._attached = None
            self._set_state(ConnectionState.DISCONNECTED, "unplugged")
            return self._neutral()
        self._raw = raw
        m = self.mapper
        buttons = m.pressed(raw) | taps.keys()
        # Press edges: a tap carries its event time; a button only seen held, the reading's time.
        for name in sorted(buttons - self._held):
            self.sig_button.emit(name, taps.get(name, raw.t_mono))
        return self._publish(m.steering(raw), m.throttle(raw), buttons, raw.t_mono, emit_presses=False)
