"""Run: the grid procedure on a worker thread, with live plots of every capture.

The procedure (labapp.procedure) runs off the GUI thread; its events come back as a Qt signal
together with the capture's distance profile, computed on the worker too, so the GUI only
draws. The time from a window's arrival to its plots on screen is measured for every capture.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyqtgraph as pg
from PySide6.QtCore import QCoreApplication, QObject, Qt, QThread, Signal
from PySide6.QtGui import QKeySequence, QShortcut
from PySide6.QtWidgets import (
    QCheckBox,
    QGridLayout,
    QHBoxLayout,
    QLabel,
    QProgressBar,
    QPushButton,
    QTableWidget,
    QTableWidgetItem,
    QVBoxLayout,
    QWidget,
)

from labapp.acquisition import compressor_for
from labapp.gui.threads import start_worker, wait_for
from labapp.positioner import Confirm, ManualPositioner
from labapp.procedure import (
    CaptureDone,
    Event,
    Failed,
    Finished,
    GridProcedure,
    Paused,
    PointStarted,
    Resumed,
    instruction,
)
from labapp.ranging import default_runs
from labapp.ranging.estimators import paper_highlights
from labapp.record import build_driver, procedure_for, resume_session
from labapp.session.session import create_session
from labapp.session.store import RunStatus, SessionError
from labapp.setup import SessionSetup

PAUSED = "Paused: press Resume to go on, Abort to stop."
PICK_COLOURS = ["#d62728", "#2ca02c", "#9467bd", "#8c564b", "#e377c2", "#17becf", "#bcbd22"]
SHOWN_PICKS = (default_runs()[0].label, *paper_highlights())  # the recommended one first


@dataclass(frozen=True)
class Update:
    """One event and, for a capture, its distance profile (one object per signal: PySide6
    mishandles a bare None passed through a queued Signal(object))."""

    event: Event
    profile: Any = None


class Worker(QObject):
    """Owns the procedure on its thread; forwards every event with the capture's profile."""

    happened = Signal(object)  # not "event": that would shadow QObject.event()
    done = Signal(str)

    def __init__(self, procedure: GridProcedure, setup: SessionSetup) -> None:
        super().__init__()
        self.procedure, self.setup = procedure, setup
        procedure.on_event = self._forward

    def _forward(self, event: Event) -> None:
        profile = None
        if isinstance(event, CaptureDone):
            profile = compressor_for(self.setup.ranging, event.record).profile(
                event.record.samples_v)
        self.happened.emit(Update(event, profile))

    def run(self) -> None:
        try:
            state = self.procedure.run()
        except Exception as exc:  # an unexpected bug: report it, the session says 'failed'
            self.happened.emit(Update(Failed(f"{type(exc).__name__}: {exc}")))
            state = RunStatus.FAILED
        finally:
            self.procedure.store.close()
        self.done.emit(state)


