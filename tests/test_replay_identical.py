"""Speed-ups never change a result: the demo session replays to the very estimates recorded
before them (tests/data/demo_estimates.csv, written by `labapp replay`, every estimator, as
repr'd floats).

The paper's estimators are equal to the last bit, in the in-process path (one worker) and in
the command's per-capture CSV. The estimators beyond the paper are equal to 1 um
(BEYOND_PAPER_M): they fit batches of windows together (multipath's greedy echoes through a
Cholesky factor in place of lstsq, batched lobe tops and carrier phases), which changes their
last bits (every demo estimate within 1e-10 m); a carrier-crest slip (about 1 cm) still
fails.
"""

import csv
from pathlib import Path

import numpy as np

from labapp.cli import main

ROOT = Path(__file__).resolve().parents[1]
DEMO = ROOT / "sessions" / "demo.labapp"
REFERENCE = Path(__file__).parent / "data" / "demo_estimates.csv"
BEYOND_PAPER_M = 1e-6


def assert_as_recorded(label: str, values: np.ndarray, recorded: list[str]) -> None:
    """A column equals its recorded one: bit for bit for the paper's estimators, to
    BEYOND_PAPER_M for the others (NaN where the recorded one is NaN, both ways)."""
    from labapp.ranging.estimators import get

    expected = np.array([float(v) for v in recorded])
    if get(label.split("[")[0]).paper:
        np.testing.assert_array_equal(values, expected, err_msg=label)
    else:
        np.testing.assert_allclose(values, expected, rtol=0, atol=BEYOND_PAPER_M, err_msg=label)


def reference_text() -> dict[str, list[str]]:
    """The reference as text, column by column (capture ids included)."""
    with REFERENCE.open(newline="") as fh:
        rows = list(csv.reader(fh))
    return {name: [r[k] for r in rows[1:]] for k, name in enumerate(rows[0])}


def test_demo_estimates_are_the_recorded_ones():
    from labapp.replay import estimates, replay_runs
    from labapp.session.session import Session

    reference = reference_text()
    frame = estimates(Session.load(DEMO), replay_runs(None), workers=1)
    assert [int(c) for c in reference["capture"]] == frame["capture"].tolist()
    labels = [k for k in reference if k != "capture"]
    assert labels == [c for c in frame.columns if c in reference and c != "capture"]
    for label in labels:
        assert_as_recorded(label, frame[label].to_numpy(), reference[label])


def test_streamed_in_small_chunks_the_estimates_are_the_same(monkeypatch):
    """Replay reads the windows CAPTURE_CHUNK at a time and hands each chunk's rows on as
    they are done; chunking changes no bit."""
    import labapp.replay
    from labapp.replay import estimates, replay_runs
    from labapp.session.session import Session

    monkeypatch.setattr(labapp.replay, "CAPTURE_CHUNK", 50)
    session = Session.load(DEMO, windows=False)
    parts = []
    frame = estimates(session, replay_runs(None), workers=1, on_rows=parts.append)
    assert [len(p) for p in parts] == [50, 50, 50, 39]
    assert frame["capture"].tolist() == [c for p in parts for c in p["capture"]]
    reference = reference_text()
    assert [int(c) for c in reference.pop("capture")] == frame["capture"].tolist()
    for label, column in reference.items():
        assert_as_recorded(label, frame[label].to_numpy(), column)


def test_the_replay_command_writes_the_recorded_estimates(tmp_path, capsys):
    assert main(["replay", str(DEMO), "--out", str(tmp_path), "--json", "--workers", "2"]) == 0
    capsys.readouterr()
    with (tmp_path / "demo_captures.csv").open(newline="") as fh:
        rows = list(csv.reader(fh))
    written = {name: [r[k] for r in rows[1:]] for k, name in enumerate(rows[0])}
    reference = reference_text()
    assert written.pop("capture") == reference.pop("capture")
    for name, column in reference.items():
        assert_as_recorded(name, np.array([float(v) for v in written[name]]), column)
    assert not list(tmp_path.glob("*.svg"))  # SVG only where asked (--svg)


def test_heatmaps_drawn_on_one_shared_figure_are_the_separate_figures(tmp_path):
    """save_heatmaps blits every PNG of every map (the per-capture and the fused maps differ
    in the figure's title) on one figure: pixel for pixel what building each figure on its
    own and saving it gives (the SVGs come from that same figure)."""
    from matplotlib.image import imread

    from labapp.report import figures

    rng = np.random.default_rng(1)
    xy = np.array([(x, y) for y in (1.0, 1.5, 2.0) for x in (2.0, 2.5, 3.0, 3.5)])
    maps = []
    for title in ("t: mean |error|", "t: |error| of the fused windows, a longer title"):
        errors = {f"est{k}[p={k}]": 10 ** rng.uniform(-3.5, 1.2, len(xy)) for k in range(3)}
        errors["est0[p=0]"][4] = np.nan  # a failed point leaves its cell empty
        stems = {label: tmp_path / f"shared_{len(maps)}_{k}" for k, label in enumerate(errors)}
        maps.append(figures.Heatmaps(title, errors, stems))
    written = figures.save_heatmaps(maps, xy, (0.5, 0.5), ("png", "svg"))
    assert len(written) == 12 and all(p.exists() for p in written)
    for m in maps:
        for label, stem in m.stems.items():
            alone = figures.heatmap_panels({label: m.errors[label]}, xy, m.title, (0.5, 0.5), 1)
            figures.save(alone, tmp_path / "alone")
            np.testing.assert_array_equal(imread(stem.with_suffix(".png")),
                                          imread(tmp_path / "alone.png"), err_msg=stem.name)


def test_the_fused_points_are_the_recorded_ones():
    """One fused estimate per point (tests/data/demo_points.csv, written by point_estimates
    when Brent's method found each window's shift to 1e-5 samples): the
    same fusion, and every estimate within BEYOND_PAPER_M. Not to the bit, even for the
    paper's estimators: a fused distance is referred to the windows' mean trigger instant,
    which moves with the shifts' last digits (the largest change: 1.6e-9 m)."""
    from labapp.replay import estimates, point_estimates, replay_runs
    from labapp.session.session import Session

    with (Path(__file__).parent / "data" / "demo_points.csv").open(newline="") as fh:
        rows = list(csv.reader(fh))
    reference = {name: [r[k] for r in rows[1:]] for k, name in enumerate(rows[0])}
    session, runs = Session.load(DEMO), replay_runs(None)
    points = point_estimates(session, estimates(session, runs, workers=1), runs, workers=1)
    assert points["point"].tolist() == [int(p) for p in reference.pop("point")]
    assert points["fusion"].tolist() == reference.pop("fusion")
    assert list(reference) == [r.label for r in runs]
    for label, column in reference.items():
        np.testing.assert_allclose(points[label].to_numpy(), [float(v) for v in column],
                                   rtol=0, atol=BEYOND_PAPER_M, err_msg=label)
