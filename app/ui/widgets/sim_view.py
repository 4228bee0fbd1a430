"""The simulation view: MetaDrive's heading-up top-down frame with the driving read-outs.

Paints a numpy RGB frame (from ``DrivingEnv.topdown_frame``) scaled to the widget, plus:
who is in control (colour-coded badge), speed, the navigation direction, the gating agent's
intervention tendency as a live meter, an optional countdown, an alert banner and a pause
veil. The widget holds no simulation state: the driving controller pushes ``ViewState``.
"""

from __future__ import annotations

import math
import time
from collections import deque
from dataclasses import dataclass, replace

import numpy as np
from PySide6.QtCore import QPointF, QRectF, Qt
from PySide6.QtGui import QImage, QPainter, QPaintEvent, QPen, QPolygonF
from PySide6.QtWidgets import QSizePolicy, QWidget

from app.ui import theme


@dataclass(frozen=True)
class ViewState:
    """Everything the view shows besides the frame."""

    controller: str = "agent"
    """'agent' or 'human'."""
    speed_kmh: float = 0.0
    nav: str = "forward"
    """'forward' | 'left' | 'right': the route's next manoeuvre."""
    tendency: float | None = None
    """Gate intervention tendency in [0, 1] (sigmoid of Q_g(s,1) - Q_g(s,0)); None hides the meter."""
    countdown: str = ""
    """Large centred text, e.g. '3' before the agent drives again, or 'Steps left: 2'."""
    banner: str = ""
    """Red alert banner text (takeover request)."""
    veil: str = ""
    """Dim the scene and show this text (pause)."""
    block_label: str = ""
    """Top-left caption, e.g. 'Practice' or 'Block 2 of 3'."""
    footer: str = ""
    """Bottom key hints."""
    badge: str = ""
    """Top badge text; '' = who drives, as the participant is told ('YOU ARE DRIVING' ...)."""


