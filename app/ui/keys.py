"""Qt key events -> the lower-case key names the Qt-free keyboard device is configured with."""

from __future__ import annotations

from PySide6.QtCore import Qt
from PySide6.QtGui import QKeyEvent

_NAMED = {
    Qt.Key_Left: "left",
    Qt.Key_Right: "right",
    Qt.Key_Up: "up",
    Qt.Key_Down: "down",
    Qt.Key_Space: "space",
    Qt.Key_Return: "return",
    Qt.Key_Enter: "enter",
    Qt.Key_Escape: "escape",
    Qt.Key_Tab: "tab",
    Qt.Key_Backspace: "backspace",
    Qt.Key_Shift: "shift",
    Qt.Key_Control: "control",
    Qt.Key_PageUp: "pageup",
    Qt.Key_PageDown: "pagedown",
    Qt.Key_F11: "f11",
}


def qt_key_name(event: QKeyEvent) -> str:
    """'a', '1', 'left', 'space', 'return' ...; '' for keys with no name."""
    key = event.key()
    if key in _NAMED:
        return _NAMED[key]
    if Qt.Key_A <= key <= Qt.Key_Z or Qt.Key_0 <= key <= Qt.Key_9:
        return chr(key).lower()
    if Qt.Key_F1 <= key <= Qt.Key_F12:
        return f"f{key - Qt.Key_F1 + 1}"
    return event.text().lower()


def key_label(name: str) -> str:
    """How a key name is printed on screen: 'space' -> 'Space', 'y' -> 'Y'."""
    return {"return": "Enter", "escape": "Esc", "pageup": "PgUp", "pagedown": "PgDn"}.get(
        name, name.upper() if len(name) == 1 else name.capitalize()
    )
