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
from PySide6.QtCore import QObject, Qt, QThread, Signal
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
from labapp.session.store import RunStatus
from labapp.setup import SessionSetup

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

    def __init__(self, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.setup: SessionSetup | None = None
        self.procedure: GridProcedure | None = None
        self._thread: QThread | None = None  # not "thread": QObject.thread() is Qt's
        self.session_path: Path | None = None
        self.latencies_ms: list[float] = []
        self._step = threading.Event()
        self._answer: Confirm = "capture"
        self._started = 0.0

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
        space = QShortcut(QKeySequence(Qt.Key.Key_Space), self)
        space.setContext(Qt.ShortcutContext.WidgetWithChildrenShortcut)  # only on this tab
        space.activated.connect(self.capture)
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
        self._enable(running=False)

    # --- starting ----------------------------------------------------------------------

    def start(self, setup: SessionSetup, out: Path) -> None:
        store = create_session(setup, out)
        self._launch(setup, store)

    def resume_session(self, path: Path) -> None:
        store, setup = resume_session(path)
        self._launch(setup, store)

    def _launch(self, setup: SessionSetup, store: Any) -> None:
        self.setup, self.session_path = setup, store.path
        self.latencies_ms.clear()
        self.message.setText("")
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
        self._enable(running=True)
        self._thread = start_worker(worker, worker.run, (worker.done,))

    def is_running(self) -> bool:
        return self._thread is not None and self._thread.isRunning()

    # --- operator commands -------------------------------------------------------------

    def _confirm(self, point: Any) -> Confirm:
        """Called on the worker thread: wait for Capture / Skip / Abort from the operator."""
        self._step.clear()
        self._step.wait()
        return self._answer

    def _answer_with(self, answer: Confirm) -> None:
        self._answer = answer
        self._step.set()

    def capture(self) -> None:
        if self.procedure is not None and self.procedure.positioner.manual:
            self._answer_with("capture")

    def skip(self) -> None:
        if self.procedure is not None:
            self.procedure.skip()
            self._answer_with("skip")

    def redo(self) -> None:
        if self.procedure is not None and self._current is not None:
            self.procedure.redo(self._current.index)

    def pause(self) -> None:
        if self.procedure is not None:
            self.procedure.pause()

    def resume(self) -> None:
        if self.procedure is not None:
            self.procedure.resume()

    def abort(self) -> None:
        if self.procedure is not None:
            self.procedure.abort()
            self._answer_with("abort")

    def wait(self, timeout_s: float = 10.0) -> None:
        wait_for(self._thread, timeout_s)

    # --- events ------------------------------------------------------------------------

    _current: Any = None

    def _on_event(self, update: Update) -> None:
        event, profile = update.event, update.profile
        if isinstance(event, PointStarted):
            self._current = event.point
            manual = self.procedure is not None and self.procedure.positioner.manual
            text = instruction(event.point) if manual else (
                f"Point {event.position} of {event.total}: the virtual microphone moves to "
                f"({event.point.x:.2f}, {event.point.y:.2f}, {event.point.z:.2f}) m")
            self.instruction.setText(text)
            self._draw_grid(event.point)
        elif isinstance(event, CaptureDone):
            self._show_capture(event, profile)
            self.latencies_ms.append(1e3 * (time.time() - event.record.finished_at))
        elif isinstance(event, Paused):
            self.instruction.setText("Paused: press Resume to go on, Abort to stop.")
        elif isinstance(event, Resumed):
            self.instruction.setText("Running.")
        elif isinstance(event, Failed):
            self.message.setText(f"Stopped: {event.reason} The session is kept and can be "
                                 "resumed.")
        elif isinstance(event, Finished):
            self.instruction.setText(f"Session {event.status}: {event.captured} captures.")

    def _show_capture(self, event: CaptureDone, profile: Any) -> None:
        self.progress.setValue(event.captured)
        elapsed = time.monotonic() - self._started
        rate = event.captured / max(elapsed, 1e-9)
        left = (event.total - event.captured) / rate if rate > 0 else 0
        self.eta.setText(f"{event.captured}/{event.total}, about {left:.0f} s left")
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

    def _on_done(self, state: str) -> None:
        self._enable(running=False)
        if self.latencies_ms:
            lat = np.array(self.latencies_ms)
            self.eta.setText(f"{self.eta.text()}  |  window to plot: median "
                             f"{np.median(lat):.1f} ms, max {lat.max():.1f} ms")
        self.finished.emit(state, str(self.session_path))

    def _enable(self, running: bool) -> None:
        for button in self.buttons.values():
            button.setEnabled(running)
        self.manual.setEnabled(not running)
