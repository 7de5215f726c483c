"""Rewrites the golden data the tests hold labapp to: tests/data/demo_estimates.csv and
demo_points.csv from sessions/demo.labapp (every estimator's per-capture estimates as repr'd
floats, each point's fused estimate: tests/test_replay_identical.py), and the two small
reports' records (tests/data/reproduction_small.md, estimators_report_small.json: their tests,
run with LABAPP_PIN_GOLDEN=1, write them). Run it only when a change is meant to change
those numbers, and say why in the commit: `python tools/pin_golden.py`."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from labapp.replay import estimates, point_estimates, replay_runs
from labapp.session.session import Session

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "tests" / "data"
REPORT_TESTS = ("tests/test_simulate.py::test_the_reproduction_report_keeps_its_numbers",
                "tests/test_superres.py::"
                "test_estimators_report_runs_end_to_end_on_a_small_configuration")


def main() -> None:
    pin_demo()
    subprocess.run([sys.executable, "-m", "pytest", "-q", *REPORT_TESTS], cwd=ROOT,
                   env={**os.environ, "LABAPP_PIN_GOLDEN": "1"}, check=True)


def pin_demo() -> None:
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
