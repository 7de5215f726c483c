"""A matplotlib figure in a panel, built and drawn by the rendering process (labapp.gui.render).

The panel holds a Plot (a recipe) and shows the image the child process drew at the panel's
size; resizing asks for a new image once the resizing stops. A click is mapped back to data
coordinates through the drawn axes' places, so handlers get them as matplotlib events do.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from concurrent.futures import Future
from dataclasses import dataclass
from typing import Any

from PySide6.QtCore import QPointF, QSize, Qt, QTimer
from PySide6.QtGui import QColor, QImage, QMouseEvent, QPainter, QPaintEvent, QResizeEvent
from PySide6.QtWidgets import QSizePolicy, QWidget

from labapp.gui import render, theme
from labapp.gui.render import AxesPlace, Plot, Rendered


@dataclass(frozen=True)
class Click:
    """What a handler gets for a click: like matplotlib's MouseEvent (xdata None outside)."""

    xdata: float | None
    ydata: float | None
    inaxes: AxesPlace | None
    button: int


class FigureView(QWidget):
    """Shows what the last Plot draws; draws it again (in the child process) on resize."""

    def __init__(self, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.plot: Plot | None = None
        self.shown: Rendered | None = None
        self._image: QImage | None = None
        self._handlers: list[tuple[str, Callable[[Any], Any]]] = []
        self._future: Future[Rendered] | None = None
        self._again = False  # asked for while one was being drawn
        self.error = ""
        self._poll = QTimer(self)
        self._poll.setInterval(20)
        self._poll.timeout.connect(self._collect)
        self._resized = QTimer(self)
        self._resized.setSingleShot(True)
        self._resized.setInterval(120)  # a drag of the splitter draws once, at its end
        self._resized.timeout.connect(self._request)
        self.setSizePolicy(QSizePolicy.Policy.Expanding, QSizePolicy.Policy.Expanding)
        self.setAttribute(Qt.WidgetAttribute.WA_OpaquePaintEvent)

    # --- the figure ------------------------------------------------------------------------

    def show_plot(self, plot: Plot) -> None:
        self.plot = plot
        self._request()

    def change(self, change: Callable[..., Any], *args: Any) -> None:
        """Change the figure on screen (change(fig, *args): e.g. mark a cell), draw again."""
        if self.plot is not None:
            self.show_plot(self.plot.changed(change, *args))

    def clear(self) -> None:
        self.plot, self.shown, self._image = None, None, None
        self.update()

    def is_current(self) -> bool:
        """Nothing waits to be drawn and the image has the panel's size."""
        return (self._future is None and not self._again and self._image is not None
                and not self._resized.isActive()
                and abs(self._image.width() - self._pixels(self.width())) <= 1
                and abs(self._image.height() - self._pixels(self.height())) <= 1)

    @property
    def device_pixel_ratio(self) -> float:
        return float(self.devicePixelRatioF() or 1.0)

    @property
    def axes(self) -> tuple[AxesPlace, ...]:
        return self.shown.axes if self.shown is not None else ()

    @property
    def suptitle(self) -> str:
        return self.shown.suptitle if self.shown is not None else ""

    @property
    def size_px(self) -> tuple[int, int]:
        """The drawn figure's size in device pixels."""
        return (self.shown.width, self.shown.height) if self.shown is not None else (0, 0)

    def to_widget(self, x: float, y: float, axes: int = 0) -> QPointF:
        """Where a data point of an axes is in the panel (logical pixels, top left origin)."""
        px, py = self.axes[axes].to_pixels(x, y)
        ratio = self.device_pixel_ratio
        return QPointF(px / ratio, self.height() - py / ratio)

    def _pixels(self, logical: int) -> int:
        return round(logical * self.device_pixel_ratio)

    def _request(self) -> None:
        if self.plot is None:
            return
        if self._future is not None:
            self._again = True
            return
        width, height = max(self.width(), 50), max(self.height(), 50)
        self._future = render.submit(self.plot, width, height, self.device_pixel_ratio)
        self._poll.start()

    def _collect(self) -> None:
        future = self._future
        if future is None or not future.done():
            return
        self._future = None
        self._poll.stop()
        try:
            done = future.result()
        except Exception as exc:  # a figure that cannot be drawn: say so in the panel
            logging.getLogger(__name__).exception("a figure could not be drawn")
            self.error = f"the figure could not be drawn: {type(exc).__name__}: {exc}"
            self._image = None
        else:
            self.error = ""
            self.shown = done
            image = QImage(done.rgba, done.width, done.height, QImage.Format.Format_RGBA8888)
            image.setDevicePixelRatio(done.ratio)
            self._image = image.copy()  # owns its pixels
        self.update()
        if self._again:
            self._again = False
            self._request()

    # --- Qt --------------------------------------------------------------------------------

    def sizeHint(self) -> QSize:
        return QSize(640, 480)

    def paintEvent(self, event: QPaintEvent) -> None:
        painter = QPainter(self)
        painter.fillRect(self.rect(), QColor(theme.BACKGROUND))
        if self._image is not None:
            painter.drawImage(0, 0, self._image)
        elif self.error:
            painter.setPen(QColor(theme.ERROR))
            painter.drawText(self.rect(), Qt.AlignmentFlag.AlignCenter, self.error)
        painter.end()

    def resizeEvent(self, event: QResizeEvent) -> None:
        super().resizeEvent(event)
        self._resized.start()

    def on(self, event: str, handler: Callable[[Any], Any]) -> None:
        """Call handler(Click) for "button_press_event"."""
        self._handlers.append((event, handler))

    def mousePressEvent(self, event: QMouseEvent) -> None:
        ratio = self.device_pixel_ratio
        x = event.position().x() * ratio
        y = (self.height() - event.position().y()) * ratio  # matplotlib's origin: bottom
        click = Click(None, None, None, int(event.button().value))
        for place in self.axes:
            if place.contains(x, y):
                xdata, ydata = place.to_data(x, y)
                click = Click(xdata, ydata, place, click.button)
                break
        for name, handler in self._handlers:
            if name == "button_press_event":
                handler(click)
