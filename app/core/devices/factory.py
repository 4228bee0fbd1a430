"""Build the configured input device and its companions from the `[devices]` table."""

from __future__ import annotations

import time
from dataclasses import replace
from pathlib import Path
from typing import Any

from app.core.devices.base import Clock, InputDevice
from app.core.devices.calibration import CalibrationStore
from app.core.devices.can_wheel import CanWheel
from app.core.devices.config import DevicesConfig, from_mapping, load_toml
from app.core.devices.joystick import JoystickDevice
from app.core.devices.keyboard import KeyboardDevice


def devices_config(table: dict[str, Any] | None, data_dir: str | Path | None = None) -> DevicesConfig:
    """Validate a protocol's `[devices]` table (errors name `devices.<field>`).

    A relative joystick calibration folder is taken under `data_dir` when given, so the
    calibration files sit next to the study database.
    """
    return devices_config_at(table or {}, "devices", data_dir)


def devices_config_at(table: dict[str, Any], where: str, data_dir: str | Path | None = None) -> DevicesConfig:
    """devices_config with the error path prefix `where` (a file name or "devices")."""
    cfg = from_mapping(DevicesConfig, table, where)
    if data_dir is not None and not Path(cfg.joystick.calibration_dir).is_absolute():
        folder = Path(data_dir) / Path(cfg.joystick.calibration_dir).name
        cfg = replace(cfg, joystick=replace(cfg.joystick, calibration_dir=str(folder)))
    return cfg


def load_devices_file(path: str | Path, data_dir: str | Path | None = None) -> DevicesConfig:
    """A device profile TOML (the tables of a protocol's `[devices]`); errors name the file and field."""
    return devices_config_at(load_toml(path), str(path), data_dir)


def make_device(cfg: DevicesConfig, clock: Clock = time.monotonic) -> InputDevice:
    """The participant's input device of the configured kind (not yet started)."""
    if cfg.kind == "keyboard":
        return KeyboardDevice(cfg.keyboard, clock=clock)
    if cfg.kind == "joystick":
        return JoystickDevice(
            cfg.joystick, calibrations=CalibrationStore(cfg.joystick.calibration_dir), clock=clock
        )
    return CanWheel(cfg.can, clock=clock)
