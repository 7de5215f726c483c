"""A child process of the GUI for work that would hold the interpreter's lock for tens of
milliseconds or more (estimates, figures): in a process of its own it costs the event loop
nothing. Spawned, as labapp.jobs does (a forked Qt process is not safe); started on first use,
shut down at exit.
"""

from __future__ import annotations

import atexit
import multiprocessing
from collections.abc import Callable
from concurrent.futures import Future, ProcessPoolExecutor
from typing import Any, TypeVar

T = TypeVar("T")


class ChildProcess:
    """One worker process; submit() queues a call to it."""

    def __init__(self) -> None:
        self._pool: ProcessPoolExecutor | None = None
        atexit.register(self.shutdown)

    def submit(self, fn: Callable[..., T], *args: Any) -> Future[T]:
        if self._pool is None:
            self._pool = ProcessPoolExecutor(max_workers=1,
                                             mp_context=multiprocessing.get_context("spawn"))
        return self._pool.submit(fn, *args)

    def shutdown(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None
