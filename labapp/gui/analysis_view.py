"""Analysis: heatmap, CDF and statistics of a session, per-point drill-down, comparison.

It shows the very figures the headless replay writes (labapp.report.figures, drawn by
matplotlib into the window), from the same data path (labapp.replay), so what the operator
sees is what the paper gets. It can follow a session while it is still being recorded.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyqtgraph as pg
from matplotlib.backends.backend_qtagg import FigureCanvasQTAgg
from matplotlib.figure import Figure
from PySide6.QtCore import QObject, Qt, QThread, Signal
from PySide6.QtWidgets import (
    QComboBox,
    QFileDialog,
    QHBoxLayout,
    QLabel,
    QProgressBar,
    QPushButton,
    QSplitter,
    QTableWidget,
    QTableWidgetItem,
    QTabWidget,
    QVBoxLayout,
    QWidget,
)

from labapp.errors import UserError
from labapp.gui.threads import start_worker, wait_for
from labapp.jobs import Cancelled, CancelToken
from labapp.ranging import PulseCompressor
from labapp.ranging.estimators import EstimatorRun, paper_highlights
from labapp.ranging.stats import STAT_COLUMNS, absolute_errors
from labapp.replay import estimates, point_errors, replay_runs, statistics, write_outputs
from labapp.report import figures
from labapp.session.session import Session


class FigureView(FigureCanvasQTAgg):
    """A canvas whose figure is swapped for each new one a builder makes.

    A swapped-in figure keeps the size it was built with, and the canvas's event callbacks
    live on the figure: both are carried over here (before, a new figure drew in the top-left
    corner of its panel beside stale pixels, and a click on it reached no handler)."""

    def __init__(self) -> None:
        super().__init__(Figure())
        self._handlers: list[tuple[str, Callable[[Any], Any]]] = []

    def on(self, event: str, handler: Callable[[Any], Any]) -> None:
        """mpl_connect that survives show_figure."""
        self._handlers.append((event, handler))
        self.mpl_connect(event, handler)  # type: ignore[call-overload]

    def show_figure(self, fig: Figure) -> None:
        """Swap in a figure built by labapp.report.figures, sized to fill this canvas."""
        ratio = self.device_pixel_ratio
        fig._original_dpi = fig.dpi  # type: ignore[attr-defined]  # what the ratio scales
        fig.set_canvas(self)
        self.figure = fig
        if ratio != 1:
            fig._set_dpi(ratio * fig._original_dpi, forward=False)  # type: ignore[attr-defined]
        w, h = self.width() * ratio, self.height() * ratio
        if w > 1 and h > 1:
            fig.set_size_inches(w / fig.dpi, h / fig.dpi, forward=False)
        for event, handler in self._handlers:
            self.mpl_connect(event, handler)  # type: ignore[call-overload]
        self.draw_idle()


class ReplayJob(QObject):
    """Loads and replays one session on a worker thread, so the window stays live."""

    progressed = Signal(int, int)  # jobs done, jobs
    replayed = Signal(object, object)  # Session, per-capture frame
    failed = Signal(str)
    stopped = Signal(str)  # by the operator: not an error

    def __init__(self, path: Path, runs: tuple[EstimatorRun, ...]) -> None:
        super().__init__()
        self.path, self.runs, self.cancel = path, runs, CancelToken()

    def run(self) -> None:
        try:
            session = Session.load(self.path)
            frame = estimates(session, self.runs, on_advance=self._advance, cancel=self.cancel)
        except Cancelled:
            self.stopped.emit(f"{self.path.name}: replay stopped; press Refresh or open it "
                              "again.")
        except UserError as exc:
            self.failed.emit(str(exc))
        except Exception as exc:  # an unexpected bug: say it, keep the window alive
            self.failed.emit(f"{self.path} could not be replayed: {type(exc).__name__}: {exc}")
        else:
            self.replayed.emit(session, frame)

    def _advance(self, done: int, total: int) -> None:
        self.progressed.emit(done, total)


ERROR_STYLE = ("color: #b00020; background: #fdecee; border: 1px solid #b00020; "
               "font-weight: bold; padding: 6px")
PROVENANCE_STYLE = {True: "background: #ffb000; color: black; font-weight: bold; padding: 3px",
                    False: "color: #1b5e20; font-weight: bold; padding: 3px",
                    None: "color: #555555; font-weight: bold; padding: 3px"}


class AnalysisView(QWidget):
    def __init__(self, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.sessions: dict[str, tuple[Session, pd.DataFrame, pd.DataFrame]] = {}
        self.current: str | None = None
        self.runs = replay_runs(None)
        self.labels = [r.label for r in self.runs]

        self.session_box = QComboBox()
        self.session_box.setSizeAdjustPolicy(QComboBox.SizeAdjustPolicy.AdjustToContents)
        self.session_box.currentTextChanged.connect(self._select_session)
        self.estimator_box = QComboBox()
        self.estimator_box.addItems(self.labels)
        self.estimator_box.setCurrentText(self.labels[0])  # the recommended estimator
        self.estimator_box.currentTextChanged.connect(self._draw)
        open_button, export_button = QPushButton("Open session..."), QPushButton("Export...")
        open_button.clicked.connect(self._open_dialog)
        export_button.clicked.connect(self._export_dialog)
        refresh = QPushButton("Refresh")
        refresh.clicked.connect(self.refresh)
        self.status = QLabel()
        self.title = QLabel()  # the session's name (SIMULATED for a mock); its path on hover
        self.title.setStyleSheet("font-size: 15px; font-weight: bold")
        self.error = QLabel()  # what went wrong opening or replaying a session, unmissable
        self.error.setWordWrap(True)
        self.error.setStyleSheet(ERROR_STYLE)
        self.error.hide()
        self.provenance = QLabel()  # SIMULATED, in a banner nobody can miss, for mock sessions
        self.progress = QProgressBar()
        self.progress.setFormat("%p %")
        self.progress.setMinimumWidth(200)
        self.stop_button = QPushButton("Stop")
        self.stop_button.clicked.connect(self.stop_replay)
        self._thread: QThread | None = None  # not "thread": QObject.thread() is Qt's
        self._job: ReplayJob | None = None
        top = QHBoxLayout()
        for w in (QLabel("Session"), self.session_box, QLabel("Estimator"), self.estimator_box,
                  open_button, refresh, export_button):
            top.addWidget(w)
        top.addStretch(1)
        status_row = QHBoxLayout()
        status_row.addWidget(self.title)
        status_row.addWidget(self.provenance)
        status_row.addWidget(self.status, 1)
        status_row.addWidget(self.progress)
        status_row.addWidget(self.stop_button)
        self._show_busy(False)

        self.heatmap = FigureView()
        self.heatmap.on("button_press_event", self._clicked)
        self.cdf = FigureView()
        self.table = QTableWidget()
        self.compare = QTableWidget()
        self.drill_windows = pg.PlotWidget(title="Windows at the chosen point")
        self.drill_corr = pg.PlotWidget(title="Correlation envelopes at the chosen point")
        self.drill_corr.setLabel("bottom", "distance", units="m")
        self._drill_items: list = []
        self._drill_truth = pg.InfiniteLine(0.0, pen=pg.mkPen("w", width=2))
        self.drill_corr.addItem(self._drill_truth)
        drill = QWidget()
        dl = QVBoxLayout(drill)
        self.drill_label = QLabel("Click a point on the heatmap.")
        dl.addWidget(self.drill_label)
        dl.addWidget(self.drill_windows)
        dl.addWidget(self.drill_corr)

        tabs = QTabWidget()
        tabs.addTab(self.cdf, "CDF")
        tabs.addTab(self.table, "Statistics")
        tabs.addTab(drill, "Point drill-down")
        tabs.addTab(self.compare, "Compare sessions")
        split = QSplitter()
        split.addWidget(self.heatmap)
        split.addWidget(tabs)
        split.setSizes([500, 600])
        layout = QVBoxLayout(self)
        layout.addLayout(top)
        layout.addLayout(status_row)
        layout.addWidget(self.error)
        layout.addWidget(split, 1)

    # --- sessions ----------------------------------------------------------------------

    def open_session(self, path: Path) -> None:
        """Replay the session on a worker thread (progress bar, Stop), then show it."""
        if self.is_busy():
            self.status.setText(f"a replay is running: wait for it or press Stop, then open "
                                f"{path} again.")
            return
        job = ReplayJob(Path(path), self.runs)
        job.progressed.connect(self._progressed, Qt.ConnectionType.QueuedConnection)
        job.replayed.connect(self._replayed, Qt.ConnectionType.QueuedConnection)
        job.failed.connect(self._failed, Qt.ConnectionType.QueuedConnection)
        job.stopped.connect(self._stopped, Qt.ConnectionType.QueuedConnection)
        self._job = job
        self.progress.setValue(0)
        self._show_busy(True)
        self.error.hide()
        self.status.setText(f"replaying {Path(path).name} with {len(self.runs)} estimator "
                            "runs...")
        self._thread = start_worker(job, job.run, (job.replayed, job.failed, job.stopped))

    def is_busy(self) -> bool:
        """From open_session until its result (or failure) is shown."""
        return self._job is not None

    def stop_replay(self) -> None:
        if self._job is not None:
            self._job.cancel.cancel()

    def wait(self, timeout_s: float = 60.0) -> None:
        """Block until the replay's thread has ended (closing the window)."""
        wait_for(self._thread, timeout_s)

    def _show_busy(self, busy: bool) -> None:
        if not busy:
            self._job = None
        self.progress.setVisible(busy)
        self.stop_button.setVisible(busy)

    def _progressed(self, done: int, total: int) -> None:
        self.progress.setMaximum(total)
        self.progress.setValue(done)

    def _stopped(self, message: str) -> None:
        self._show_busy(False)
        self.status.setText(message)

    def _failed(self, message: str) -> None:
        self._show_busy(False)
        self.status.setText("")
        self.error.setText(message)
        self.error.show()

    def _replayed(self, session: Session, frame: pd.DataFrame) -> None:
        self._show_busy(False)
        stats = statistics(frame, self.labels)
        self.sessions[session.name] = (session, frame, stats)
        if self.session_box.findText(session.name) < 0:
            self.session_box.addItem(session.name)
        self.session_box.setCurrentText(session.name)
        self._select_session(session.name)
        self._fill_compare()

    def refresh(self) -> None:
        if self.current is not None:
            self.open_session(self.sessions[self.current][0].path)

    def stats(self, name: str | None = None) -> pd.DataFrame:
        return self.sessions[name or self.current][2]  # type: ignore[index]

    def _select_session(self, name: str) -> None:
        if name in self.sessions:
            self.current = name
            session, frame, stats = self.sessions[name]
            self.title.setText(session.title)
            self.title.setToolTip(str(session.path))
            self.status.setText(f"{session.status.status}, {len(frame)} captures")
            self.provenance.setText(session.provenance.label)
            self.provenance.setStyleSheet(PROVENANCE_STYLE[session.provenance.simulated])
            self._fill_table(self.table, stats.reset_index())
            self._draw()

    def _draw(self) -> None:
        if self.current is None:
            return
        session, frame, _ = self.sessions[self.current]
        if frame.empty:  # an aborted run before its first window: nothing to draw
            self._points = point_errors(frame, self.labels)
            self.heatmap.show_figure(Figure())
            self.cdf.show_figure(Figure())
            return
        label = self.estimator_box.currentText()
        per_point = point_errors(frame, self.labels)
        self._points = per_point
        self.heatmap.show_figure(figures.heatmap_panels(
            {label: per_point[label].to_numpy()}, per_point[["x", "y"]].to_numpy(),
            f"{session.title}: mean |error| per point", session.setup.speaker.position_m, 1))
        errors = {k: absolute_errors(frame[k], frame["true_distance_m"]) for k in self.labels
                  if k in (label, self.labels[0], *paper_highlights())}
        self.cdf.show_figure(figures.cdf_figure(errors, f"{session.title}: CDF of |error|"))

    def _fill_table(self, widget: QTableWidget, table: pd.DataFrame) -> None:
        widget.setColumnCount(len(table.columns))
        widget.setRowCount(len(table))
        widget.setHorizontalHeaderLabels([str(c) for c in table.columns])
        for r, row in enumerate(table.itertuples(index=False)):
            for c, value in enumerate(row):
                text = f"{value:.4f}" if isinstance(value, float) else str(value)
                widget.setItem(r, c, QTableWidgetItem(text))
        widget.resizeColumnsToContents()

    def _fill_compare(self) -> None:
        rows = [stats.assign(session=name).reset_index()
                for name, (_, _, stats) in self.sessions.items()]
        table = pd.concat(rows)[["session", "estimator", *STAT_COLUMNS]]
        self._fill_table(self.compare, table)

    # --- drill-down --------------------------------------------------------------------

    def _clicked(self, event: object) -> None:
        x, y = getattr(event, "xdata", None), getattr(event, "ydata", None)
        if x is None or y is None or self.current is None:
            return
        pts = self._points
        if pts.empty:
            return
        nearest = int(np.argmin((pts["x"] - x) ** 2 + (pts["y"] - y) ** 2))
        self.drill_down(int(pts.index[nearest]))

    def drill_down(self, point: int) -> None:
        session = self.sessions[self.current][0]  # type: ignore[index]
        cap = session.captures
        rows = np.flatnonzero(cap.point_idx == point)
        truth = float(session.points.loc[point, "true_distance_m"])
        self.drill_label.setText(f"Point {point}: {len(rows)} window(s), true distance "
                                 f"{truth:.3f} m")
        for item in self._drill_items:  # remove our own items; PlotItem.clear() crashes
            item.getViewBox().removeItem(item) if item.getViewBox() else None
        self._drill_items = []
        for k in rows:
            self._drill_items.append(self.drill_windows.plot(cap.windows[k]))
            comp = PulseCompressor.from_config(session.setup.ranging,
                                               fs_hz=float(cap.ai_rate_hz[k]),
                                               wake_delay_s=float(cap.trigger_instant_s[k]))
            prof = comp.profile(cap.windows[k])
            self._drill_items.append(self.drill_corr.plot(prof.distance_m, prof.envelope))
        self._drill_truth.setValue(truth)

    # --- files -------------------------------------------------------------------------

    def _open_dialog(self) -> None:
        path, _ = QFileDialog.getOpenFileName(self, "Open session", "sessions",
                                              "Sessions (*.labapp)")
        if path:
            self.open_session(Path(path))

    def export(self, folder: Path) -> list[Path]:
        """The headless replay's tables and figures for the current session."""
        session, frame, stats = self.sessions[self.current]  # type: ignore[index]
        return write_outputs(session, frame, stats, self.labels, folder)

    def _export_dialog(self) -> None:
        if self.current is None:
            return
        folder = QFileDialog.getExistingDirectory(self, "Export tables and figures to")
        if folder:
            written = self.export(Path(folder))
            self.status.setText(f"wrote {len(written)} files to {folder}")

