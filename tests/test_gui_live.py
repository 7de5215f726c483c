"""The Run tab's live estimates never hold the recording back (no Qt: labapp.gui.live)."""

import threading
import time
from concurrent.futures import Future

import pytest

pytest.importorskip("PySide6")

from labapp.gui import live


class SlowChild:
    """A child process whose every estimate takes 60 ms (the real one: 40-90 ms)."""

    def __init__(self):
        self.asked = []

    def submit(self, fn, config, record, runs):
        self.asked.append(record)
        future = Future()
        threading.Timer(0.06, lambda: future.set_result(({"x": float(record)}, None))).start()
        return future


def test_windows_faster_than_their_estimates_are_never_waited_for(monkeypatch):
    child = SlowChild()
    monkeypatch.setattr(live, "_CHILD", child)
    published = []
    estimates = live.LatestEstimates(None, (), lambda item, est, profile: published.append(
        (item, est["x"])), every_s=0.1)
    slowest = 0.0
    for k in range(40):  # a window every 5 ms, as the mock records them
        began = time.perf_counter()
        estimates.offer(k, k)
        slowest = max(slowest, time.perf_counter() - began)
        time.sleep(0.005)
    estimates.wait(5.0)
    assert slowest < 0.02  # the recording went on: an offer never waits for an estimate
    assert published[-1] == (39, 39.0)  # the last window is always estimated, and shown
    assert 2 <= len(child.asked) <= 6  # about one per 0.1 s, not one per window
    assert [item for item, _ in published] == sorted({item for item, _ in published})
