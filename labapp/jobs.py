"""Batches of windows through compression and the estimators, on a process pool, with
progress and one way to stop: replay, the studies and the GUI's workers all run their work
here.

Work is cut into batches, each carrying its own seed (spawned from the study seed), so results
do not depend on how many workers ran them or in which order. Workers ignore Ctrl-C; the parent
cancels what has not started and stops cleanly, on Ctrl-C or when its CancelToken is set.
"""

from __future__ import annotations

import atexit
import multiprocessing
import os
import signal
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import Future, ProcessPoolExecutor, as_completed
from contextlib import contextmanager
from contextvars import ContextVar
from dataclasses import dataclass
from typing import Any, Protocol, TextIO, TypeVar

import numpy as np

from labapp.acoustics.noise import SnrReference, add_noise
from labapp.acoustics.transducers import BandPass
from labapp.ranging import PulseCompressor, estimate_distances
from labapp.ranging.compression import CompressorLayout, cached_compressor
from labapp.ranging.estimators import EstimatorRun
from labapp.waveforms import Chirp, quantize


class Cancelled(Exception):
    """The work was stopped through its CancelToken (nothing is wrong)."""


class CancelToken:
    """The one way to stop long work from another thread: the procedure's abort, replay's
    Stop button and a study's caller set it; the work checks it at safe points."""

    def __init__(self) -> None:
        self._event = threading.Event()

    def cancel(self) -> None:
        self._event.set()

    @property
    def cancelled(self) -> bool:
        return self._event.is_set()

    def check(self) -> None:
        """Raise Cancelled once the token is set (call between units of work)."""
        if self._event.is_set():
            raise Cancelled


@dataclass(frozen=True)
class Processing:
    """What a receiver does with a window: ADC, compression (matched to its front end), runs."""

    chirp: Chirp
    fs_hz: float
    wake_delay_s: float
    n_rx: int
    sound_speed_mps: float
    front_end: BandPass | None
    runs: tuple[EstimatorRun, ...]
    refine: bool = False
    adc_bits: int | None = None
    adc_full_scale_v: float | None = None

    def compressor(self) -> PulseCompressor:
        """The compressor of this layout, one per layout and process (cached_compressor)."""
        return cached_compressor(CompressorLayout(self.chirp, self.fs_hz, self.wake_delay_s,
                                                  self.n_rx, self.sound_speed_mps,
                                                  self.front_end))


@dataclass(frozen=True)
class Batch:
    """Noise-free windows, each drawn `repeats` times with noise at snr_db (None: no noise)."""

    clean: np.ndarray
    snr_db: float | None = None
    repeats: int = 1
    seed: int = 0
    snr_reference: SnrReference = "window"


def process(processing: Processing, batch: Batch) -> dict[str, np.ndarray]:
    """Estimates per run label, (n_windows * repeats,) ordered window-major."""
    windows = np.repeat(np.atleast_2d(batch.clean), batch.repeats, axis=0)
    if batch.snr_db is not None:
        windows = add_noise(windows, batch.snr_db, np.random.default_rng(batch.seed),
                            batch.snr_reference)
    if processing.adc_bits is not None:
        fs = processing.adc_full_scale_v
        if fs is None:
            raise ValueError("adc_full_scale_v is needed with adc_bits (see full_scale_v)")
        windows = quantize(windows, processing.adc_bits, -fs, fs).volts
    return estimate_distances(processing.compressor(), windows, processing.runs,
                              processing.refine)


class Progress:
    """A one-line progress bar on stderr, redrawn at most twice a second."""

    def __init__(self, total: int, label: str, stream: TextIO | None = None) -> None:
        self.total, self.label, self.done = total, label, 0
        self.stream = stream if stream is not None else sys.stderr
        self.start = self._last = time.monotonic()

    def advance(self, n: int = 1) -> None:
        self.done += n
        now = time.monotonic()
        if now - self._last >= 0.5 or self.done >= self.total:
            self._last = now
            frac = self.done / max(self.total, 1)
            bar = "#" * int(30 * frac)
            end = "\n" if self.done >= self.total else ""
            self.stream.write(f"\r{self.label} [{bar:<30}] {100 * frac:5.1f}% "
                              f"{now - self.start:6.1f} s{end}")
            self.stream.flush()


def default_workers() -> int:
    return min(2, os.cpu_count() or 1)


def _leave_signals_to_parent() -> None:
    """A worker leaves Ctrl-C, SIGTERM and SIGHUP (sent to its whole process group) to the
    parent, which ends the workers once it has stopped cleanly."""
    for name in ("SIGINT", "SIGTERM", "SIGHUP"):
        if hasattr(signal, name):
            signal.signal(getattr(signal, name), signal.SIG_IGN)


