"""The fits of one batch of windows, shared by the estimators run on it (passed in, not kept).

Window locators are pure functions of the window, and some compute the same fit: `adaptive`
runs the dechirp-pencil or the multipath fit with their default parameters, and multipath
parameter sets that differ only in first_path_fraction fit the same echoes. estimate_distances
makes one FitCache per batch of windows and hands it to every locator, so each such fit is
computed once per batch; it is dropped with the batch. No fit is kept on the compressor or in
a module, so a call's result and its run time depend on that call alone.
"""

from __future__ import annotations

from collections.abc import Callable, Hashable
from typing import TypeVar, cast

import numpy as np

T = TypeVar("T")


class FitCache:
    """Fits by (kind, window content, parameters), for the windows of one batch."""

    def __init__(self) -> None:
        self._fits: dict[tuple[str, bytes, Hashable], object] = {}

    def get(self, kind: str, window: np.ndarray, key: Hashable, compute: Callable[[], T]) -> T:
        """The `kind` fit of this window with parameters `key`, computed on the first request."""
        entry = (kind, window.tobytes(), key)
        if entry not in self._fits:
            self._fits[entry] = compute()
        return cast(T, self._fits[entry])

    def __len__(self) -> int:
        return len(self._fits)