class SimView(QWidget):
    """Paints the latest frame and the read-outs; ``show_frame`` is cheap (no copy into Qt)."""

    def __init__(self, parent=None):
        super().__init__(parent)
        self.setSizePolicy(QSizePolicy.Expanding, QSizePolicy.Expanding)
        self.setMinimumSize(480, 480)
        self.setFocusPolicy(Qt.NoFocus)
        self.state = ViewState()
        self._frame: np.ndarray | None = None
        self._image: QImage | None = None
        self.frames_painted = 0
        self.paint_times: deque[float] = deque(maxlen=20_000)
        """time.perf_counter() at the end of each paint (frame-interval benchmark)."""

    def show_frame(self, frame: np.ndarray | None, state: ViewState | None = None) -> None:
        if frame is not None:
            self._frame = np.ascontiguousarray(frame[:, :, :3], dtype=np.uint8)
            h, w, _ = self._frame.shape
            # QImage views the numpy buffer; self._frame keeps it alive until the next frame.
            self._image = QImage(self._frame.data, w, h, 3 * w, QImage.Format_RGB888)
        if state is not None:
            self.state = state
        self.update()

    def set_state(self, **changes) -> None:
        self.state = replace(self.state, **changes)
        self.update()

    # -- painting ---------------------------------------------------------------------------
    def paintEvent(self, _e: QPaintEvent) -> None:  # noqa: N802 (Qt API)
        p = QPainter(self)
        p.setRenderHint(QPainter.Antialiasing)
        p.fillRect(self.rect(), theme.qcolor("#101215"))
        s = self.state
        side = min(self.width(), self.height())
        scene = QRectF((self.width() - side) / 2, (self.height() - side) / 2, side, side)
        if self._image is not None:
            p.drawImage(scene, self._image)
        else:
            p.setPen(theme.qcolor(theme.MUTED))
            p.drawText(scene, Qt.AlignCenter, "Loading the road ...")
        human = s.controller == "human"
        colour = theme.HUMAN if human else (theme.ALERT if s.controller == "alert" else theme.AGENT)
        # control badge: a coloured frame around the scene and a label
        p.setPen(QPen(theme.qcolor(colour), 6))
        p.setBrush(Qt.NoBrush)
        p.drawRect(scene.adjusted(3, 3, -3, -3))
        label = s.badge or ("YOU ARE DRIVING" if human else ("AGENT ASKS FOR HELP" if s.banner else "AGENT IS DRIVING"))
        p.setFont(theme.font(theme.BASE_PT + 4, bold=True))
        bw = max(340, p.fontMetrics().horizontalAdvance(label) + 48)
        badge = QRectF(scene.center().x() - bw / 2, scene.top() + 12, bw, 48)
        p.setPen(Qt.NoPen)
        p.setBrush(theme.qcolor(theme.ALERT if (s.banner and not human) else colour, 230))
        p.drawRoundedRect(badge, 10, 10)
        p.setPen(theme.qcolor("black" if human else "white"))
        p.drawText(badge, Qt.AlignCenter, label)
        self._paint_readouts(p, scene)
        if s.tendency is not None:
            self._paint_meter(p, scene, s.tendency)
        if s.block_label:
            p.setPen(theme.qcolor("white"))
            p.setFont(theme.font(theme.BASE_PT, bold=True))
            p.drawText(QRectF(scene.left() + 16, scene.top() + 16, 260, 30), Qt.AlignLeft, s.block_label)
        if s.banner:
            band = QRectF(scene.left(), scene.center().y() - 110, scene.width(), 90)
            p.setPen(Qt.NoPen)
            p.setBrush(theme.qcolor(theme.ALERT, 235))
            p.drawRect(band)
            p.setPen(theme.qcolor("white"))
            p.setFont(theme.font(theme.PROMPT_PT, bold=True))
            p.drawText(band, Qt.AlignCenter | Qt.TextWordWrap, s.banner)
        if s.veil:
            p.fillRect(scene, theme.qcolor("#000000", 170))
            p.setPen(theme.qcolor("white"))
            p.setFont(theme.font(theme.TITLE_PT, bold=True))
            p.drawText(scene, Qt.AlignCenter | Qt.TextWordWrap, s.veil)
        if s.countdown:
            big = len(s.countdown) <= 3
            p.setFont(theme.font(theme.TITLE_PT + (24 if big else 0), bold=True))
            tw = p.fontMetrics().horizontalAdvance(s.countdown) + 60
            r = QRectF(scene.center().x() - tw / 2, scene.center().y() + 70, tw, 80)
            p.setBrush(theme.qcolor("#000000", 170))
            p.setPen(Qt.NoPen)
            p.drawRoundedRect(r, 12, 12)
            p.setPen(theme.qcolor("white"))
            p.drawText(r, Qt.AlignCenter, s.countdown)
        if s.footer:
            p.setPen(theme.qcolor(theme.FG))
            p.setFont(theme.font(theme.BASE_PT - 2))
            r = QRectF(scene.left(), scene.bottom() - 34, scene.width(), 30)
            p.fillRect(r, theme.qcolor("#000000", 150))
            p.drawText(r, Qt.AlignCenter, s.footer)
        p.end()
        self.frames_painted += 1
        self.paint_times.append(time.perf_counter())

    def _paint_readouts(self, p: QPainter, scene: QRectF) -> None:
        s = self.state
        box = QRectF(scene.right() - 170, scene.bottom() - 180, 154, 136)
        p.setPen(Qt.NoPen)
        p.setBrush(theme.qcolor("#000000", 150))
        p.drawRoundedRect(box, 10, 10)
        p.setPen(theme.qcolor("white"))
        p.setFont(theme.font(theme.TITLE_PT, bold=True))
        p.drawText(QRectF(box.left(), box.top() + 4, box.width(), 44), Qt.AlignCenter, f"{s.speed_kmh:.0f}")
        p.setFont(theme.font(theme.BASE_PT - 3))
        p.drawText(QRectF(box.left(), box.top() + 46, box.width(), 20), Qt.AlignCenter, "km/h")
        # route direction arrow
        c = QPointF(box.center().x(), box.bottom() - 34)
        angle = {"left": -55.0, "right": 55.0}.get(s.nav, 0.0)
        a = math.radians(angle)
        pts = [(0, -24), (14, 0), (5, 0), (5, 22), (-5, 22), (-5, 0), (-14, 0)]
        poly = QPolygonF(
            [QPointF(c.x() + x * math.cos(a) - y * math.sin(a), c.y() + x * math.sin(a) + y * math.cos(a)) for x, y in pts]
        )
        p.setBrush(theme.qcolor(theme.OK))
        p.drawPolygon(poly)
        p.setFont(theme.font(theme.BASE_PT - 4))
        label = {"left": "route: left", "right": "route: right"}.get(s.nav, "route: ahead")
        p.drawText(QRectF(box.left(), box.bottom() + 2, box.width(), 20), Qt.AlignCenter, label)

    def _paint_meter(self, p: QPainter, scene: QRectF, tendency: float) -> None:
        t = float(np.clip(tendency, 0.0, 1.0))
        bar = QRectF(scene.left() + 18, scene.top() + 110, 26, scene.height() - 220)
        p.setPen(QPen(theme.qcolor("white"), 2))
        p.setBrush(theme.qcolor("#000000", 150))
        p.drawRoundedRect(bar, 6, 6)
        fill_h = bar.height() * t
        fill = QRectF(bar.left() + 3, bar.bottom() - fill_h, bar.width() - 6, fill_h)
        colour = theme.ALERT if t > 0.5 else (theme.HUMAN if t > 0.25 else theme.OK)
        p.setPen(Qt.NoPen)
        p.setBrush(theme.qcolor(colour))
        p.drawRect(fill)
        mid = bar.top() + bar.height() / 2
        p.setPen(QPen(theme.qcolor("white"), 2, Qt.DashLine))
        p.drawLine(QPointF(bar.left() - 4, mid), QPointF(bar.right() + 4, mid))
        # The label sits on a dark plate: the road view behind it is mostly white.
        p.setFont(theme.font(theme.BASE_PT - 4, bold=True))
        text = "Agent's urge to ask you"
        tw = p.fontMetrics().horizontalAdvance(text) + 16
        plate = QRectF(bar.left() - 4, bar.top() - 30, tw, 24)
        p.setPen(Qt.NoPen)
        p.setBrush(theme.qcolor("#000000", 170))
        p.drawRoundedRect(plate, 6, 6)
        p.setPen(theme.qcolor("white"))
        p.drawText(plate, Qt.AlignCenter, text)
