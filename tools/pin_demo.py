"""Rewrites tests/data/demo_estimates.csv and demo_points.csv from sessions/demo.labapp: every
estimator's per-capture estimates (repr'd floats) and each point's fused estimate, which
tests/test_replay_identical.py then holds the replay to. Run it only when a change is meant
to change the demo's numbers (say why in the commit): `python tools/pin_demo.py`."""

from __future__ import annotations

from pathlib import Path

from labapp.replay import estimates, point_estimates, replay_runs
from labapp.session.session import Session

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "tests" / "data"


def main() -> None:
    session = Session.load(ROOT / "sessions" / "demo.labapp")
    runs = replay_runs(None)
    labels = [r.label for r in runs]
    frame = estimates(session, runs, workers=1)
    with (DATA / "demo_estimates.csv").open("w", newline="") as fh:
        fh.write(",".join(["capture", *labels]) + "\n")
        for _, row in frame.iterrows():
            fh.write(",".join([str(int(row["capture"])),
                               *(repr(float(row[k])) for k in labels)]) + "\n")
    points = point_estimates(session, frame, runs, workers=1)
    with (DATA / "demo_points.csv").open("w", newline="") as fh:
        fh.write(",".join(["point", "fusion", *labels]) + "\n")
        for _, row in points.iterrows():
            fh.write(",".join([str(int(row["point"])), str(row["fusion"]),
                               *(repr(float(row[k])) for k in labels)]) + "\n")
    print(points["fusion"].value_counts().to_string())


if __name__ == "__main__":
    main()
