"""The study application's window: start screen, the participant's screens, the dashboard, the review.

The window only shows screens and wires signals; notices meant for the operator go to the
dashboard, not the participant's screen (``UiSettings.operator_notices_on_participant_screen``); the session's sequence is ``SessionFlow``
and every record goes through the study core. F11 toggles full screen, Ctrl+D the operator
dashboard, Ctrl+Q (or closing the window) quits after a confirmation and leaves a running
session resumable. Closing always stops the training thread before the window goes.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from pathlib import Path
from typing import Any

from PySide6.QtCore import Qt, QTimer, Signal
from PySide6.QtGui import QCloseEvent, QKeySequence, QShortcut
from PySide6.QtWidgets import QLabel, QMainWindow, QMessageBox, QStackedWidget, QVBoxLayout, QWidget

from agsa.errors import UserError
from app.core.devices.keyboard import KeyboardDevice
from app.ui.backend import SessionBackend
from app.ui.dashboard import Dashboard
from app.ui.driving_controller import DrivingController
from app.ui.driving_screen import DrivingScreen
from app.ui.keys import key_label
from app.ui.review_screen import ReviewScreen
from app.ui.session_flow import SessionFlow
from app.ui.settings import UiSettings
from app.ui.start_screen import NewSessionRequest, StartScreen

log = logging.getLogger("app.ui.window")


class MainWindow(QMainWindow):
    """One window; screens are swapped in a stack."""

    sig_flow_started = Signal(object)
    """(SessionFlow): a session began (the simulated participant attaches here)."""

    def __init__(self, store: Any, protocol_paths: list[Path] | None = None, settings: UiSettings | None = None,
                 train: bool = True, overrides: dict[str, Any] | None = None, keyboard: KeyboardDevice | None = None,
                 device: Any = None, confirm: Callable[[str, str], bool] | None = None, seed: int = 0) -> None:
        super().__init__()
        self.setWindowTitle("AGSA Study")
        self.resize(1400, 900)
        self.store = store
        self.settings = settings or UiSettings()
        self.train = train
        self.overrides = overrides or {}
        self.seed = seed
        self.confirm = confirm or self._confirm_dialog
        self.keyboard = keyboard or KeyboardDevice()
        self.keyboard.start()
        self.device = device or self.keyboard
        self.flow: SessionFlow | None = None
        self._env: Any = None
        self.dashboard = Dashboard(self.settings.dashboard_refresh_ms)
        self.dashboard.sig_pause_clicked.connect(self._operator_pause)
        self.dashboard.sig_stop_clicked.connect(self.request_quit)
        from app.ui.sound import AlertSound

        self.sound = AlertSound()
        central = QWidget()
        lay = QVBoxLayout(central)
        lay.setContentsMargins(0, 0, 0, 0)
        self.operator_banner = QLabel("")
        self.operator_banner.setObjectName("banner")
        self.operator_banner.setVisible(False)
        self.operator_banner.setWordWrap(True)
        lay.addWidget(self.operator_banner)
        self.stack = QStackedWidget()
        lay.addWidget(self.stack)
        self.setCentralWidget(central)
        self.start_screen = StartScreen(store, protocol_paths, confirm=self.confirm)
        self.start_screen.sig_start.connect(self.start_session)
        self.start_screen.sig_resume.connect(self.resume_session)
        self.start_screen.sig_export.connect(self.export)
        self.start_screen.sig_report.connect(self.report)
        self.start_screen.sig_review.connect(self.show_review)
        self.stack.addWidget(self.start_screen)
        self.driving = DrivingScreen(self.keyboard)
        self.stack.addWidget(self.driving)
        self.review: ReviewScreen | None = None
        """The operator's review screen, built on first use (reachable from the start screen only)."""
        self._flow_widget: QWidget | None = None
        self.screen_name = "start"
        # Wheel/CAN buttons on the screens outside driving (where nobody else polls the device).
        self._idle_connected: set[int] = set()
        self.idle_timer = QTimer(self)
        self.idle_timer.setInterval(50)
        self.idle_timer.timeout.connect(self._poll_idle_device)
        self.idle_timer.start()
        QShortcut(QKeySequence(Qt.Key_F11), self, activated=self.toggle_full_screen)
        QShortcut(QKeySequence("Ctrl+D"), self, activated=self.toggle_dashboard)
        QShortcut(QKeySequence("Ctrl+Q"), self, activated=self.request_quit)

    # -- helpers --------------------------------------------------------------------------------
    def key_of(self, control: str) -> str:
        keys = self.keyboard.cfg.keys.get(control, ())
        labels = list(dict.fromkeys(key_label(k) for k in keys))
        return " / ".join(labels[:2]) or control

    def env_for(self, protocol: Any) -> Any:
        """The one simulator of this process, rebuilt only when the protocol's maps differ."""
        return self.env_for_config(protocol.env_config())

    def env_for_config(self, cfg: Any, split: str | None = None) -> Any:
        """``env_for`` by map configuration; ``split`` switches to the training or test maps."""
        if self._env is not None and self._env.cfg != cfg:
            self._env.close()
            self._env = None
        if self._env is None:
            from agsa.sim.env import DrivingEnv

            self._env = DrivingEnv(cfg, split="train", seed=self.seed)
        if split is not None:
            self._env.use_split(split)
        return self._env

    def toggle_full_screen(self) -> None:
        self.showNormal() if self.isFullScreen() else self.showFullScreen()

    def toggle_dashboard(self) -> None:
        self.dashboard.setVisible(not self.dashboard.isVisible())

    def _confirm_dialog(self, title: str, text: str) -> bool:
        return QMessageBox.question(self, title, text, QMessageBox.Yes | QMessageBox.No,
                                    QMessageBox.No) == QMessageBox.Yes

    def show_screen(self, name: str, widget: Any) -> None:
        self.screen_name = name
        if isinstance(widget, DrivingController):
            self.driving.attach(widget)
            target: QWidget = self.driving
        else:
            target = widget
            if self._flow_widget is not None:
                self.stack.removeWidget(self._flow_widget)
                self._flow_widget.deleteLater()
            self._flow_widget = widget
            self.stack.addWidget(widget)
        self.stack.setCurrentWidget(target)
        target.setFocus(Qt.OtherFocusReason)

    # -- wheel buttons outside the driving screen ------------------------------------------------
    IDLE_BUTTON_KEYS = {"confirm": Qt.Key_Return, "yes": Qt.Key_Right, "better": Qt.Key_Right,
                        "no": Qt.Key_Left, "worse": Qt.Key_Left, "same": Qt.Key_Down, "hand_back": Qt.Key_Up}
    """Device button -> the key it stands for on consent, instructions and questionnaire screens."""

    def _poll_idle_device(self) -> None:
        dev = self.device
        if dev is self.keyboard or getattr(dev, "kind", "") == "simulated" or self.screen_name == "driving":
            return
        if id(dev) not in self._idle_connected:
            dev.sig_button.connect(self.on_idle_button)
            self._idle_connected.add(id(dev))
        if getattr(dev, "connected", False):
            dev.poll()  # emits sig_button for new presses

    def on_idle_button(self, name: str, _t: float = 0.0) -> None:
        """A wheel button on a participant screen.

        A screen that knows the buttons (``press_button``: text screens, yes/no prompts) gets
        the name, so e.g. 'no' declines consent; otherwise the button stands for its key
        (Enter, arrows), which answers questionnaires.
        """
        widget = self._flow_widget
        if widget is None or self.screen_name == "driving" or self.stack.currentWidget() is not widget:
            return
        for target in (widget, widget.focusProxy()):
            press = getattr(target, "press_button", None)
            if press is not None and press(name):
                return
        key = self.IDLE_BUTTON_KEYS.get(name)
        if key is None:
            return
        from PySide6.QtCore import QEvent
        from PySide6.QtGui import QKeyEvent
        from PySide6.QtWidgets import QApplication

        for kind in (QEvent.KeyPress, QEvent.KeyRelease):
            QApplication.sendEvent(widget, QKeyEvent(kind, key, Qt.NoModifier))

    # -- sessions -------------------------------------------------------------------------------
    def start_session(self, req: NewSessionRequest) -> None:
        backend = SessionBackend(self.store, req.protocol, req.participant_id, req.operator, seed=self.seed,
                                 env_factory=self.env_for)
        backend.add_note(req.notes)
        self._run(backend)

    def resume_session(self, session_id: int) -> None:
        row = self.store.session(session_id)
        proto = next((p for p in self.start_screen.protocols if row and p.sha256 == row["protocol_sha256"]), None)
        if row is None or proto is None:
            self.start_screen.error.setText(
                f"Session {session_id} used a protocol file that is no longer in study_protocols/ "
                "(its exact text is stored in the database)."
            )
            return
        try:
            backend = SessionBackend(self.store, proto, row["participant_id"], row.get("operator") or "",
                                     seed=self.seed, session_id=session_id, env_factory=self.env_for)
        except UserError as exc:  # e.g. another live process owns the session
            self.start_screen.error.setText(str(exc))
            return
        self._run(backend)

    def _run(self, backend: SessionBackend) -> None:
        self.flow = SessionFlow(backend, self, self.device, self.keyboard, self.settings, self.train, self.overrides)
        self.flow.sig_screen.connect(self.show_screen)
        self.flow.sig_finished.connect(self._on_flow_finished)
        self.flow.sig_training_error.connect(self.show_training_error)
        self.flow.sig_controller.connect(self._wire_controller)
        self.flow.sig_evaluation.connect(self.dashboard.on_evaluation)
        self.dashboard.reset(f"{backend.participant_id} · session {backend.session_id} · {backend.protocol.name}")
        self.sig_flow_started.emit(self.flow)
        self.flow.start()

    def _wire_controller(self, c: DrivingController) -> None:
        c.sig_events.connect(self.dashboard.on_events)
        c.sig_alert.connect(self.sound.play)
        c.sig_prompt_timeout.connect(self.show_prompt_timeout)
        c.sig_phase.connect(self._clear_prompt_timeout)
        c.sig_pause.connect(lambda paused, _by, _t: self.dashboard.set_paused(paused))
        if c.training is not None:
            c.training.sig_progress.connect(self.dashboard.on_train_stats)
            self.dashboard.set_training("running")
        else:
            self.dashboard.set_training("off (practice)" if c.block.practice else "off")

    def _operator_pause(self) -> None:
        c = self.flow.controller if self.flow else None
        if c is None:
            return
        c.resume("operator") if c.paused else c.pause("operator")

    def show_training_error(self, message: str) -> None:
        self.dashboard.show_error(message)
        first = message.strip().splitlines()[0] if message.strip() else "unknown error"
        self._notify_operator(f"Operator: background training failed ({first}). Driving continues "
                              "without learning; see the dashboard and the log.")

    def show_prompt_timeout(self, phase: str, seconds: float) -> None:
        """The protocol's prompt_timeout_s passed without an answer: tell the operator, answer nothing."""
        what = {"alert": "has not taken over", "ask_evaluation": "has not answered the evaluation question",
                "ask_preference": "has not answered the comparison question"}.get(phase, "has not answered")
        self._prompt_banner = (f"Operator: the participant {what} for {seconds:g} s. The prompt stays until "
                               "answered; please check on them.")
        self._notify_operator(self._prompt_banner)

    def _notify_operator(self, text: str) -> None:
        """A notice for the operator: on the dashboard (shown if it was closed, without taking the
        participant's keyboard focus), and above the participant's screen only if the settings say so."""
        self.dashboard.show_notice(text)
        self.dashboard.show()
        self.dashboard.raise_()
        if self.settings.operator_notices_on_participant_screen:
            self.operator_banner.setText(text)
            self.operator_banner.setVisible(True)

    def _clear_prompt_timeout(self, phase: str, _info: dict) -> None:
        """Hide the timeout banner once the prompt is answered (other banners stay)."""
        if phase in DrivingController.PROMPT_PHASES or phase == "paused":
            return
        if getattr(self, "_prompt_banner", None):
            if self.dashboard.notice.text() == self._prompt_banner:
                self.dashboard.clear_notice()
            if self.operator_banner.text() == self._prompt_banner:
                self.operator_banner.setVisible(False)
            self._prompt_banner = None

    def _on_flow_finished(self, status: str) -> None:
        log.info("session finished: %s", status)
        if self.flow is not None:
            # Interrupted sessions of this process must be listed for resuming too.
            self.store.own_sessions.discard(self.flow.backend.session_id)
        self.flow = None
        self.driving.detach()
        self.start_screen.refresh()
        self.stack.setCurrentWidget(self.start_screen)
        self.screen_name = "start"

    # -- review (operator only) -------------------------------------------------------------------
    def show_review(self) -> ReviewScreen | None:
        """The review screen; refused while a session runs (the participant's screens never show it)."""
        if self.flow is not None:
            self.start_screen.status.setText("Finish or interrupt the running session before reviewing episodes.")
            return None
        if self.review is None:
            self.review = ReviewScreen(self.store, self.env_for_config)
            self.review.sig_back.connect(self.leave_review)
            self.stack.addWidget(self.review)
        self.review.refresh()
        self.stack.setCurrentWidget(self.review)
        self.screen_name = "review"
        self.review.setFocus(Qt.OtherFocusReason)
        return self.review

    def leave_review(self) -> None:
        if self.review is not None:
            self.review.close_episode()
        if self._env is not None:
            self._env.use_split("train")  # where a session expects it
        self.stack.setCurrentWidget(self.start_screen)
        self.screen_name = "start"

    # -- export / report ------------------------------------------------------------------------
    def _out_dir(self, kind: str) -> Path:
        """A new folder next to the database, e.g. data/exports/20261213-120501 (never overwritten)."""
        import time

        base = Path(getattr(self.store, "path", "data")).parent / kind
        base.mkdir(parents=True, exist_ok=True)
        return base / time.strftime("%Y%m%d-%H%M%S")

    def export(self) -> Path | None:
        from app.core.export import export

        out = self._out_dir("exports")
        try:
            res = export(self.store, out)
        except UserError as exc:
            self.start_screen.status.setText(f"Export failed: {exc}")
            return None
        self.start_screen.status.setText(f"Exported {len(res.participants)} participant(s), {res.files} files "
                                         f"to {res.out}")
        return res.out

    def report(self) -> Path | None:
        import argparse

        from PySide6.QtCore import QUrl
        from PySide6.QtGui import QDesktopServices

        from app.core.commands import report as report_cmd

        out = self._out_dir("reports")
        p = argparse.ArgumentParser()
        report_cmd.add_arguments(p)
        try:
            report_cmd.run(p.parse_args(["--db", str(self.store.path), "--out", str(out)]))
        except UserError as exc:
            self.start_screen.status.setText(f"Report failed: {exc}")
            return None
        index = out / "index.html"
        self.start_screen.status.setText(f"Report written to {index}")
        QDesktopServices.openUrl(QUrl.fromLocalFile(str(index)))
        return index

    # -- quitting -------------------------------------------------------------------------------
    def request_quit(self) -> None:
        self.close()

    def terminate(self) -> None:
        """Quit without asking (SIGTERM, app/ui/launch.py): the running session is marked interrupted, as a
        confirmed quit marks it, and every timer and thread stops; the simulator is left to the process's end
        (its close takes seconds and holds nothing of the study's)."""
        if self.flow is not None and not self.flow.done:
            self.flow.finish("interrupted")
        self._env = None
        self.shutdown()

    def closeEvent(self, event: QCloseEvent) -> None:  # noqa: N802 (Qt API)
        flow = self.flow
        if flow is not None and not flow.done:
            c = flow.controller
            if c is not None:
                c.pause("operator")
            if not self.confirm("Quit the session?",
                                "The session will stop here and can be resumed later from the start screen "
                                "(the current block restarts). Quit?"):
                if c is not None:
                    c.resume("operator")
                event.ignore()
                return
            flow.finish("interrupted")
        self.shutdown()
        event.accept()

    def shutdown(self) -> None:
        """Stop every timer and thread this window started; safe to call twice."""
        if self.flow is not None:
            self.flow.stop_block()
            self.flow.backend.close()
            self.flow = None
        self.idle_timer.stop()
        if self.review is not None:
            self.review.close_episode()
        self.dashboard.timer.stop()
        self.dashboard.close()
        self.sound.close()
        self.keyboard.stop()
        if self._env is not None:
            self._env.close()
            self._env = None
