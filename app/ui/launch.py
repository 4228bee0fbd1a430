"""`python main.py app`: the desktop study application (also offscreen, also self-driving).

    python main.py app                                  the lab's app on the screen
    python main.py --offscreen app --participant sim:expert-medium --protocol study_protocols/pilot.toml
                                                        a whole session driven by a simulated participant
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path
from typing import Any

from agsa.errors import UserError
from app.core import cli_args

log = logging.getLogger("app.ui.launch")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--db", type=Path, default=None, help="study database (default data/agsa_study.sqlite)")
    p.add_argument("--protocol", type=Path, action="append", default=None,
                   help="protocol file(s) to offer (default: every file in study_protocols/)")
    p.add_argument("--profile", default=None,
                   help="a simulated participant profile (e.g. expert-medium) drives a whole session through the screens")
    p.add_argument("--participant", default=None, metavar="ID",
                   help="with --profile: the ID to register (--participant sim:<profile> is the old form of "
                        "--profile, kept for one release)")
    p.add_argument("--participant-id", default=None, metavar="ID",
                   help="the old name of --participant, kept for one release")
    p.add_argument("--block-steps", type=cli_args.block_steps, default=None, help="override every condition block's length")
    p.add_argument("--practice-steps", type=cli_args.practice_steps, default=None, help="override the practice block's length")
    p.add_argument("--control-hz", type=cli_args.float_in(0.0, 100.0, lo_open=True), default=None, help="override the wall-clock control rate")
    p.add_argument("--no-training", action="store_true", help="do not train during blocks (demos)")
    p.add_argument("--fullscreen", action="store_true", help="start full screen (F11 toggles)")
    p.add_argument("--dashboard", action="store_true", help="open the operator dashboard window at start")
    p.add_argument("--seed", type=cli_args.seed, default=0)


def sim_profile(args: argparse.Namespace) -> str | None:
    """``sim:<profile>`` of the simulated participant, from ``--profile`` or the old ``--participant sim:...``.

    One vocabulary across commands (issue 25): ``--participant`` is an ID, ``--profile`` a profile.
    """
    old = args.participant if (args.participant or "").startswith("sim:") else None
    if old is None and args.participant is not None:
        args.participant_id = args.participant
    profile = args.profile or old
    if profile is None:
        if args.participant_id is not None:
            raise UserError("--participant ID registers a simulated participant: give --profile too "
                            "(e.g. --profile expert-medium)")
        return None
    return profile if profile.startswith("sim:") else f"sim:{profile}"


def build(args: argparse.Namespace):
    """Create the QApplication, the store and the main window (and the simulated participant)."""
    import torch

    # Leave the second core to the interface and the simulator: the worker uses one thread.
    torch.set_num_threads(1)
    from PySide6.QtWidgets import QApplication

    if QApplication.instance() is None:
        # Qt aborts the process (SIGABRT) when no platform plugin loads; say why in one line instead.
        from app.ui.qt_platform import check_platform

        check_platform()

    from app.core.storage import DEFAULT_DB, StudyStore
    from app.ui import theme
    from app.ui.main_window import MainWindow
    from app.ui.qt_messages import route_qt_messages
    from app.ui.settings import UiSettings

    route_qt_messages()
    app = QApplication.instance() or QApplication(sys.argv[:1])
    theme.apply(app)
    db = args.db or DEFAULT_DB
    db.parent.mkdir(parents=True, exist_ok=True)
    store = StudyStore(db)
    overrides = {"block_steps": args.block_steps, "practice_steps": args.practice_steps,
                 "control_hz": args.control_hz}
    sim = sim_profile(args)
    settings = UiSettings(countdown_tick_ms=200) if sim else UiSettings()
    window_kwargs = dict(store=store, protocol_paths=args.protocol, settings=settings, train=not args.no_training,
                         overrides=overrides, seed=args.seed)
    bot = None
    if sim:
        from app.ui.sim_bot import SimBot

        window = MainWindow(**window_kwargs, confirm=lambda _t, _m: True)
        bot = SimBot(window, sim, seed=args.seed)
        window.device = bot.device
    else:
        window = MainWindow(**window_kwargs)
    return app, store, window, bot


def check_inputs(args: argparse.Namespace) -> None:
    """Every file named on the command line, checked before Qt starts (issue 25: a missing protocol was
    a traceback in a Qt slot, then a segfault in Qt's teardown, exit 139). A malformed protocol among
    the shipped ones (none named) is shown on the start screen instead, and the others stay usable."""
    from app.core.protocol import load_protocol
    from app.core.storage import DEFAULT_DB, StudyStore

    for path in args.protocol or []:
        load_protocol(path)
    StudyStore.check_writable(args.db or DEFAULT_DB)
    sim_profile(args)


def quit_on_sigterm(window: Any, store: Any) -> Any:
    """SIGTERM (``kill``, a process manager, a logout) ends the app as a confirmed quit does, without the
    question: the running session is marked interrupted (resumable from the start screen), every thread and
    timer stops, the database is flushed and closed, then the process exits at once with 143. Before, the app
    went on running (a handler installed by a library never got a turn). Python runs a signal handler only
    between bytecodes and Qt's event loop is C++, so a 200 ms timer gives the interpreter a turn. The exit
    skips MetaDrive's and Qt's teardown (8-9 s measured, more than a container's 10 s grace period leaves once
    the session is closed; nothing of the study's is in it). Returns that timer."""
    import os
    import signal

    from PySide6.QtCore import QTimer

    def terminate() -> None:
        window.terminate()
        store.close()
        print(f"terminated (SIGTERM); the session is interrupted and resumable, everything recorded is in "
              f"{store.path}", file=sys.stderr, flush=True)
        sys.stdout.flush()
        os._exit(143)

    signal.signal(signal.SIGTERM, lambda _signum, _frame: QTimer.singleShot(0, terminate))
    heartbeat = QTimer()
    heartbeat.timeout.connect(lambda: None)
    heartbeat.start(200)
    return heartbeat


def run(args: argparse.Namespace) -> int:
    check_inputs(args)
    app, store, window, bot = build(args)
    window.showFullScreen() if args.fullscreen else window.show()
    if args.dashboard or bot is not None:
        window.dashboard.show()
    status = {"value": ""}
    if bot is not None:
        from PySide6.QtCore import QTimer

        def started() -> None:
            screen = window.start_screen
            if args.participant_id:
                screen.id_edit.setText(args.participant_id)
            screen.operator_edit.setText("sim")
            if not screen.start_button.isEnabled():
                # Raised in a Qt slot, this would only be logged; the session cannot start: end the app.
                status["refused"] = (screen.protocol_error.text() or screen.error.text()
                                     or "the start screen refused to start the session")
                app.exit(2)
                return
            screen.start_button.click()

        def finished(st: str) -> None:
            status["value"] = st
            QTimer.singleShot(0, window.close)

        window.sig_flow_started.connect(lambda flow: flow.sig_finished.connect(finished))
        QTimer.singleShot(0, started)
    def excepthook(etype, value, tb) -> None:
        # An exception in a Qt slot would otherwise be printed and ignored, leaving a hung session.
        log.error("unhandled error in the interface", exc_info=(etype, value, tb))
        if bot is not None:
            status["value"] = f"error: {etype.__name__}: {value}"
            app.exit(1)

    sys.excepthook = excepthook
    heartbeat = quit_on_sigterm(window, store)
    try:
        app.exec()
    finally:
        heartbeat.stop()
        window.shutdown()
        store.close()
    if status.get("refused"):
        raise UserError(status["refused"])
    if bot is not None:
        print(f"session {status['value'] or 'ended'}; database: {store.path}")
        return 0 if status["value"] == "completed" else 1
    return 0

