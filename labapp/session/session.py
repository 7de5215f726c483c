"""A session as a whole: created (the set-up, its points, where it came from) and loaded
(everything replay, export and the GUI need) in one place, below every command that uses it."""

from __future__ import annotations

import platform
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

import labapp
from labapp.geometry import true_distances
from labapp.session.provenance import Provenance, provenance, recorded_with
from labapp.session.store import CAPTURE_CHUNK, Captures, PointRow, SessionStore, Status
from labapp.setup import SessionSetup, setup_from_dict


@dataclass
class Session:
    name: str
    path: Path
    setup: SessionSetup
    status: Status
    points: pd.DataFrame
    logs: dict[str, list[dict[str, Any]]]
    provenance: Provenance
    count: int  # current captures
    _captures: Captures | None = field(default=None, repr=False)

    @property
    def title(self) -> str:
        """The session's name for figure titles and tables: simulated data say so wherever
        they are shown, so a mock session is never published as a measurement."""
        return f"{self.name} (SIMULATED)" if self.provenance.simulated else self.name

    @property
    def captures(self) -> Captures:
        """Every current window in memory (read on first use if load did not read them)."""
        if self._captures is None:
            with SessionStore.open(self.path) as store:
                self._captures = store.captures()
        return self._captures

    def iter_captures(self, chunk: int = CAPTURE_CHUNK) -> Iterator[Captures]:
        """The current windows `chunk` at a time: sliced from memory if they were read,
        else streamed from the file (a session of any size in bounded memory)."""
        if self._captures is None:
            with SessionStore.open(self.path) as store:
                yield from store.iter_captures(chunk)
            return
        cap = self._captures
        for start in range(0, len(cap.ids), chunk):
            yield Captures(*(getattr(cap, f.name)[start:start + chunk] for f in fields(cap)))

    def point_captures(self, point: int) -> Captures:
        """One point's current windows: from memory if they were read, else from the file
        (so looking at one point of a large session does not read all of it)."""
        if self._captures is not None:
            cap = self._captures
            rows = np.flatnonzero(cap.point_idx == point)
            return Captures(*(getattr(cap, f.name)[rows] for f in fields(cap)))
        with SessionStore.open(self.path) as store:
            return store.point_captures(point)

    @classmethod
    def load(cls, path: Path, windows: bool = True) -> Session:
        """Everything a session holds; windows=False leaves its windows in the file, for
        iter_captures to stream (replay) or `captures` to read when first asked."""
        with SessionStore.open(path) as store:
            points = pd.DataFrame(store.points(),
                                  columns=["point", "x", "y", "z", "true_distance_m", "label"])
            return cls(Path(path).stem, Path(path), setup_from_dict(store.meta("setup")),
                       store.status(), points.set_index("point"),
                       {kind: store.logs(kind) for kind in ("rt60", "power")},
                       provenance(store.all_meta()), store.count(),
                       store.captures() if windows else None)


def session_meta(setup: SessionSetup) -> dict[str, Any]:
    import scipy

    return {
        "setup": setup.to_dict(),
        "recorded_with": recorded_with(setup.device.kind).as_meta(),
        "software": {"labapp": labapp.__version__, "python": platform.python_version(),
                     "numpy": np.__version__, "scipy": scipy.__version__},
        "host": platform.node(), "created_at": time.time(),
    }


def create_session(setup: SessionSetup, out: Path,
                   fill: Callable[[SessionStore], None] | None = None) -> SessionStore:
    """A new session of the set-up, created whole (see SessionStore.create)."""
    truth = true_distances(setup.grid, setup.speaker)
    points = [PointRow(p.index, p.x, p.y, p.z, float(d), p.label)
              for p, d in zip(setup.grid.points, truth, strict=True)]
    return SessionStore.create(out, session_meta(setup), points, fill)
