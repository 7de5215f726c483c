"""Figures built and rendered in a process of their own (no Qt here).

A figure with a colour bar and constrained layout costs 0.3 to 1.5 s of Python to build and
draw. On the GUI thread that froze the window; on a thread of the GUI's process it still took
the interpreter's lock from the event loop, and matplotlib objects released by the GUI thread's
garbage collector while the rendering thread drew deadlocked the two. So a Plot (a picklable
recipe: a figure function, its data, the changes made to it since) is drawn by a child process
at the panel's size, which returns the pixels and, for mapping clicks back to data, where each
axes sits and what it spans.
"""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import Future
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from labapp.gui.child import ChildProcess


@dataclass(frozen=True)
class Plot:
    """build(*args, **kwargs) makes the figure; each (change, args) is then applied to it."""

    build: Callable[..., Any]
    args: tuple[Any, ...] = ()
    kwargs: dict[str, Any] = field(default_factory=dict)
    changes: tuple[tuple[Callable[..., Any], tuple[Any, ...]], ...] = ()

    def changed(self, change: Callable[..., Any], *args: Any) -> Plot:
        return Plot(self.build, self.args, self.kwargs, (*self.changes, (change, args)))


@dataclass(frozen=True)
class AxesPlace:
    """Where an axes is drawn (pixels from the bottom left) and the data it spans."""

    bbox: tuple[float, float, float, float]  # x0, y0, x1, y1
    xlim: tuple[float, float]
    ylim: tuple[float, float]
    xscale: str
    yscale: str
    title: str

    def contains(self, x: float, y: float) -> bool:
        x0, y0, x1, y1 = self.bbox
        return x0 <= x <= x1 and y0 <= y <= y1

    def to_data(self, x: float, y: float) -> tuple[float, float]:
        x0, y0, x1, y1 = self.bbox
        return (_between(self.xlim, (x - x0) / (x1 - x0), self.xscale),
                _between(self.ylim, (y - y0) / (y1 - y0), self.yscale))

    def to_pixels(self, x: float, y: float) -> tuple[float, float]:
        x0, y0, x1, y1 = self.bbox
        return (x0 + (x1 - x0) * _fraction(self.xlim, x, self.xscale),
                y0 + (y1 - y0) * _fraction(self.ylim, y, self.yscale))


def _fraction(lim: tuple[float, float], v: float, scale: str) -> float:
    if scale == "log":
        return float((np.log10(v) - np.log10(lim[0])) / (np.log10(lim[1]) - np.log10(lim[0])))
    return (v - lim[0]) / (lim[1] - lim[0])


def _between(lim: tuple[float, float], f: float, scale: str) -> float:
    if scale == "log":
        lo, hi = np.log10(lim[0]), np.log10(lim[1])
        return float(10 ** (lo + f * (hi - lo)))
    return lim[0] + f * (lim[1] - lim[0])


@dataclass(frozen=True)
class Rendered:
    rgba: bytes
    width: int  # pixels
    height: int
    ratio: float  # device pixels per logical pixel
    axes: tuple[AxesPlace, ...]
    suptitle: str


def render(plot: Plot, width: int, height: int, ratio: float) -> Rendered:
    """In the child: the plot's figure at width x height logical pixels, as RGBA."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    from labapp.gui import theme

    with theme.figure_style():
        fig = plot.build(*plot.args, **plot.kwargs)
        for change, args in plot.changes:
            change(fig, *args)
        fig.set_dpi(100 * ratio)
        fig.set_size_inches(width / 100, height / 100)
        canvas = FigureCanvasAgg(fig)
        canvas.draw()
    pixels = np.asarray(canvas.buffer_rgba())
    places = tuple(AxesPlace(tuple(float(v) for v in ax.bbox.extents),  # type: ignore[arg-type]
                             tuple(map(float, ax.get_xlim())),  # type: ignore[arg-type]
                             tuple(map(float, ax.get_ylim())),  # type: ignore[arg-type]
                             ax.get_xscale(), ax.get_yscale(), ax.get_title())
                   for ax in fig.axes if ax.get_visible() and ax.get_navigate())
    return Rendered(pixels.tobytes(), pixels.shape[1], pixels.shape[0], ratio, places,
                    fig.get_suptitle())


_CHILD = ChildProcess()


def submit(plot: Plot, width: int, height: int, ratio: float) -> Future[Rendered]:
    """render() in the rendering process."""
    return _CHILD.submit(render, plot, width, height, ratio)