class RunView(QWidget):
    finished = Signal(str, str)  # state, session path
    awaiting = Signal()  # from the worker: it now waits for the operator (controls follow)

    def __init__(self, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.setup: SessionSetup | None = None
        self.procedure: GridProcedure | None = None
        self._thread: QThread | None = None  # not "thread": QObject.thread() is Qt's
        self.session_path: Path | None = None
        self.latencies_ms: list[float] = []
        self._step = threading.Event()
        self._answer: Confirm = "capture"
        self._wait_lock = threading.Lock()  # _waiting is set on the worker, read here
        self._started = 0.0
        self._first_count = 0  # captures stored before this launch (a resumed session)
        self._paused = False
        self._active = False  # from Start to the worker's last word
        self._captured_point: Any = None  # the last point with a window: what Redo redoes
        self.awaiting.connect(self._on_awaiting, Qt.ConnectionType.QueuedConnection)

        self.instruction = QLabel("Set up a session, then press Start.")
        self.instruction.setStyleSheet("font-size: 15px; font-weight: bold")
        self.instruction.setWordWrap(True)
        self.message = QLabel()
        self.message.setWordWrap(True)
        self.message.setStyleSheet("color: #b00020; font-weight: bold")
        self.progress = QProgressBar()
        self.eta = QLabel()
        self.manual = QCheckBox("Step through points (press Capture at each)")
        self.buttons = {name: QPushButton(name) for name in
                        ("Capture", "Skip", "Redo", "Pause", "Resume", "Abort")}
        for name, handler in (("Capture", self.capture), ("Skip", self.skip),
                              ("Redo", self.redo), ("Pause", self.pause),
                              ("Resume", self.resume), ("Abort", self.abort)):
            self.buttons[name].clicked.connect(handler)
        # Space captures wherever the focus is in the window, while this tab is shown (with
        # a widget-and-children context it did nothing until the operator clicked in here)
        space = QShortcut(QKeySequence(Qt.Key.Key_Space), self)
        space.setContext(Qt.ShortcutContext.WindowShortcut)
        space.activated.connect(self._space)
        self.setFocusPolicy(Qt.FocusPolicy.StrongFocus)
        bar = QHBoxLayout()
        for b in self.buttons.values():
            bar.addWidget(b)
        bar.addWidget(self.manual)
        bar.addStretch(1)

        self.map_plot = pg.PlotWidget(title="Grid: current point in red")
        self.map_plot.setAspectLocked(True)
        self.raw_plot = pg.PlotWidget(title="Receive window")
        self.raw_plot.setLabel("bottom", "sample")
        self.raw_plot.setLabel("left", "V")
        self.corr_plot = pg.PlotWidget(title="Correlation over distance: |R|, envelope, picks")
        self.corr_plot.setLabel("bottom", "distance", units="m")
        self.corr_plot.addLegend(offset=(-10, 10))
        # persistent items updated with setData: PlotItem.clear() crashes under PySide6 6.12
        self._room = self.map_plot.plot(pen=pg.mkPen("w", width=2))
        self._grid = self.map_plot.plot(pen=None, symbol="o", symbolSize=6,
                                        symbolBrush="#1f77b4")
        self._speaker = self.map_plot.plot(pen=None, symbol="star", symbolSize=14,
                                           symbolBrush="#ff7f0e")
        self._here = self.map_plot.plot(pen=None, symbol="o", symbolSize=14,
                                        symbolBrush="#d62728")
        self._raw = self.raw_plot.plot(pen=pg.mkPen("#1f77b4"))
        self._magnitude = self.corr_plot.plot(pen=pg.mkPen("#7f7f7f"), name="|R|")
        self._envelope = self.corr_plot.plot(pen=pg.mkPen("#1f77b4", width=2), name="envelope")
        self._truth = pg.InfiniteLine(0.0, pen=pg.mkPen("w", width=2,
                                                        style=Qt.PenStyle.DashLine))
        self.corr_plot.addItem(self._truth)
        self._picks = {label: self.corr_plot.plot(pen=None, symbol="t", symbolSize=12,
                                                  symbolBrush=colour, name=label)
                       for colour, label in zip(PICK_COLOURS, SHOWN_PICKS, strict=False)}
        self.table = QTableWidget(0, 3)
        self.table.setEditTriggers(QTableWidget.EditTrigger.NoEditTriggers)
        self.table.setHorizontalHeaderLabels(["estimator", "estimate (m)", "error (m)"])
        self.table.horizontalHeader().setStretchLastSection(True)

        plots = QGridLayout()
        plots.addWidget(self.map_plot, 0, 0)
        plots.addWidget(self.raw_plot, 0, 1)
        plots.addWidget(self.corr_plot, 1, 0, 1, 2)
        plots.addWidget(self.table, 0, 2, 2, 1)
        plots.setColumnStretch(0, 2)
        plots.setColumnStretch(1, 2)
        plots.setColumnStretch(2, 2)
        layout = QVBoxLayout(self)
        layout.addWidget(self.instruction)
        layout.addLayout(bar)
        progress = QHBoxLayout()
        progress.addWidget(self.progress, 1)
        progress.addWidget(self.eta)
        layout.addLayout(progress)
        layout.addWidget(self.message)
        layout.addLayout(plots, 1)
        self._refresh_controls()

    # --- starting ----------------------------------------------------------------------

    def start(self, setup: SessionSetup, out: Path) -> None:
        if Path(out).exists():  # in the GUI's words (the store's sentence is the CLI's)
            raise SessionError(f"session {out} already exists: type another file name for "
                               "the new session, or press Resume session... to continue "
                               "recording into that one.")
        store = create_session(setup, out)
        self._launch(setup, store)

    def resume_session(self, path: Path) -> None:
        store, setup = resume_session(path)
        self._launch(setup, store)

    def _launch(self, setup: SessionSetup, store: Any) -> None:
        self.setup, self.session_path = setup, store.path
        self.latencies_ms.clear()
        self.message.setText("")
        self.eta.setText("")
        self._paused, self._captured_point, self._current = False, None, None
        self._first_count = store.count()
        driver = build_driver(setup)
        self.procedure = procedure_for(setup, store, driver, lambda e: None, self._confirm)
        if self.manual.isChecked():  # step through the mock's points by hand
            self.procedure.positioner = ManualPositioner(self._confirm, driver.receiver_motion())
        self._draw_grid(None)
        self.progress.setMaximum(self.procedure.total())
        self.progress.setValue(store.count())
        worker = Worker(self.procedure, setup)
        worker.happened.connect(self._on_event, Qt.ConnectionType.QueuedConnection)
        worker.done.connect(self._on_done, Qt.ConnectionType.QueuedConnection)
        self._started = time.monotonic()
        self._active = True
        self._thread = start_worker(worker, worker.run, (worker.done,))
        self._refresh_controls()
        self.setFocus(Qt.FocusReason.OtherFocusReason)  # Space works at once

    def is_running(self) -> bool:
        return self._active or (self._thread is not None and self._thread.isRunning())

    # --- operator commands -------------------------------------------------------------

    def _confirm(self, point: Any) -> Confirm:
        """Called on the worker thread: wait for Capture / Skip / Abort from the operator."""
        with self._wait_lock:
            self._step.clear()
            self._waiting = point
        self.awaiting.emit()
        try:
            self._step.wait()
        finally:
            with self._wait_lock:
                self._waiting = None
        return self._answer

    _waiting: Any = None

    def waiting_at(self) -> int | None:
        """The index of the point the worker waits at for the operator, else None."""
        point = self._waiting
        return None if point is None else int(point.index)

    def _answer_with(self, answer: Confirm) -> bool:
        """Answer the confirmation the worker waits for; False when it waits for none."""
        with self._wait_lock:
            if self._waiting is None:
                return False
            self._answer = answer
            self._step.set()
        return True

    def _space(self) -> None:
        if self.isVisible():
            self.capture()

    def capture(self) -> None:
        if self._active and not self._paused:
            self._answer_with("capture")

    def skip(self) -> None:
        """Skip the point the worker waits at; while a point's windows are being taken,
        leave the rest of them. Never both: the procedure's skip would also end the next
        point (bug: Capture, Skip, Space skipped two points)."""
        if self.procedure is None or self._paused:
            return
        if not self._answer_with("skip"):
            self.procedure.skip()

    def redo(self) -> None:
        if self.procedure is not None and self._captured_point is not None:
            self.procedure.redo(self._captured_point.index)
            self.message.setText(f"Point {self._captured_point.index} will be taken again "
                                 "after the current one; its earlier windows are kept, "
                                 "marked superseded.")

    def pause(self) -> None:
        if self.procedure is None or self._paused:
            return
        self.procedure.pause()
        self._paused = True
        if self.waiting_at() is not None:  # no capture to finish first: paused now
            self.instruction.setText(PAUSED)
        else:
            self.instruction.setText("Pausing after the window being taken...")
        self._refresh_controls()

    def resume(self) -> None:
        if self.procedure is None or not self._paused:
            return
        self._paused = False
        self.procedure.resume()
        if self._waiting is not None:
            self.instruction.setText(instruction(self._waiting))
        self._refresh_controls()

    def abort(self) -> None:
        if self.procedure is not None:
            self.procedure.abort()
            self._answer_with("abort")

    def wait(self, timeout_s: float = 10.0) -> None:
        """Until the worker has ended and its last events are shown (closing the window)."""
        wait_for(self._thread, timeout_s)
        if self._thread is not None and not self._thread.isRunning():
            QCoreApplication.sendPostedEvents(self)  # the worker's queued last word

    # --- events ------------------------------------------------------------------------

    _current: Any = None

    def _on_event(self, update: Update) -> None:
        event, profile = update.event, update.profile
        if isinstance(event, PointStarted):
            self._current = event.point
            text = instruction(event.point) if self._manual() else (
                f"Point {event.position} of {event.total}: the virtual microphone moves to "
                f"({event.point.x:.2f}, {event.point.y:.2f}, {event.point.z:.2f}) m")
            if not self._paused:
                self.instruction.setText(text)
            self._draw_grid(event.point)
        elif isinstance(event, CaptureDone):
            self._captured_point = event.point
            self._show_capture(event, profile)
            self.latencies_ms.append(1e3 * (time.time() - event.record.finished_at))
        elif isinstance(event, Paused):
            self._paused = True
            self.instruction.setText(PAUSED)
        elif isinstance(event, Resumed):
            if not self._paused:
                self.instruction.setText("Running.")
        elif isinstance(event, Failed):
            self.message.setText(f"Stopped: {event.reason} The session is kept and can be "
                                 "resumed.")
        elif isinstance(event, Finished):
            self.instruction.setText(f"Session {event.status}: {event.captured} captures.")
        self._refresh_controls()

    def _on_awaiting(self) -> None:
        self._refresh_controls()

    def _manual(self) -> bool:
        return self.procedure is not None and self.procedure.positioner.manual

    def _show_capture(self, event: CaptureDone, profile: Any) -> None:
        self.progress.setValue(event.captured)
        self.eta.setText(self._eta_text(event.captured, event.total))
        self._raw.setData(event.record.samples_v)
        d = profile.distance_m
        self._magnitude.setData(d, profile.magnitude)
        self._envelope.setData(d, profile.envelope)
        truth = event.true_distance_m
        self._truth.setValue(truth)
        top = float(profile.envelope.max())
        for label, item in self._picks.items():
            value = event.estimates_m.get(label, np.nan)
            item.setData([value], [top]) if np.isfinite(value) else item.setData([], [])
        self.table.setRowCount(len(event.estimates_m))
        for row, (label, value) in enumerate(event.estimates_m.items()):
            for col, text in enumerate((label, f"{value:.4f}", f"{value - truth:+.4f}")):
                self.table.setItem(row, col, QTableWidgetItem(text))
        self.table.resizeColumnsToContents()

    def _draw_grid(self, current: Any) -> None:
        if self.setup is None:
            return
        lx, ly, _ = self.setup.room.size_m
        self._room.setData([0, lx, lx, 0, 0], [0, 0, ly, ly, 0])
        xyz = self.setup.grid.xyz()
        self._grid.setData(xyz[:, 0], xyz[:, 1])
        sx, sy, _ = self.setup.speaker.position_m
        self._speaker.setData([sx], [sy])
        if current is not None:
            self._here.setData([current.x], [current.y])

    def _eta_text(self, captured: int, total: int) -> str:
        """n of N captured and, in an automatic run, the time left at this run's own pace
        (in step mode the pace is the operator's: no estimate)."""
        text = f"{captured} of {total} captured"
        here = captured - self._first_count
        if self._manual() or here < 2:
            return text
        rate = here / max(time.monotonic() - self._started, 1e-9)
        return f"{text}, about {(total - captured) / rate:.0f} s left"

    def _on_done(self, state: str) -> None:
        self._active = self._paused = False
        total = self.procedure.total() if self.procedure is not None else 0
        text = f"{self.progress.value()} of {total} captured; session {state}"
        if self.latencies_ms:
            lat = np.array(self.latencies_ms)
            text += (f"  |  window to plot: median {np.median(lat):.1f} ms, "
                     f"max {lat.max():.1f} ms")
        self.eta.setText(text)
        self._refresh_controls()
        self.finished.emit(state, str(self.session_path))

    def _refresh_controls(self) -> None:
        """Each control is enabled only when pressing it would do something."""
        running = self._active
        waiting = running and self._waiting is not None
        can = {"Capture": waiting and not self._paused,
               "Skip": running and not self._paused and (waiting or not self._manual()),
               "Redo": running and self._captured_point is not None,
               "Pause": running and not self._paused,
               "Resume": running and self._paused,
               "Abort": running}
        for name, button in self.buttons.items():
            button.setEnabled(can[name])
        self.manual.setEnabled(not running)
