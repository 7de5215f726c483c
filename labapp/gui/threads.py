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

from PySide6.QtCore import QObject, Qt, QThread, SignalInstance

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
