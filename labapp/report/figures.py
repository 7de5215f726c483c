"""Figure builders shared by the headless reports and the GUI's export.

Each function turns data into a matplotlib Figure (no pyplot, so no global state and no
display); `save` writes it. Heatmaps colour |error| on a log scale from 1 mm to 10 m, where
centimetre work and metre-sized outliers are both visible; a CDF's log axis starts below its
smallest error, so a carrier-phase estimator's sub-millimetre estimates are not hidden.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Iterator, Mapping, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import LogNorm
from matplotlib.figure import Figure
from matplotlib.ticker import LogLocator
from PIL import Image

from labapp import outfiles
from labapp.ranging.stats import cdf_points

ERROR_NORM = (1e-3, 10.0)
DPI = 120


def save(fig: Figure, stem: Path, formats: Sequence[str] = ("png",),
         png: PngWriter | None = None) -> list[Path]:
    """The figure in each format; PNGs through `png` (one of its own if none is given)."""
    stem.parent.mkdir(parents=True, exist_ok=True)
    paths = []
    for fmt in formats:
        path = stem.parent / f"{stem.name}.{fmt}"
        if fmt == "png":
            canvas = FigureCanvasAgg(fig)
            fig.set_dpi(DPI)
            canvas.draw()
            with _writer(png) as writer:
                writer.write(path, np.asarray(canvas.buffer_rgba()))
        else:
            with outfiles.written(path) as partial:  # constrained layout fits; "tight" draws twice
                fig.savefig(partial, dpi=DPI, format=fmt)
        paths.append(path)
    return paths


class PngWriter:
    """PNG files compressed on threads of their own while the next figure is drawn (Pillow
    releases the interpreter's lock while it compresses), as RGB where the figure is opaque:
    the same pixels, a third less to compress than RGBA. Leaving the block waits for every
    file, so a stop between two figures leaves no half-written one."""

    def __init__(self) -> None:
        # compressing is slower than drawing (a heatmap: about 4 ms drawn, 6-10 compressed)
        self._pool = ThreadPoolExecutor(max_workers=min(2, os.cpu_count() or 1))
        self._pending: list[Future[None]] = []

    def write(self, path: Path, rgba: np.ndarray) -> Path:
        """Queue the pixels (copied: the canvas draws on) to be written to path."""
        self._pending.append(self._pool.submit(_write_png, path, rgba.copy()))
        return path

    def __enter__(self) -> PngWriter:
        return self

    def __exit__(self, kind: type[BaseException] | None, *_: object) -> None:
        self._pool.shutdown(wait=True)
        if kind is None:  # a file that could not be written fails the block (after the rest)
            for pending in self._pending:
                pending.result()


def _write_png(path: Path, rgba: np.ndarray) -> None:
    pixels = np.ascontiguousarray(rgba[..., :3]) if (rgba[..., 3] == 255).all() else rgba
    # zlib level 3, not Pillow's 6: a third less time for files about 6 % larger
    with outfiles.written(path) as partial:
        Image.fromarray(pixels).save(partial, format="png", dpi=(DPI, DPI), compress_level=3)


@contextmanager
def _writer(png: PngWriter | None) -> Iterator[PngWriter]:
    """png, or a writer of its own, waited for on leaving."""
    if png is not None:
        yield png
    else:
        with PngWriter() as own:
            yield own


def cell_edges(centres: np.ndarray) -> np.ndarray:
    """The edges of cells centred on the distinct coordinates, for pcolormesh (a lone row or
    column is 0.1 m wide)."""
    c = np.unique(centres)
    if c.size == 1:
        return np.array([c[0] - 0.05, c[0] + 0.05])
    mid = (c[:-1] + c[1:]) / 2
    return np.concatenate([[2 * c[0] - mid[0]], mid, [2 * c[-1] - mid[-1]]])


def on_grid(points_xy: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Values placed on the regular grid their points' coordinates span (NaN where none)."""
    xs, ys = np.unique(points_xy[:, 0]), np.unique(points_xy[:, 1])
    grid = np.full((ys.size, xs.size), np.nan)
    ix, iy = np.searchsorted(xs, points_xy[:, 0]), np.searchsorted(ys, points_xy[:, 1])
    grid[iy, ix] = np.clip(values, ERROR_NORM[0], None)
    return grid


def heatmap_panels(errors: Mapping[str, np.ndarray], points_xy: np.ndarray, title: str,
                   source_xy: Sequence[float] | None = None, columns: int = 4) -> Figure:
    """|error| over a regular grid of points, one panel per estimator, one shared colour scale.

    points_xy: (n, 2) positions; the values are placed on the grid their coordinates span.
    """
    xs, ys = np.unique(points_xy[:, 0]), np.unique(points_xy[:, 1])
    labels = list(errors)
    rows = -(-len(labels) // columns)
    cols = -(-len(labels) // rows)  # balanced: 5 panels as 3 + 2, not 4 + 1
    ex, ey = cell_edges(xs), cell_edges(ys)
    size = (5.2, 4.2) if len(labels) == 1 else (3.4 * cols, 2.6 * rows + 0.6)
    fig = Figure(figsize=size, layout="constrained")
    axes = fig.subplots(rows, cols, squeeze=False)
    norm = LogNorm(*ERROR_NORM)
    mesh = None
    for ax, label in zip(axes.ravel(), labels, strict=False):
        grid = on_grid(points_xy, errors[label])
        mesh = ax.pcolormesh(ex, ey, grid, norm=norm, cmap="viridis")
        if source_xy is not None:
            # the source usually sits outside the grid: draw it beyond the axes, unclipped
            ax.plot(*source_xy[:2], marker="*", color="red", markersize=10, clip_on=False)
        ax.set_title(label, fontsize=9)
        ax.set_xlabel("x (m)", fontsize=8)
        ax.set_ylabel("y (m)", fontsize=8)
        ax.set_aspect("equal")
        ax.tick_params(labelsize=7)
    for ax in axes.ravel()[len(labels):]:
        ax.set_visible(False)
    if len(labels) == 1:  # as tall as the panel's aspect asks: no band of white above it
        (x0, x1), (y0, y1) = axes[0, 0].get_xlim(), axes[0, 0].get_ylim()
        fig.set_size_inches(5.2, float(np.clip(3.6 * (y1 - y0) / (x1 - x0) + 1.3, 2.8, 7.0)))
    if mesh is not None:
        # the ends stand for beyond them too: below 1 mm and above 10 m
        fig.colorbar(mesh, ax=axes, label="|error| (m)", shrink=0.8, extend="both")
    fig.suptitle(title)
    return fig


@dataclass(frozen=True)
class Heatmaps:
    """Heatmaps under one figure title: |error| per label (aligned with the points), and the
    file stem each label is saved to."""

    title: str
    errors: Mapping[str, np.ndarray]
    stems: Mapping[str, Path]


def save_heatmaps(maps: Sequence[Heatmaps], points_xy: np.ndarray,
                  source_xy: Sequence[float] | None, formats: Sequence[str] = ("png",),
                  advance: Callable[[], None] | None = None,
                  png: PngWriter | None = None) -> list[Path]:
    """heatmap_panels({label: m.errors[label]}, points_xy, m.title, source_xy, 1) saved to
    m.stems[label] for every map m and label, all drawn on one figure: the panels differ
    only in their cells, their title and the figure's title.

    The figure is built and laid out once. PNGs are blitted (matplotlib's own technique for
    animations): what never changes is rendered once, and each label redraws over it only
    the cells, the source marker, the frame and the titles, in their usual z-order; they are
    compressed through `png` (one of its own if none is given) while the next is drawn.
    Other formats (SVG) are saved whole from the same figure. advance() follows every file.
    """
    cells = [(m, label) for m in maps for label in m.errors]
    if not cells:
        return []
    first, label = cells[0]
    fig = heatmap_panels({label: first.errors[label]}, points_xy, first.title, source_xy, 1)
    ax = fig.axes[0]
    mesh = ax.collections[0]
    heading = fig.suptitle(first.title)  # the Text heatmap_panels made, as it made it
    changing = [mesh, *ax.lines, *ax.spines.values(), ax.title]

    def show(m: Heatmaps, label: str) -> Path:
        mesh.set_array(np.ma.masked_invalid(on_grid(points_xy, m.errors[label])))
        ax.title.set_text(label)
        heading.set_text(m.title)
        m.stems[label].parent.mkdir(parents=True, exist_ok=True)
        return m.stems[label]

    written = []
    if "png" in formats:
        canvas = FigureCanvasAgg(fig)
        fig.set_dpi(DPI)
        for artist in (*changing, heading):
            artist.set_animated(True)
        canvas.draw()  # lays the figure out and renders what never changes
        unchanging = canvas.copy_from_bbox(fig.bbox)
        with _writer(png) as writer:
            for m in maps:  # the figure's title drawn once per map, the rest once per label
                heading.set_text(m.title)
                canvas.restore_region(unchanging)
                fig.draw_artist(heading)
                background = canvas.copy_from_bbox(fig.bbox)
                for label in m.errors:
                    stem = show(m, label)
                    canvas.restore_region(background)
                    for artist in changing:
                        fig.draw_artist(artist)
                    written.append(writer.write(stem.parent / f"{stem.name}.png",
                                                np.asarray(canvas.buffer_rgba())))
                    if advance is not None:
                        advance()
        for artist in (*changing, heading):
            artist.set_animated(False)
    for fmt in (f for f in formats if f != "png"):
        for m, label in cells:
            written += save(fig, show(m, label), (fmt,))
            if advance is not None:
                advance()
    return written


_LEGEND_INSIDE_MAX = 8  # more curves than this and the legend moves beside the axes
_LEGEND_ROWS_MAX = 20  # legend entries a column holds beside a 4.5 inch tall axes
_LINE_STYLES = ("-", "--", ":")


def log_error_range(errors: Mapping[str, np.ndarray]) -> tuple[float, float]:
    """A log |error| axis on which no estimate lies below the start: from the decade at or
    below the smallest positive error (never above 1 mm) to the decade above the largest."""
    finite = np.concatenate([np.asarray(e, dtype=float)[np.isfinite(e)] for e in
                             errors.values()] or [np.zeros(0)])
    positive = finite[finite > 0]
    lo = 10.0 ** np.floor(np.log10(positive.min())) if positive.size else ERROR_NORM[0]
    hi = 10.0 ** np.ceil(np.log10(positive.max())) if positive.size else ERROR_NORM[1]
    return min(lo, ERROR_NORM[0]), max(hi, 10 * lo)


def cdf_figure(errors: Mapping[str, np.ndarray], title: str) -> Figure:
    """Empirical CDF of |error| per estimator; failed estimates keep a curve below 1. The
    axis hides no estimate (log_error_range): a curve that starts above 0 at its left end
    has estimates that small, not clipped ones."""
    many = len(errors) > _LEGEND_INSIDE_MAX
    # beside the axes, in as many columns as keep each one within the axes' height (a
    # calibrated replay has twice the estimators: a single column would crush the axes)
    columns = math.ceil(len(errors) / _LEGEND_ROWS_MAX)
    lo, hi = log_error_range(errors)
    fig = Figure(figsize=(7.0 + 2.5 * columns if many else 7.0, 4.5), layout="constrained")
    ax = fig.subplots()
    for k, (label, err) in enumerate(errors.items()):
        x, f = cdf_points(err)
        # each curve starts at 0 on the axis start: exact zeros (only these can sit on a
        # log axis's start) are drawn there
        x, f = np.concatenate([[lo], np.maximum(x, lo)]), np.concatenate([[0.0], f])
        # ten colours, then the next line style: every curve stays tellable apart
        ax.step(x, f, where="post", label=label, linewidth=1.2,
                color=f"C{k % 10}", linestyle=_LINE_STYLES[k // 10 % len(_LINE_STYLES)])
    ax.set_xscale("log")
    ax.set_xlim(lo, hi)
    # minor ticks at 2 and 5: a grid that stays readable over the 8 decades a carrier-phase
    # estimator spans (and a fifth of the tick objects to lay out)
    ax.xaxis.set_minor_locator(LogLocator(subs=(2.0, 5.0)))
    ax.set_ylim(0, 1)
    ax.set_xlabel("|error| (m)")
    ax.set_ylabel("fraction of estimates")
    ax.grid(True, which="both", alpha=0.3)
    if many:
        ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), ncols=columns)
    else:
        ax.legend(fontsize=7, loc="lower right")  # the corner a CDF leaves empty
    ax.set_title(title)
    return fig


def distribution_figure(samples: np.ndarray, true_m: float, normal: tuple[float, float],
                        kde: tuple[np.ndarray, np.ndarray], title: str) -> Figure:
    """Histogram of estimates with the normal fit and the Epanechnikov kernel density."""
    from scipy.stats import norm

    fig = Figure(figsize=(7.0, 4.0), layout="constrained")
    ax = fig.subplots()
    grid, density = kde
    ax.hist(samples, bins=240, range=(grid[0], grid[-1]), density=True, color="0.75",
            label="estimates")
    ax.plot(grid, norm.pdf(grid, *normal), label=f"normal fit (sigma {normal[1] * 1e3:.1f} mm)")
    ax.plot(grid, density, label="Epanechnikov kernel density")
    ax.axvline(true_m, color="red", linestyle="--", label="true distance")
    ax.set_xlim(grid[0], grid[-1])
    ax.set_xlabel("estimated distance (m)")
    ax.set_ylabel("density (1/m)")
    ax.legend(fontsize=8)
    ax.set_title(title)
    return fig


def ppf_curves_figure(ppf: np.ndarray, curves: Mapping[str, np.ndarray], title: str) -> Figure:
    fig = Figure(figsize=(7.0, 4.0), layout="constrained")
    ax = fig.subplots()
    for name, values in curves.items():
        ax.plot(ppf, values, label=name)
    ax.set_xlabel("peak prominence factor (fraction of the largest prominence)")
    ax.set_ylabel("|error| (m)")
    ax.set_yscale("log")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    ax.set_title(title)
    return fig


def ppf_fit_figure(snr_db: np.ndarray, optimal: np.ndarray, band: np.ndarray,
                   fit: tuple[np.ndarray, np.ndarray] | None, title: str) -> Figure:
    """Optimal PPF per SNR, the band of PPFs within 0.25 m of the best P95, and the fit."""
    fig = Figure(figsize=(7.0, 4.0), layout="constrained")
    ax = fig.subplots()
    ax.errorbar(snr_db, optimal, yerr=[optimal - band[:, 0], band[:, 1] - optimal], fmt="o",
                capsize=4, label="optimal PPF (min P95), band: P95 within 0.25 m")
    if fit is not None:
        ax.plot(*fit, label="exponential fit")
    ax.set_xlabel("SNR (dB)")
    ax.set_ylabel("PPF")
    ax.grid(True, alpha=0.3)
    ax.legend()
    ax.set_title(title)
    return fig


def battery_life_figure(rates_hz: np.ndarray, years_by_awake: Mapping[float, np.ndarray],
                        title: str) -> Figure:
    """Battery life against measurement rate, one curve per awake time."""
    fig = Figure(figsize=(7.0, 4.5), layout="constrained")
    ax = fig.subplots()
    for awake, years in years_by_awake.items():
        ax.loglog(rates_hz, years, label=f"awake {awake * 1e3:g} ms")
    ax.axvline(1.0, color="0.5", linestyle=":", label="1 measurement / s")
    ax.set_xlabel("measurement rate (1/s)")
    ax.set_ylabel("battery life (years)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(title)
    return fig
