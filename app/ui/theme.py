"""Look and feel of the study application: large, readable type and high contrast.

Participants read prompts at arm's length while their hands are on keys or a wheel, so the
base size is large and every screen uses the same few sizes and colours (defined only here).
"""

from __future__ import annotations

from PySide6.QtGui import QColor, QFont
from PySide6.QtWidgets import QApplication

BASE_PT = 16
"""Body text point size."""
TITLE_PT = 30
"""Screen titles."""
PROMPT_PT = 26
"""Questions asked during driving."""

BG = "#1e2126"
FG = "#f2f2f2"
MUTED = "#a8b0ba"
ACCENT = "#3d8bfd"
AGENT = "#3d8bfd"
"""Colour that means 'the agent is driving'."""
HUMAN = "#ffb020"
"""Colour that means 'you are driving'."""
ALERT = "#e5484d"
OK = "#30a46c"


def qcolor(hex_: str, alpha: int = 255) -> QColor:
    c = QColor(hex_)
    c.setAlpha(alpha)
    return c


def font(pt: int, bold: bool = False) -> QFont:
    f = QFont()
    f.setPointSize(pt)
    f.setBold(bold)
    return f


STYLESHEET = f"""
QWidget {{ background: {BG}; color: {FG}; font-size: {BASE_PT}pt; }}
QLabel#title {{ font-size: {TITLE_PT}pt; font-weight: bold; }}
QLabel#subtitle {{ font-size: {BASE_PT + 2}pt; color: {MUTED}; }}
QLabel#prompt {{ font-size: {PROMPT_PT}pt; font-weight: bold; }}
QLabel#hint {{ color: {MUTED}; font-size: {BASE_PT - 2}pt; }}
QLabel#error {{ color: {ALERT}; font-weight: bold; }}
QLabel#banner {{ background: {ALERT}; color: white; font-weight: bold; padding: 8px; }}
QLabel#notice {{ background: {HUMAN}; color: black; font-weight: bold; padding: 8px; }}
QPushButton {{
    background: #2c313a; border: 2px solid #454c57; border-radius: 8px;
    padding: 10px 22px; min-height: 32px;
}}
QPushButton:focus {{ border: 3px solid {ACCENT}; }}
QPushButton:checked {{ background: {ACCENT}; border-color: white; color: white; font-weight: bold; }}
QPushButton:disabled {{ color: #6b7280; border-color: #343a43; }}
QPushButton#primary {{ background: {ACCENT}; color: white; font-weight: bold; }}
QPushButton#primary:disabled {{ background: #2c313a; color: #6b7280; }}
QPushButton#danger {{ background: #5a2326; }}
QLineEdit, QComboBox, QPlainTextEdit, QListWidget, QSpinBox {{
    background: #2a2f36; border: 2px solid #454c57; border-radius: 6px; padding: 6px;
}}
QLineEdit:focus, QComboBox:focus, QPlainTextEdit:focus, QListWidget:focus {{ border-color: {ACCENT}; }}
QGroupBox {{ border: 1px solid #454c57; border-radius: 8px; margin-top: 18px; padding: 12px; }}
QGroupBox::title {{ subcontrol-origin: margin; left: 12px; color: {MUTED}; }}
QTextBrowser {{ background: #252a31; border: none; padding: 16px; font-size: {BASE_PT + 2}pt; }}
"""


def apply(app: QApplication) -> None:
    """Install the stylesheet and base font on the application."""
    app.setStyle("Fusion")
    app.setFont(font(BASE_PT))
    app.setStyleSheet(STYLESHEET)
