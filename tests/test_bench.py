"""bench's per-window figure is the shortest of its calls on each window: load only adds
time. A fake clock makes the test independent of the machine's load."""

import numpy as np

import labapp.bench as bench


def test_each_window_counts_its_shortest_call(monkeypatch):
    now = [0.0]
    durations = iter([5.0, 1.0, 3.0,  # window 0: the middle call is the shortest
                      2.0, 2.0, 7.0])  # window 1
    monkeypatch.setattr(bench, "_cpu_s", lambda: now[0])
    calls = []

    def work(window: np.ndarray) -> None:
        calls.append(float(window[0]))
        now[0] += next(durations)

    assert bench._per_window_s(work, np.array([[0.0], [1.0]])) == [1.0, 2.0]
    assert calls == [0.0, 0.0, 0.0, 1.0, 1.0, 1.0]


def test_every_target_is_printed_beside_its_figure():
    """render puts each target on the line of the figure it is for."""
    result = bench.run(repeats=2, batch=4)
    row = {"s": 2.0, "ratio": 20.0, "target_s": 1.0, "target_ratio": 9.0}
    result["studies"] = {"floor": "numpy", "floor_s": 0.1, "workers": 2,
                         "steps": {name: dict(row, target_s=t)
                                   for name, t in bench.STUDY_TARGETS_S.items()}}
    result["scale"] = {"captures": 10, "record_captures_per_s": None, "rss_limit_mb": 1024.0,
                       "replays": {name: {"s": 1.0, "captures_per_s": 10.0, "peak_rss_mb": 9.0,
                                          "target_captures_per_s": t}
                                   for name, t in bench.SCALE_TARGETS.items()}}
    lines = bench.render(result).splitlines()

    def line_of(start: str) -> str:
        return next(line for line in lines if line.strip().startswith(start))

    assert f"(target {bench.PER_WINDOW_TARGETS_MS['paper']} ms" in line_of("batch of 4")
    for label in ("adaptive", "multipath"):
        assert f"(target {bench.PER_WINDOW_TARGETS_MS[label]} ms" in line_of(f"{label}:")
    for name, seconds in bench.STUDY_TARGETS_S.items():
        assert f"(target {seconds:g} s" in line_of(f"{name}:")
    assert "(target >= 2000)" in line_of("the paper's estimators:")
    assert "(target >= 300)" in line_of("every estimator:")
