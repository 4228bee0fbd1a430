"""Calibration wizard (Qt-free state machine) and the per-device calibration files.

The UI shows `wizard.instruction`, feeds every raw joystick reading with
`feed()`, and calls `next()` when the operator clicks Next (or `skip()` for a
step the device lacks, e.g. no brake pedal). The wizard finds the axes itself:
the steering axis is the one that moved most at full lock, each pedal the one
that moved most when pressed. Results are saved per device (by SDL GUID, else
by name) as JSON under a configurable folder, default data/devices/.

A pedal that does not rest at an end of its range (the residual-brake
complaint from CARLA and AirSim wheels) is calibrated so it reads 0 at rest,
and a warning is raised so the operator can check the pedal.
"""

from __future__ import annotations

import json
import os
import re
from dataclasses import asdict
from datetime import UTC, datetime
from enum import StrEnum
from pathlib import Path

from psygnal import Signal

from agsa.errors import ConfigError, UserError
from app.core.devices.base import Button
from app.core.devices.mapping import Calibration, PedalRange, RawJoystickState, SteeringRange


class CalibrationStep(StrEnum):
    CENTRE = "centre"
    LEFT = "left"
    RIGHT = "right"
    THROTTLE_RELEASED = "throttle_released"
    THROTTLE_PRESSED = "throttle_pressed"
    BRAKE_RELEASED = "brake_released"
    BRAKE_PRESSED = "brake_pressed"
    BUTTONS = "buttons"
    DONE = "done"


INSTRUCTIONS: dict[CalibrationStep, str] = {
    CalibrationStep.CENTRE: "Let go of the wheel (centred) and of all pedals, then click Next.",
    CalibrationStep.LEFT: "Turn the wheel to full lock left and hold it, then click Next.",
    CalibrationStep.RIGHT: "Turn the wheel to full lock right and hold it, then click Next.",
    CalibrationStep.THROTTLE_RELEASED: "Take your feet off all pedals, then click Next.",
    CalibrationStep.THROTTLE_PRESSED: "Press the throttle pedal fully and hold it, then click Next.",
    CalibrationStep.BRAKE_RELEASED: "Release the throttle and all pedals, then click Next (Skip if no brake).",
    CalibrationStep.BRAKE_PRESSED: "Press the brake pedal fully and hold it, then click Next.",
    CalibrationStep.BUTTONS: "Press the button for '{button}' (Skip to keep the default).",
    CalibrationStep.DONE: "Calibration complete.",
}

_ORDER = list(CalibrationStep)
MIN_TRAVEL = 0.2
"""Raw travel below which a step is rejected: the control did not move (or the wrong one did)."""


def _hat_items(raw: RawJoystickState) -> set[int | str]:
    active: set[int | str] = {i for i, b in enumerate(raw.buttons) if b}
    for i, (x, y) in enumerate(raw.hats):
        for cond, d in ((y == 1, "up"), (y == -1, "down"), (x == -1, "left"), (x == 1, "right")):
            if cond:
                active.add(f"hat{i}:{d}")
    return active


