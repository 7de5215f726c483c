"""Positioning figures: position error over the grid with the speakers in the room, and the
room's dilution of precision for those speakers (shared by locate and the simulation)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from matplotlib.axes import Axes
from matplotlib.colors import BoundaryNorm
from matplotlib.figure import Figure

from labapp.positioning.gdop import dop
from labapp.report.figures import heatmap_panels

GDOP_STEP_M = 0.05  # the GDOP map's cell
GDOP_LEVELS = (0.5, 0.6, 0.7, 0.8, 0.9, 1.0, 1.2, 1.5, 2.0, 3.0, 5.0, 10.0)


def speakers_text(speakers_xyz: np.ndarray) -> str:
    """'S1 (x, y, z), S2 ...' for a title: the heights the top view does not show."""
    return ", ".join(f"S{k + 1} ({x:g}, {y:g}, {z:g})"
                     for k, (x, y, z) in enumerate(np.asarray(speakers_xyz).reshape(-1, 3)))


def _speakers(ax: Axes, speakers_xyz: np.ndarray) -> None:
    for k, (x, y, _) in enumerate(np.asarray(speakers_xyz).reshape(-1, 3)):
        ax.plot(x, y, marker="*", color="red", markersize=11, clip_on=False)
        ax.annotate(f"S{k + 1}", (x, y), fontsize=7, color="red",
                    xytext=(4, 4), textcoords="offset points", annotation_clip=False)


def error_heatmaps(errors: Mapping[str, np.ndarray], points_xy: np.ndarray,
                   speakers_xyz: np.ndarray, room_xy: Sequence[float], title: str) -> Figure:
    """Horizontal position error per point, one panel per estimator, in the room's frame."""
    fig = heatmap_panels(errors, points_xy, f"{title}\n{speakers_text(speakers_xyz)} m", None,
                         columns=3)
    for ax in fig.axes[:len(errors)]:
        ax.set_xlim(0, room_xy[0])
        ax.set_ylim(0, room_xy[1])
        _speakers(ax, speakers_xyz)
    fig.axes[-1].set_ylabel("horizontal position error (m)")
    return fig


def gdop_map(speakers_xyz: np.ndarray, room_xy: Sequence[float], z_m: float,
             points_xy: np.ndarray | None, title: str, solve_scale: bool = False,
             dims: int = 2) -> Figure:
    """HDOP over the room's floor plan at height z_m: the horizontal error per metre of range
    error, with the speakers and the grid's points."""
    xs = np.arange(GDOP_STEP_M / 2, room_xy[0], GDOP_STEP_M)
    ys = np.arange(GDOP_STEP_M / 2, room_xy[1], GDOP_STEP_M)
    gx, gy = np.meshgrid(xs, ys)
    cells = np.column_stack([gx.ravel(), gy.ravel(), np.full(gx.size, z_m)])
    _, hdop = dop(cells, speakers_xyz, dims=dims, solve_scale=solve_scale)
    fig = Figure(figsize=(6.4, 4.8), layout="constrained")
    ax = fig.subplots()
    shown = np.clip(hdop.reshape(gx.shape), GDOP_LEVELS[0], GDOP_LEVELS[-1])
    norm = BoundaryNorm(GDOP_LEVELS, ncolors=256, extend="both")  # a colour per band
    filled = ax.contourf(gx, gy, shown, levels=list(GDOP_LEVELS), cmap="viridis_r",
                         norm=norm, extend="both")
    lines = ax.contour(gx, gy, shown, levels=list(GDOP_LEVELS[1:-1]), colors="white",
                       linewidths=0.6)
    ax.clabel(lines, fontsize=7, fmt="%g")
    if points_xy is not None:
        ax.plot(points_xy[:, 0], points_xy[:, 1], ".", color="black", markersize=1.5,
                label="grid points")
        ax.legend(fontsize=7, loc="lower right")
    _speakers(ax, speakers_xyz)
    ax.set_xlim(0, room_xy[0])
    ax.set_ylim(0, room_xy[1])
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    fig.colorbar(filled, ax=ax, label="HDOP (horizontal error / range error)", shrink=0.8)
    ax.set_title(f"{title}\n{speakers_text(speakers_xyz)} m", fontsize=9)
    return fig
