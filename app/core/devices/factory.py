"""Build the configured input device and its companions from the `[devices]` table."""

from __future__ import annotations

import time
from dataclasses import replace
from pathlib import Path
from typing import Any

from app.core.devices.base import Clock, InputDevice
from app.core.devices.calibration import CalibrationStore
from app.core.devices.can_wheel import CanWheel
from app.core.devices.config import DevicesConfig, from_mapping
from app.core.devices.joystick import JoystickDevice
from app.core.devices.keyboard import KeyboardDevice


def devices_config(table: dict[str, Any] | None, data_dir: str | Path | None = None) -> DevicesConfig:
    """Validate a protocol's `[devices]` table (errors name `devices.<field>`).

    A relative joystick calibration folder is taken under `data_dir` when given, so the
    calibration files sit next to the study database.
    """
    cfg = from_mapping(DevicesConfig, table or {}, "devices")
    if data_dir is not None and not Path(cfg.joystick.calibration_dir).is_absolute():
        folder = Path(data_dir) / Path(cfg.joystick.calibration_dir).name
        cfg = replace(cfg, joystick=replace(cfg.joystick, calibration_dir=str(folder)))
    return cfg


def make_device(cfg: DevicesConfig, clock: Clock = time.monotonic) -> InputDevice:
    """The participant's input device of the configured kind (not yet started)."""
    if cfg.kind == "keyboard":
        return KeyboardDevice(cfg.keyboard, clock=clock)
    if cfg.kind == "joystick":
        return JoystickDevice(
            cfg.joystick, calibrations=CalibrationStore(cfg.joystick.calibration_dir), clock=clock
        )
    return CanWheel(cfg.can, clock=clock)
