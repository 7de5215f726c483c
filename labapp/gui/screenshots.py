"""Render a screenshot of each main view of the real app, offscreen, into a folder.

python -m labapp.gui.screenshots docs/screenshots
"""

from __future__ import annotations

import os
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")


def main(out: Path) -> list[Path]:
    from PySide6.QtWidgets import QApplication

    from labapp.defaults import DEFAULT_CONFIG
    from labapp.gui.app import MainWindow

    app = QApplication.instance() or QApplication([])
    out.mkdir(parents=True, exist_ok=True)
    window = MainWindow(mock=True)
    window.setup_view.load_file(DEFAULT_CONFIG)  # the paper's set-up, whatever was last used
    window.resize(1400, 900)
    window.show()
    shots: list[Path] = []

    def shoot(name: str) -> None:
        for _ in range(5):
            app.processEvents()
        path = out / f"{name}.png"
        window.grab().save(str(path))
        shots.append(path)

    shoot("setup")
    with tempfile.TemporaryDirectory() as tmp:
        window.out.setText(str(Path(tmp) / "screenshot.labapp"))
        window.start()
        shot_run = False
        deadline = time.monotonic() + 120
        while window.run_view.is_running() and time.monotonic() < deadline:
            app.processEvents()
            time.sleep(0.005)
            if not shot_run and window.run_view.progress.value() >= 40:
                window.tabs.setCurrentWidget(window.run_view)
                shoot("run")
                shot_run = True
        for _ in range(50):  # the run's end opens the session in Analysis, replayed on a thread
            app.processEvents()
            time.sleep(0.01)
        while window.analysis.is_busy() and time.monotonic() < deadline:
            app.processEvents()
            time.sleep(0.01)
        for _ in range(20):  # let the figures redraw at their final size
            app.processEvents()
            time.sleep(0.01)
        window.tabs.setCurrentWidget(window.analysis)
        shoot("analysis")
        window.analysis.drill_down(int(window.analysis.sessions["screenshot"][0].points.index[9]))
        inner = window.analysis.findChild(type(window.tabs))
        assert inner is not None  # the Analysis view's own tabs
        inner.setCurrentIndex(2)
        shoot("analysis_drilldown")
    window.close()
    return shots


if __name__ == "__main__":
    for path in main(Path(sys.argv[1] if len(sys.argv) > 1 else "docs/screenshots")):
        print(f"wrote {path}")
