"""bench's per-window figure is the shortest of its calls on each window: load only adds
time. A fake clock makes the test independent of the machine's load."""

import numpy as np

import labapp.bench as bench


def test_each_window_counts_its_shortest_call(monkeypatch):
    now = [0.0]
    durations = iter([5.0, 1.0, 3.0,  # window 0: the middle call is the shortest
                      2.0, 2.0, 7.0])  # window 1
    monkeypatch.setattr(bench.time, "perf_counter", lambda: now[0])
    calls = []

    def work(window: np.ndarray) -> None:
        calls.append(float(window[0]))
        now[0] += next(durations)

    assert bench._per_window_s(work, np.array([[0.0], [1.0]])) == [1.0, 2.0]
    assert calls == [0.0, 0.0, 0.0, 1.0, 1.0, 1.0]
