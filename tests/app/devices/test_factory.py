"""The [devices] table builds the right device; its errors name the field."""

import pytest

from agsa.errors import ConfigError
from app.core.devices.can_wheel import CanWheel
from app.core.devices.factory import devices_config, make_device
from app.core.devices.joystick import JoystickDevice
from app.core.devices.keyboard import KeyboardDevice


def test_defaults_and_each_kind(tmp_path):
    assert isinstance(make_device(devices_config(None)), KeyboardDevice)
    cfg = devices_config({"kind": "joystick", "joystick": {"select": "G29"}}, data_dir=tmp_path)
    dev = make_device(cfg)
    assert isinstance(dev, JoystickDevice) and dev.calibrations.folder == tmp_path / "devices"
    can_cfg = devices_config(
        {
            "kind": "can",
            "can": {"channel": "lab0", "stale_timeout_s": 0.25},
            "latency": {"distribution": "constant", "mean_ms": 150},
        }
    )
    wheel = make_device(can_cfg)
    assert isinstance(wheel, CanWheel) and wheel.device_id == "can:virtual:lab0"
    assert can_cfg.latency.mean_ms == 150.0


def test_errors_name_the_field():
    with pytest.raises(ConfigError, match=r"devices.kind must be one of"):
        devices_config({"kind": "steering-wheel"})
    with pytest.raises(ConfigError, match=r"devices.can.stale_timeout_s must be > 0"):
        devices_config({"can": {"stale_timeout_s": 0}})
    with pytest.raises(ConfigError, match=r"devices.can.fields\[0\]: .*arbitration_id"):
        devices_config({"can": {"fields": [{"target": "steering"}]}})


def test_shipped_example_files_load():
    from pathlib import Path

    from app.core.devices.can_wheel import load_can_config
    from app.core.devices.factory import load_devices_file

    ex = Path(__file__).resolve().parents[3] / "app" / "core" / "devices" / "examples"
    can_cfg = load_can_config(ex / "can_wheel.toml")
    assert can_cfg.interface == "socketcan" and len(can_cfg.fields) == 11
    assert can_cfg.fields == CanWheel().cfg.fields  # the example spells out the defaults
    cfg = load_devices_file(ex / "devices.toml")
    assert cfg.kind == "joystick" and cfg.joystick.profiles[0].throttle.curve == "expo"
    assert cfg.keyboard.keys["take_over"] == ("space", "t") and cfg.keyboard.keys["throttle"] == ("w", "up")
    assert cfg.latency.distribution == "normal" and cfg.latency.upper_ms == 400.0


def test_bad_profile_file_names_the_file(tmp_path):
    from app.core.devices.factory import load_devices_file

    p = tmp_path / "lab.toml"
    p.write_text('[joystick]\nselekt = "x"\n')
    with pytest.raises(ConfigError, match=r"lab.toml.joystick.selekt: unknown setting"):
        load_devices_file(p)
    p.write_text("kind = \n")
    with pytest.raises(ConfigError, match=r"lab.toml: invalid TOML"):
        load_devices_file(p)
    with pytest.raises(ConfigError, match="device file not found"):
        load_devices_file(tmp_path / "missing.toml")
