"""Input devices: one interface (InputSample, InputDevice) over keyboard, joystick/wheel and CAN.

Everything here is Qt-free. The keyboard is a state machine the UI feeds with key
names from Qt key events; the joystick goes through pygame's joystick API with no
window; the CAN wheel goes through python-can. The app and the takeover flow see
only `InputDevice.poll() -> InputSample` and the device signals.
"""

from app.core.devices.base import (
    BUTTON_NAMES,
    Button,
    ConnectionState,
    InputDevice,
    InputSample,
)

__all__ = ["BUTTON_NAMES", "Button", "ConnectionState", "InputDevice", "InputSample"]
