"""Worker threads for the views: started unowned, stopped without holding the GIL.

Two Qt traps are avoided here. A QThread owned by a widget dies with it, and destroying a
running QThread aborts the process; so each thread is kept in a registry until it has
finished. And QThread.wait() keeps the GIL, so a Python worker can never finish while the
GUI thread waits for it; wait_for() polls with time.sleep instead. quit is connected directly,
so the thread ends even while the GUI thread is busy waiting.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from typing import Any

from PySide6.QtCore import QObject, Qt, QThread, SignalInstance
from PySide6.QtWidgets import QLabel, QProgressBar, QPushButton

_RUNNING: dict[QThread, QObject] = {}  # thread -> its worker, until the thread has finished


def start_worker(worker: QObject, run: Callable[[], None],
                 finished: Sequence[SignalInstance]) -> QThread:
    """Move worker to a new thread, call run there; the thread ends on any of `finished`."""
    thread = QThread()
    worker.moveToThread(thread)
    thread.started.connect(run)
    for signal in finished:
        signal.connect(thread.quit, Qt.ConnectionType.DirectConnection)
    thread.finished.connect(lambda: _RUNNING.pop(thread, None))
    _RUNNING[thread] = worker
    thread.start()
    return thread


def wait_for(thread: QThread | None, timeout_s: float) -> None:
    """Block until the thread has finished (or the timeout), letting it run Python meanwhile."""
    deadline = time.monotonic() + timeout_s
    while thread is not None and thread.isRunning() and time.monotonic() < deadline:
        time.sleep(0.01)


class JobView:
    """What a view with one background job at a time shares (mixed into a QWidget that has
    progress, stop_button, status and error widgets): the job starts with its progress bar
    and Stop, its failure is shown in `error`, its stop in `status`, and closing the window
    waits for it. A job is a QObject with run(), progressed, failed and stopped signals and
    a `cancel` token."""

    _job: Any = None
    _thread: QThread | None = None  # not "thread": QObject.thread() is Qt's
    progress: QProgressBar
    stop_button: QPushButton
    status: QLabel
    error: QLabel
    _progressed: Callable[..., None]  # each view shows its job's progress its own way

    def _begin(self, job: Any, result: SignalInstance, status: str) -> None:
        """Run a job on a worker thread until its result, failure or stop."""
        job.progressed.connect(self._progressed, Qt.ConnectionType.QueuedConnection)
        job.failed.connect(self._failed, Qt.ConnectionType.QueuedConnection)
        job.stopped.connect(self._stopped, Qt.ConnectionType.QueuedConnection)
        self._job = job
        self.progress.setValue(0)
        self._show_busy(True)
        self.error.hide()
        self.status.setText(status)
        self._thread = start_worker(job, job.run, (result, job.failed, job.stopped))

    def is_busy(self) -> bool:
        """From the job's start until its result (or failure, or stop) is shown."""
        return self._job is not None

    def stop(self) -> None:
        """Stop the job running (the Stop button)."""
        if self._job is not None:
            self._job.cancel.cancel()

    def wait(self, timeout_s: float = 60.0) -> None:
        """Block until the job's thread has ended (closing the window)."""
        wait_for(self._thread, timeout_s)

    def _show_busy(self, busy: bool) -> None:
        if not busy:
            self._job = None
        self.progress.setVisible(busy)
        self.stop_button.setVisible(busy)

    def _stopped(self, message: str) -> None:
        self._show_busy(False)
        self.status.setText(message)

    def _failed(self, message: str) -> None:
        self._show_busy(False)
        self.status.setText("")
        self.error.setText(message)
        self.error.show()
