"""Replay's per-point fusion: the demo's three windows per point, the JSON "points", the
per-point CSV and heatmaps, a point recorded in two pieces, a damaged window."""

from __future__ import annotations

import json
from dataclasses import fields, replace
from pathlib import Path

import numpy as np
import pytest

from labapp.cli import main
from labapp.replay import estimates, point_estimates, replay_runs
from labapp.session.session import Session
from labapp.session.store import Captures

DEMO = Path(__file__).resolve().parents[1] / "sessions" / "demo.labapp"
RUNS = replay_runs(["adaptive", "maximum"])


@pytest.fixture(scope="module")
def demo() -> tuple[Session, object, object]:
    session = Session.load(DEMO)
    frame = estimates(session, RUNS, workers=1)
    return session, frame, point_estimates(session, frame, RUNS, workers=1)


def test_every_demo_point_fuses_its_three_windows_coherently(demo) -> None:
    session, frame, points = demo
    assert points["point"].tolist() == sorted(session.points.index)
    assert (points["windows"] == 3).all() and (points["fusion"] == "coherent").all()
    truth = session.points.loc[points["point"], "true_distance_m"].to_numpy()
    np.testing.assert_array_equal(points["true_distance_m"].to_numpy(), truth)
    label = RUNS[0].label
    single = np.abs(frame[label] - frame["true_distance_m"])
    fused = np.abs(points[label] - points["true_distance_m"])
    # the demo's mock has no trigger jitter: the fused window is the plain mean of three
    assert np.median(fused) <= np.median(single)


def test_a_point_recorded_in_two_pieces_fuses_as_one(demo) -> None:
    """One window of point 5 recorded amid point 3's, the other two at the end (as if
    resumed later): both points fuse as when their windows were consecutive."""
    session, frame, points = demo
    cap = session.captures
    others = np.flatnonzero(cap.point_idx != 5).tolist()
    five = np.flatnonzero(cap.point_idx == 5).tolist()
    moved = others[:10] + five[:1] + others[10:] + five[1:]
    shuffled = Captures(*(getattr(cap, f.name)[moved] for f in fields(cap)))
    again = point_estimates(replace(session, _captures=shuffled), frame, RUNS, workers=1)
    assert again.equals(points)
    # the same on two worker processes (each point aligned by one), the split point too
    assert point_estimates(replace(session, _captures=shuffled), frame, RUNS,
                           workers=2).equals(points)


def test_a_damaged_window_makes_its_point_the_median(demo) -> None:
    session, frame, _ = demo
    cap = session.captures
    windows = cap.windows.copy()
    k = int(np.flatnonzero(cap.point_idx == 20)[1])
    windows[k, 40:56] = np.abs(windows[k]).max() * np.sign(np.sin(np.arange(16)))
    damaged = replace(session, _captures=replace(cap, windows=windows))
    frame = estimates(damaged, RUNS, workers=1)
    points = point_estimates(damaged, frame, RUNS, workers=1).set_index("point")
    assert points.loc[20, "fusion"] == "median"
    assert (points.drop(index=20)["fusion"] == "coherent").all()
    for run in RUNS:
        mine = frame.loc[frame["point"] == 20, run.label]
        assert points.loc[20, run.label] == pytest.approx(float(np.median(mine)))


def test_the_replay_command_reports_points(tmp_path: Path, capsys: pytest.CaptureFixture
                                           ) -> None:
    assert main(["replay", str(DEMO), "--estimators", "adaptive", "maximum", "--json",
                 "--out", str(tmp_path)]) == 0
    out = json.loads(capsys.readouterr().out)
    assert list(out["points"]) == list(out["estimators"])
    for label, row in out["points"].items():
        assert set(row) == {"p50", "p95", "n"} and row["n"] == 63, label
    assert out["point_fusion"] == {"coherent": 63}
    import pandas as pd

    points = pd.read_csv(tmp_path / "demo_points.csv")
    assert len(points) == 63 and {"point", "fusion", "windows", "adaptive"} <= set(points)
    stats = pd.read_csv(tmp_path / "demo_point_statistics.csv", index_col=0)
    assert stats.loc["adaptive", "p50"] == pytest.approx(out["points"]["adaptive"]["p50"])
    for label in ("adaptive", "maximum"):
        assert (tmp_path / f"demo_heatmap_fused_{label}.png").stat().st_size > 0
        assert (tmp_path / f"demo_heatmap_{label}.png").stat().st_size > 0


def test_progress_goes_to_on_advance(demo, capsys) -> None:
    session, frame, points = demo
    calls: list[tuple[int, int]] = []
    aligned: list[tuple[int, int]] = []
    again = point_estimates(session, frame, RUNS, workers=1,
                            on_advance=lambda done, total: calls.append((done, total)),
                            on_align=lambda done, total: aligned.append((done, total)))
    assert again.equals(points)
    assert calls and calls[-1][0] == calls[-1][1] == len(calls)
    assert aligned == [(k, 63) for k in range(1, 64)]  # point by point
    assert capsys.readouterr().err == ""  # no bar where callbacks take the progress


def test_several_speakers_fuse_per_point_and_speaker(small_setup, tmp_path: Path) -> None:
    """Speakers played in turn at every repetition: each (point, speaker) fuses its own
    repetitions, against that speaker's distance."""
    config = small_setup(repetitions=3, extra="[[extra_speakers]]\nposition_m = [0.5, 0.5, 1.5]\n")
    out = tmp_path / "two.labapp"
    assert main(["record", "--mock", "--config", str(config), "--out", str(out)]) == 0
    session = Session.load(out)
    runs = replay_runs(["adaptive"])
    frame = estimates(session, runs, workers=1)
    points = point_estimates(session, frame, runs, workers=1)
    assert len(points) == 2 * len(session.points) and (points["windows"] == 3).all()
    assert (points["fusion"] == "coherent").all()
    truth = frame.groupby(["point", "speaker"])["true_distance_m"].first().to_numpy()
    np.testing.assert_array_equal(points["true_distance_m"].to_numpy(), truth)
    assert np.median(np.abs(points["adaptive"] - points["true_distance_m"])) < 0.02
