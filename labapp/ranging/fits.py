"""The fits of one batch of windows, shared by the estimators run on it (passed in, not kept).

Window locators are pure functions of the window, and some compute the same fit: `adaptive`
runs the dechirp-pencil or the multipath fit with their default parameters, and multipath
parameter sets that differ only in first_path_fraction fit the same echoes. estimate_distances
makes one FitCache per batch of windows and hands it to every locator, so each such fit is
computed once per batch; it is dropped with the batch. No fit is kept on the compressor or in
a module, so a call's result and its run time depend on that call alone.
"""

from __future__ import annotations

from collections.abc import Callable, Hashable, Sequence
from typing import TypeVar, cast

import numpy as np

T = TypeVar("T")


class FitCache:
    """Fits by (kind, window content, parameters), for the windows of one batch."""

    def __init__(self) -> None:
        self._fits: dict[tuple[str, bytes, Hashable], object] = {}

    def get(self, kind: str, windows: np.ndarray, key: Hashable,
            compute: Callable[[np.ndarray], Sequence[T]]) -> list[T]:
        """The `kind` fit of each window (n, n_rx) with parameters `key`: those not yet
        computed (each distinct window once) by one call compute(their windows), which
        returns one fit per window, so a locator fits a batch of windows together."""
        entries = [(kind, w.tobytes(), key) for w in windows]
        todo = {e: i for i, e in enumerate(entries) if e not in self._fits}
        if todo:
            rows = list(todo.values())
            self._fits.update(zip(todo, compute(windows[rows]), strict=True))
        return [cast(T, self._fits[e]) for e in entries]

    def __len__(self) -> int:
        return len(self._fits)