class CalibrationWizard:
    """Centre, full lock left/right, pedals released/pressed, button assignment."""

    sig_step = Signal(str)
    """Emitted on entering a step. Args: step name (CalibrationStep)."""
    sig_warning = Signal(str, str)
    """Emitted when a measurement looks wrong but is usable. Args: code, message."""

    def __init__(
        self,
        guid: str,
        name: str,
        buttons: tuple[str, ...] = tuple(b.value for b in Button),
        rest_tolerance: float = 0.05,
    ) -> None:
        self.guid, self.name = guid, name
        self.rest_tolerance = rest_tolerance
        self._buttons_todo = list(buttons)
        self._assigned: dict[str, tuple[int | str, ...]] = {}
        self._step = CalibrationStep.CENTRE
        self._samples: list[RawJoystickState] = []
        self._prev_active: set[int | str] = set()
        self._primed = False
        self._centre: list[float] = []
        self._released: list[float] = []
        self.warnings: list[str] = []
        self.steering_axis = -1
        self._left = self._right = 0.0
        self.throttle_axis = self.brake_axis = -1
        self._throttle: PedalRange | None = None
        self._brake: PedalRange | None = None

    # -- state --------------------------------------------------------------------------------
    @property
    def step(self) -> CalibrationStep:
        return self._step

    @property
    def current_button(self) -> str | None:
        """The button being assigned in the BUTTONS step."""
        return self._buttons_todo[0] if self._step is CalibrationStep.BUTTONS and self._buttons_todo else None

    @property
    def instruction(self) -> str:
        return INSTRUCTIONS[self._step].format(button=self.current_button or "")

    # -- input ----------------------------------------------------------------------------------
    def feed(self, raw: RawJoystickState) -> None:
        """Give the wizard the latest raw reading (call at the UI's poll rate)."""
        if self._step is CalibrationStep.DONE:
            return
        if self._step is CalibrationStep.BUTTONS:
            active = _hat_items(raw)
            if not self._primed:  # buttons already held when the step began are not an answer
                self._prev_active, self._primed = active, True
                return
            new = sorted(active - self._prev_active, key=str)
            self._prev_active = active
            if new and self._buttons_todo:
                self._assigned[self._buttons_todo.pop(0)] = (new[0],)
                if not self._buttons_todo:
                    self._enter(CalibrationStep.DONE)
            return
        self._samples.append(raw)

    def next(self) -> None:
        """Finish the current step with what was fed; UserError if the reading is unusable."""
        s = self._step
        if s in (CalibrationStep.BUTTONS, CalibrationStep.DONE):
            return self.skip()
        if not self._samples:
            raise UserError(f"calibration step '{s}': no reading from the device yet; is it connected?")
        samples, self._samples = self._samples, []
        n_axes = min(len(r.axes) for r in samples)
        if s is CalibrationStep.CENTRE:
            self._centre = [sum(r.axes[a] for r in samples) / len(samples) for a in range(n_axes)]
        elif s is CalibrationStep.LEFT:
            self.steering_axis, self._left = self._most_moved(samples, self._centre, exclude=())
        elif s is CalibrationStep.RIGHT:
            a, c = self.steering_axis, self._centre[self.steering_axis]
            self._right = max((r.axes[a] for r in samples), key=lambda v: abs(v - c))
            if (self._right - c) * (self._left - c) >= 0 or abs(self._right - c) < MIN_TRAVEL:
                self._samples = []
                raise UserError("calibration: full lock right did not move the steering axis the other way")
        elif s in (CalibrationStep.THROTTLE_RELEASED, CalibrationStep.BRAKE_RELEASED):
            self._released = [sum(r.axes[a] for r in samples) / len(samples) for a in range(n_axes)]
        elif s in (CalibrationStep.THROTTLE_PRESSED, CalibrationStep.BRAKE_PRESSED):
            pedal = "throttle" if s is CalibrationStep.THROTTLE_PRESSED else "brake"
            exclude = (self.steering_axis, self.throttle_axis)
            axis, pressed = self._most_moved(samples, self._released, exclude)
            rng = PedalRange(self._released[axis], pressed)
            self._check_rest(pedal, rng)
            if pedal == "throttle":
                self.throttle_axis, self._throttle = axis, rng
            else:
                self.brake_axis, self._brake = axis, rng
        self._enter(_ORDER[_ORDER.index(s) + 1])

    def skip(self) -> None:
        """Skip the current step: no brake pedal, or keep a button's default mapping."""
        s = self._step
        self._samples = []
        if s is CalibrationStep.BUTTONS:
            if self._buttons_todo:
                self._buttons_todo.pop(0)
            if not self._buttons_todo:
                self._enter(CalibrationStep.DONE)
        elif s in (CalibrationStep.BRAKE_RELEASED, CalibrationStep.BRAKE_PRESSED):
            self._enter(CalibrationStep.BUTTONS)
        elif s in (CalibrationStep.THROTTLE_RELEASED, CalibrationStep.THROTTLE_PRESSED):
            self._enter(CalibrationStep.BUTTONS)  # no pedals at all: keep the profile's pedal mapping
        elif s is not CalibrationStep.DONE:
            raise UserError(f"calibration step '{s}' cannot be skipped: steering must be calibrated")

    def result(self) -> Calibration:
        """The measured calibration; only once the wizard is DONE."""
        if self._step is not CalibrationStep.DONE:
            raise UserError(f"calibration is not finished (at step '{self._step}')")
        return Calibration(
            guid=self.guid,
            name=self.name,
            steering_axis=self.steering_axis,
            steering=SteeringRange(self._left, self._centre[self.steering_axis], self._right),
            throttle_axis=self.throttle_axis,
            throttle=self._throttle,
            brake_axis=self.brake_axis,
            brake=self._brake,
            buttons=dict(self._assigned),
            created_utc=datetime.now(UTC).isoformat(timespec="seconds"),
            warnings=tuple(self.warnings),
        )

    # -- helpers --------------------------------------------------------------------------------
    def _enter(self, step: CalibrationStep) -> None:
        self._step = step
        self._samples = []
        self._primed = False
        if step is CalibrationStep.BUTTONS and not self._buttons_todo:
            self._step = step = CalibrationStep.DONE
        self.sig_step.emit(step.value)

    def _most_moved(
        self, samples: list[RawJoystickState], ref: list[float], exclude: tuple[int, ...]
    ) -> tuple[int, float]:
        """(axis, extreme value) of the axis that moved farthest from `ref` during the step."""
        best_axis, best_value, best_dev = -1, 0.0, 0.0
        for a in range(min(len(ref), min(len(r.axes) for r in samples))):
            if a in exclude:
                continue
            value = max((r.axes[a] for r in samples), key=lambda v, a=a: abs(v - ref[a]))
            if abs(value - ref[a]) > best_dev:
                best_axis, best_value, best_dev = a, value, abs(value - ref[a])
        if best_dev < MIN_TRAVEL:
            self._samples = []
            raise UserError(
                f"calibration step '{self._step}': no axis moved; hold the control fully and retry"
            )
        return best_axis, best_value

    def _check_rest(self, pedal: str, rng: PedalRange) -> None:
        # Pedals should rest at an end of the raw range [-1, 1]; in raw units the tolerance doubles.
        off = min(abs(rng.released - 1.0), abs(rng.released + 1.0))
        if off > 2.0 * self.rest_tolerance:
            msg = (
                f"{pedal} pedal reads {rng.released:+.2f} at rest, not an end of its range; "
                "calibrated to read 0 there, but check the pedal (residual pressure?)"
            )
            self.warnings.append(msg)
            self.sig_warning.emit("pedal_not_at_rest", msg)


