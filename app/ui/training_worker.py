"""Background training: the learner, gating agent and reward model update on a QThread.

superqt-style worker object: ``run()`` loops until aborted, doing a few gradient updates at
a time and reporting on signals (``sig_progress``, ``sig_weights``, ``sig_error``,
``sig_finished``). The trainer owns its networks; the acting side (the loop on the GUI
thread) only ever receives weight *copies* via ``sig_weights`` -> ``loop.load_weights``, so no
module is shared across threads. The worker is the app's ``Updates`` executor
(agsa/block.py): the block runner on the GUI thread decides the schedule and ``submit``s
the updates owed per environment step and when to publish (``BlockSchedule.publish_every``,
the same as headless); the worker runs them and publishes once the updates submitted up to
that point have run. So it never burns the interface's core on updates no new data justifies,
and the only difference from the headless runner is when the updates run. torch gets one
thread here, leaving the other core to the interface and the simulator.

A training exception is caught, logged with its traceback and sent on ``sig_error``; the
worker then stops. It never hangs silently, and ``TrainingThread.stop()`` always joins.
"""

from __future__ import annotations

import logging
import threading
import time
import traceback
import weakref
from typing import Any, Protocol

from PySide6.QtCore import QObject, QThread, Signal

log = logging.getLogger("app.ui.training")
LIVE_THREADS: weakref.WeakSet[TrainingThread] = weakref.WeakSet()
"""Every TrainingThread created (tests assert none is left running)."""


class TrainerLike(Protocol):
    """What the worker needs of agsa.trainer.Trainer."""

    def train(self, n_updates: int) -> Any: ...

    def publish(self) -> Any: ...


class TrainingWorker(QObject):
    """Runs ``trainer.train`` in small chunks between abort/pause checks."""

    sig_progress = Signal(object)
    """(TrainStats): losses of the latest chunk of updates."""
    sig_weights = Signal(object)
    """(ActingWeights): a fresh copy of the acting networks for ``loop.load_weights``."""
    sig_error = Signal(str)
    """(message): a training exception with its traceback; the worker has stopped."""
    sig_finished = Signal()
    """The worker left its loop (aborted or failed)."""

    def __init__(self, trainer: TrainerLike, chunk: int = 8) -> None:
        super().__init__()
        self.trainer = trainer
        self.chunk = chunk
        """Updates per call to trainer.train (between abort checks)."""
        self.updates_done = 0
        self._budget = 0.0
        self._submitted = 0.0
        self._publish_at: float | None = None
        """Publish once updates_done reaches this many (the updates submitted when it was asked)."""
        self._lock = threading.Lock()
        self._wake = threading.Event()
        self._abort = threading.Event()
        self._paused = threading.Event()

    # -- called from the GUI thread --------------------------------------------------------
    def submit(self, n_updates: int, publish: bool) -> None:
        """The block runner's ``Updates.submit``: run n more updates; publish once they have run."""
        with self._lock:
            self._budget += n_updates
            self._submitted += n_updates
            if publish:
                self._publish_at = self._submitted
        self._wake.set()

    def add_budget(self, updates: float) -> None:
        """Allow this many more updates with no publishing asked (benchmarks: train flat out)."""
        with self._lock:
            self._budget += updates
            self._submitted += updates
        self._wake.set()

    def abort(self) -> None:
        self._abort.set()
        self._wake.set()

    def pause(self) -> None:
        self._paused.set()

    def resume(self) -> None:
        self._paused.clear()
        self._wake.set()

    @property
    def budget(self) -> float:
        with self._lock:
            return self._budget

    # -- on the worker thread --------------------------------------------------------------
    def _take(self) -> int:
        with self._lock:
            n = int(min(self.chunk, self._budget))
            self._budget -= n
            return n

    def _publish_due(self) -> bool:
        with self._lock:
            if self._publish_at is None or self.updates_done < self._publish_at:
                return False
            self._publish_at = None
            return True

    def run(self) -> None:
        try:
            import torch

            torch.set_num_threads(1)
        except ImportError:  # pragma: no cover - torch is pinned
            pass
        try:
            while not self._abort.is_set():
                n = 0 if self._paused.is_set() else self._take()
                if n > 0:
                    stats = self.trainer.train(n)
                    with self._lock:
                        self.updates_done += n
                    self.sig_progress.emit(stats)
                if not self._paused.is_set() and self._publish_due():
                    self.sig_weights.emit(self.trainer.publish())
                if n <= 0:
                    self._wake.wait(0.05)
                    self._wake.clear()
                    continue
                time.sleep(0)  # yield the GIL to the interface between chunks
        except Exception as exc:  # any training failure must reach the operator, not kill silently
            log.exception("background training failed")
            self.sig_error.emit(f"{type(exc).__name__}: {exc}\n\n{traceback.format_exc()}")
        finally:
            self.sig_finished.emit()


class TrainingThread(QObject):
    """Owns the QThread and the worker; ``stop()`` aborts and joins (safe to call twice)."""

    def __init__(self, worker: TrainingWorker, parent: QObject | None = None) -> None:
        super().__init__(parent)
        self.worker = worker
        self.thread = QThread()
        self.thread.setObjectName("agsa-training")
        worker.moveToThread(self.thread)
        self.thread.started.connect(worker.run)
        worker.sig_finished.connect(self.thread.quit)
        self.error: str | None = None
        worker.sig_error.connect(self._remember_error)
        LIVE_THREADS.add(self)

    def _remember_error(self, msg: str) -> None:
        self.error = msg

    def start(self) -> None:
        self.thread.start()

    @property
    def running(self) -> bool:
        return self.thread.isRunning()

    def stop(self, timeout_ms: int = 10_000) -> bool:
        """Abort the worker and wait for its thread; returns True if it ended in time."""
        self.worker.abort()
        if not self.thread.isRunning():
            return True
        self.thread.quit()
        ok = self.thread.wait(timeout_ms)
        if not ok:
            log.error("training thread did not stop within %d ms", timeout_ms)
        return ok
