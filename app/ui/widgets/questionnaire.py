"""A questionnaire page built from instrument data (the paper's items, NASA-TLX, ...).

No item has a default; submitting with an item unanswered jumps to it and says so. The item
order shown and each item's time to first answer are reported with the answers (jsPsych
records both). Keyboard: Up/Down (or Tab) choose the item, Left/Right or a digit set its
value, Enter submits. The scale is painted, not a QSlider, because a slider always has a value.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

from PySide6.QtCore import QRectF, Qt, Signal
from PySide6.QtGui import QKeyEvent, QMouseEvent, QPainter, QPaintEvent, QPen
from PySide6.QtWidgets import QLabel, QPushButton, QScrollArea, QVBoxLayout, QWidget

from app.ui import theme


@dataclass(frozen=True)
class ItemSpec:
    """What the widget needs of one questionnaire item."""

    id: str
    text: str
    minimum: int
    maximum: int
    step: int = 1
    low_anchor: str = ""
    high_anchor: str = ""

    @property
    def values(self) -> list[int]:
        return list(range(self.minimum, self.maximum + 1, self.step))

    @staticmethod
    def from_any(obj: Any) -> ItemSpec:
        """Read an item from the study core's instrument objects or a plain dict."""

        def get(*names: str, default: Any = None) -> Any:
            for n in names:
                if isinstance(obj, dict) and n in obj:
                    return obj[n]
                if hasattr(obj, n):
                    return getattr(obj, n)
            return default

        lo = get("low", "minimum", "min", "scale_min", default=1)
        hi = get("high", "maximum", "max", "scale_max", default=5)
        anchors = get("anchors", default=None)
        return ItemSpec(
            id=str(get("id", "key", "name")),
            text=str(get("text", "prompt", "question")),
            minimum=int(lo),
            maximum=int(hi),
            step=int(get("step", default=1)),
            low_anchor=str(get("anchor_low", "low_anchor", "min_label", default=(anchors[0] if anchors else "")) or ""),
            high_anchor=str(get("anchor_high", "high_anchor", "max_label", default=(anchors[-1] if anchors else "")) or ""),
        )