class CalibrationStore:
    """Calibration files, one JSON per device, under a folder (default data/devices/)."""

    def __init__(self, folder: str | Path) -> None:
        self.folder = Path(folder)

    def path_for(self, guid: str, name: str) -> Path:
        slug = re.sub(r"[^A-Za-z0-9_.-]+", "_", guid or name).strip("_") or "device"
        return self.folder / f"{slug}.json"

    def save(self, cal: Calibration) -> Path:
        """Write atomically (temp file, then rename) so a crash never leaves half a file."""
        self.folder.mkdir(parents=True, exist_ok=True)
        path = self.path_for(cal.guid, cal.name)
        tmp = path.with_suffix(".json.tmp")
        tmp.write_text(json.dumps(asdict(cal), indent=2, sort_keys=True), encoding="utf-8")
        os.replace(tmp, path)
        return path

    def load(self, guid: str, name: str) -> Calibration | None:
        """The saved calibration of a device, or None if it was never calibrated."""
        path = self.path_for(guid, name)
        if not path.exists():
            return None
        try:
            d = json.loads(path.read_text(encoding="utf-8"))
            return Calibration(
                guid=d["guid"],
                name=d["name"],
                steering_axis=int(d["steering_axis"]),
                steering=SteeringRange(**d["steering"]),
                throttle_axis=int(d.get("throttle_axis", -1)),
                throttle=PedalRange(**d["throttle"]) if d.get("throttle") else None,
                brake_axis=int(d.get("brake_axis", -1)),
                brake=PedalRange(**d["brake"]) if d.get("brake") else None,
                buttons={k: tuple(v) for k, v in d.get("buttons", {}).items()},
                created_utc=d.get("created_utc", ""),
                warnings=tuple(d.get("warnings", ())),
            )
        except (ValueError, KeyError, TypeError) as exc:
            raise ConfigError(
                f"{path}: unreadable calibration file ({exc}); recalibrate the device"
            ) from None