_POOLS: dict[int, ProcessPoolExecutor] = {}


def _pool(workers: int) -> ProcessPoolExecutor:
    """One pool per worker count, kept for the whole command (workers start once)."""
    if workers not in _POOLS:
        # spawn, not fork: forking a process whose BLAS/FFT threads exist can deadlock the child
        _POOLS[workers] = ProcessPoolExecutor(
            max_workers=workers, initializer=_leave_signals_to_parent,
            mp_context=multiprocessing.get_context("spawn"))
    return _POOLS[workers]


@atexit.register
def shutdown_pools() -> None:
    """Stop the workers; what has not started is cancelled (Ctrl-C and normal exit alike)."""
    while _POOLS:
        _POOLS.popitem()[1].shutdown(wait=True, cancel_futures=True)


def _cancel_own(futures: Iterable[Future[Any]]) -> None:
    """A caller that stops early cancels its own futures that have not started, and only
    those: the pool is shared (the GUI's Analysis and Positioning tabs may both be using it),
    so another caller's work goes on. What is already running finishes on its worker and is
    dropped; shutdown_pools, at exit, waits for it."""
    for fut in futures:
        fut.cancel()


def _bar_advance(progress: Progress) -> Callable[[int, int], None]:
    return lambda done, total: progress.advance(done - progress.done)


Results = list[dict[str, np.ndarray]]


class Runner(Protocol):
    """Somewhere else to run the jobs (a Dask cluster: labapp.cluster)."""

    def run(self, jobs: Sequence[tuple[Processing, Batch]],
            advance: Callable[[int, int], None], cancel: CancelToken) -> Results: ...


_RUNNER: ContextVar[Runner | None] = ContextVar("labapp_jobs_runner", default=None)


@contextmanager
def running_on(runner: Runner) -> Iterator[None]:
    """Every run_jobs inside the block runs on `runner` instead of the local pool."""
    token = _RUNNER.set(runner)
    try:
        yield
    finally:
        _RUNNER.reset(token)


def run_batches(processing: Processing, batches: Sequence[Batch], label: str,
                workers: int | None = None) -> list[dict[str, np.ndarray]]:
    """process(processing, batch) for every batch, in order, with a progress bar."""
    return run_jobs([(processing, b) for b in batches], label, workers)


def run_jobs(jobs: Sequence[tuple[Processing, Batch]], label: str,
             workers: int | None = None,
             on_advance: Callable[[int, int], None] | None = None,
             cancel: CancelToken | None = None) -> list[dict[str, np.ndarray]]:
    """process(*job) for every job (each its own processing, e.g. one room each), in order.

    Progress goes to a bar on stderr, or to on_advance(done, total) when given (a GUI).
    Setting `cancel` stops the work between jobs (Cancelled is raised); what has not started
    is cancelled, on Ctrl-C too."""
    workers = default_workers() if workers is None else workers
    advance = on_advance or _bar_advance(Progress(len(jobs), label))
    cancel = cancel or CancelToken()
    runner = _RUNNER.get()
    if runner is not None:
        return runner.run(jobs, advance, cancel)
    if workers <= 1 or len(jobs) <= 1:
        results = []
        for job in jobs:
            cancel.check()
            results.append(process(*job))
            advance(len(results), len(jobs))
        return results
    out: list[dict[str, np.ndarray] | None] = [None] * len(jobs)
    futures = {_pool(workers).submit(process, *job): k for k, job in enumerate(jobs)}
    try:
        for done, fut in enumerate(as_completed(futures), 1):
            cancel.check()
            out[futures[fut]] = fut.result()
            advance(done, len(jobs))
    finally:
        _cancel_own(futures)
    return out  # type: ignore[return-value]


T = TypeVar("T")


def map_streamed(fn: Callable[..., T], items: Iterable[tuple[Any, ...]], workers: int,
                 cancel: CancelToken | None = None) -> Iterator[T]:
    """fn(*item) for every item, in order, on the local pool (in this process with one
    worker), at most AHEAD items per worker in flight: a stream of any length (a session's
    points, read one at a time) in bounded memory. Setting `cancel` stops it between items;
    what has not started is cancelled, on Ctrl-C too. fn must be a module-level function."""
    cancel = cancel or CancelToken()
    if workers <= 1:
        for item in items:
            cancel.check()
            yield fn(*item)
        return
    pending: deque[Future[T]] = deque()
    try:
        for item in items:
            cancel.check()
            pending.append(_pool(workers).submit(fn, *item))
            if len(pending) >= AHEAD * workers:
                yield pending.popleft().result()
        while pending:
            cancel.check()
            yield pending.popleft().result()
    finally:
        _cancel_own(pending)


AHEAD = 4  # items in flight per worker: each busy while the next ones wait their turn