class ScaleBar(QWidget):
    """A row of answer cells with no default selection."""

    sig_changed = Signal(object)

    def __init__(self, spec: ItemSpec, parent=None):
        super().__init__(parent)
        self.spec = spec
        self.index: int | None = None
        self.active = False
        self.setMinimumHeight(64)
        self.setFocusPolicy(Qt.NoFocus)

    @property
    def value(self) -> int | None:
        return None if self.index is None else self.spec.values[self.index]

    def set_index(self, i: int) -> None:
        n = len(self.spec.values)
        self.index = max(0, min(n - 1, i))
        self.sig_changed.emit(self.value)
        self.update()

    def step(self, delta: int) -> None:
        n = len(self.spec.values)
        self.set_index((n // 2) if self.index is None else self.index + delta)

    def _cell_rects(self) -> list[QRectF]:
        n = len(self.spec.values)
        w = self.width() - 8
        cw = w / n
        return [QRectF(4 + i * cw + 2, 4, cw - 4, self.height() - 30) for i in range(n)]

    def paintEvent(self, _e: QPaintEvent) -> None:  # noqa: N802 (Qt API)
        p = QPainter(self)
        p.setRenderHint(QPainter.Antialiasing)
        values = self.spec.values
        few = len(values) <= 11
        for i, r in enumerate(self._cell_rects()):
            sel = i == self.index
            p.setPen(QPen(theme.qcolor("white" if sel else "#5a626e"), 2))
            p.setBrush(theme.qcolor(theme.ACCENT if sel else "#2c313a"))
            p.drawRoundedRect(r, 6, 6)
            if few or i in (0, len(values) - 1) or sel:
                p.setPen(theme.qcolor("white" if sel else theme.FG))
                p.setFont(theme.font(theme.BASE_PT, bold=sel))
                p.drawText(r, Qt.AlignCenter, str(values[i]))
        p.setPen(theme.qcolor(theme.MUTED))
        p.setFont(theme.font(theme.BASE_PT - 3))
        bottom = QRectF(4, self.height() - 24, self.width() - 8, 22)
        p.drawText(bottom, Qt.AlignLeft | Qt.AlignVCenter, self.spec.low_anchor)
        p.drawText(bottom, Qt.AlignRight | Qt.AlignVCenter, self.spec.high_anchor)
        if self.active:
            p.setPen(QPen(theme.qcolor(theme.ACCENT), 3))
            p.setBrush(Qt.NoBrush)
            p.drawRect(self.rect().adjusted(1, 1, -2, -2))
        p.end()

    def mousePressEvent(self, e: QMouseEvent) -> None:  # noqa: N802 (Qt API)
        for i, r in enumerate(self._cell_rects()):
            if r.contains(e.position()):
                self.set_index(i)
                return


class QuestionnairePage(QWidget):
    """All items of one instrument on one page; emits sig_submitted(answers, meta)."""

    sig_submitted = Signal(dict, dict)
    """(answers {item_id: value}, meta {"order": [ids], "rt_s": {id: s}, "duration_s": s})."""

    def __init__(self, title: str, items: list[ItemSpec], intro: str = "", parent=None):
        super().__init__(parent)
        self.setFocusPolicy(Qt.StrongFocus)
        self.items = list(items)
        outer = QVBoxLayout(self)
        outer.setContentsMargins(60, 30, 60, 30)
        t = QLabel(title)
        t.setObjectName("title")
        outer.addWidget(t)
        if intro:
            i = QLabel(intro)
            i.setObjectName("subtitle")
            i.setWordWrap(True)
            outer.addWidget(i)
        body = QWidget()
        lay = QVBoxLayout(body)
        lay.setSpacing(10)
        self.bars: list[ScaleBar] = []
        self.labels: list[QLabel] = []
        for n, spec in enumerate(self.items, 1):
            lab = QLabel(f"{n}. {spec.text}")
            lab.setWordWrap(True)
            lay.addWidget(lab)
            bar = ScaleBar(spec)
            bar.sig_changed.connect(lambda _v, k=n - 1: self._answered(k))
            lay.addWidget(bar)
            self.bars.append(bar)
            self.labels.append(lab)
        lay.addStretch(1)
        self.scroll = QScrollArea()
        self.scroll.setWidgetResizable(True)
        self.scroll.setWidget(body)
        self.scroll.setFocusPolicy(Qt.NoFocus)
        outer.addWidget(self.scroll, 1)
        self.error = QLabel("")
        self.error.setObjectName("error")
        outer.addWidget(self.error)
        self.submit_button = QPushButton("Submit  [Enter]")
        self.submit_button.setObjectName("primary")
        self.submit_button.setFocusPolicy(Qt.NoFocus)
        self.submit_button.clicked.connect(self.submit)
        outer.addWidget(self.submit_button, alignment=Qt.AlignRight)
        hint = QLabel("Up/Down: choose a question   Left/Right or a number: answer   Enter: submit")
        hint.setObjectName("hint")
        outer.addWidget(hint)
        self._t0 = time.monotonic()
        self._rt: dict[str, float] = {}
        self._done = False
        self.current = 0
        self._set_current(0)

    def start(self) -> None:
        self._t0 = time.monotonic()

    def _set_current(self, k: int) -> None:
        self.current = max(0, min(len(self.bars) - 1, k))
        for i, b in enumerate(self.bars):
            b.active = i == self.current
            b.update()
        self.scroll.ensureWidgetVisible(self.bars[self.current])

    def _answered(self, k: int) -> None:
        spec = self.items[k]
        self._rt.setdefault(spec.id, time.monotonic() - self._t0)
        self.labels[k].setStyleSheet("")

    def answers(self) -> dict[str, int | None]:
        return {s.id: b.value for s, b in zip(self.items, self.bars)}

    def submit(self) -> bool:
        if self._done:
            return False
        missing = [k for k, b in enumerate(self.bars) if b.value is None]
        if missing:
            self.error.setText(f"Please answer every question ({len(missing)} left).")
            for k in missing:
                self.labels[k].setStyleSheet(f"color: {theme.ALERT};")
            self._set_current(missing[0])
            return False
        self._done = True
        meta = {
            "order": [s.id for s in self.items],
            "rt_s": dict(self._rt),
            "duration_s": time.monotonic() - self._t0,
        }
        self.sig_submitted.emit(self.answers(), meta)
        return True

    def keyPressEvent(self, event: QKeyEvent) -> None:  # noqa: N802 (Qt API)
        key, text = event.key(), event.text()
        bar = self.bars[self.current]
        if key in (Qt.Key_Down, Qt.Key_Tab):
            self._set_current(self.current + 1)
        elif key in (Qt.Key_Up, Qt.Key_Backtab):
            self._set_current(self.current - 1)
        elif key == Qt.Key_Left:
            bar.step(-1)
        elif key == Qt.Key_Right:
            bar.step(+1)
        elif key in (Qt.Key_Return, Qt.Key_Enter):
            self.submit()
        elif text.isdigit() and len(bar.spec.values) <= 10 and int(text) in bar.spec.values:
            bar.set_index(bar.spec.values.index(int(text)))
            if self.current < len(self.bars) - 1:
                self._set_current(self.current + 1)
        else:
            super().keyPressEvent(event)

    def focusNextPrevChild(self, _next: bool) -> bool:  # noqa: N802 - keep Tab for item moves
        return False
