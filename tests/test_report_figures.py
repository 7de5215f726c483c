"""The report's figures (labapp.report.figures) as a reader of a paper sees them."""

from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.image import imread

from labapp.report import figures

DEMO = Path(__file__).resolve().parents[1] / "sessions" / "demo.labapp"


def test_the_cdf_axis_hides_no_estimate():
    """The demo's adaptive errors are 0.2 mm at the median: on the old 1 mm axis start its
    curve entered at 0.58, as if none were smaller. The axis now starts at the decade below
    the smallest error, every curve at 0 there; exact zeros sit on the start."""
    from labapp.replay import estimates, replay_runs
    from labapp.session.session import Session

    frame = estimates(Session.load(DEMO), replay_runs(["maximum", "adaptive"]))
    errors = {k: np.abs(frame[k] - frame["true_distance_m"]).to_numpy()
              for k in ("maximum", "adaptive")}
    errors["exact"] = np.array([0.0, 0.0, 0.5])
    smallest = min(e[e > 0].min() for e in errors.values())
    fig = figures.cdf_figure(errors, "demo")
    FigureCanvasAgg(fig).draw()
    ax = fig.axes[0]
    lo, hi = ax.get_xlim()
    assert lo <= smallest < 10 * lo and lo < 1e-3 and hi >= 0.5
    for line, err in zip(ax.lines, errors.values(), strict=True):
        x, y = line.get_xdata(), line.get_ydata()
        assert x[0] == lo and y[0] == 0.0 and x.min() >= lo
        below_1mm = np.mean(err[np.isfinite(err)] < 1e-3)
        assert np.interp(1e-3, x, y) >= below_1mm - 1e-12  # nothing below 1 mm is hidden
    x, y = ax.lines[2].get_xdata(), ax.lines[2].get_ydata()
    assert y[x == lo].max() == 2 / 3  # the exact zeros, on the axis start


def test_png_files_are_the_figures_pixels(tmp_path):
    """An opaque figure is written as RGB: the pixels matplotlib renders, alpha dropped; a
    transparent one keeps its alpha."""
    for alpha in (1.0, 0.0):
        fig = figures.cdf_figure({"a": np.array([1e-3, 2e-2, 0.3])}, "t")
        fig.patch.set_alpha(alpha)
        figures.save(fig, tmp_path / "f")
        canvas = FigureCanvasAgg(fig)
        canvas.draw()
        rendered = np.asarray(canvas.buffer_rgba()) / 255.0
        stored = imread(tmp_path / "f.png")
        expected = rendered[..., :3] if alpha == 1.0 else rendered
        np.testing.assert_array_equal(stored, expected.astype(np.float32))


def test_a_single_heatmap_is_as_tall_as_its_grid():
    """One panel keeps the room's aspect (equal axes): a wide room's figure is short, a deep
    room's tall, instead of one height with white bands above and below the wide one."""
    def height(nx: int, ny: int) -> float:
        xy = np.array([(0.3 * i, 0.3 * j) for j in range(ny) for i in range(nx)])
        fig = figures.heatmap_panels({"a": np.full(len(xy), 0.01)}, xy, "t", None, 1)
        return fig.get_size_inches()[1]

    wide, square, deep = height(10, 4), height(6, 6), height(4, 10)
    assert 2.8 <= wide < square < deep <= 7.0
