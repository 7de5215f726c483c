"""What happened at each grid point of a session: its windows, skips and redos (the Run
tab's point list and `labapp info` say the same)."""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, replace
from typing import Any

from labapp.session.store import SessionStore


@dataclass(frozen=True)
class PointState:
    index: int  # the grid's (0-based; shown from 1)
    windows: int  # current windows (a redo's earlier ones are superseded)
    expected: int  # repetitions x speakers
    skips: int = 0
    redos: int = 0

    @property
    def state(self) -> str:
        if self.windows >= self.expected:
            return "captured"
        if self.skips:
            return "skipped"
        return "partial" if self.windows else "pending"

    def text(self) -> str:
        """'captured 2/2', 'skipped 0/2', 'partial 1/2, redone 1x', 'pending 0/2'."""
        text = f"{self.state} {self.windows}/{self.expected}"
        return text + (f", redone {self.redos}x" if self.redos else "")

    def captured(self) -> PointState:
        return replace(self, windows=self.windows + 1)

    def skipped(self) -> PointState:
        return replace(self, skips=self.skips + 1)

    def redone(self) -> PointState:
        """Taken again from the start: its windows so far are superseded."""
        return replace(self, windows=0, redos=self.redos + 1)


def stored_windows_per_point(setup: dict[str, Any]) -> int:
    """Repetitions x speakers of a stored set-up (the session's 'setup' metadata)."""
    repetitions = int(setup.get("session", {}).get("repetitions", 1))
    return repetitions * (1 + len(setup.get("extra_speakers", ())))


def point_states(store: SessionStore, expected: int) -> list[PointState]:
    """Every point of the session, in the grid's order."""
    windows = Counter(point for point, _, _ in store.done_by_speaker())
    events = store.events()
    skips = Counter(int(detail) for _, kind, detail in events if kind == "skip")
    redos = Counter(int(detail) for _, kind, detail in events if kind == "redo")
    return [PointState(p.idx, windows[p.idx], expected, skips[p.idx], redos[p.idx])
            for p in store.points()]


def _ranges(numbers: list[int]) -> str:
    """[0, 1, 2, 4, 6, 7] -> '0-2, 4, 6-7'."""
    runs: list[list[int]] = []
    for n in numbers:
        if runs and n == runs[-1][-1] + 1:
            runs[-1].append(n)
        else:
            runs.append([n])
    return ", ".join(str(r[0]) if len(r) == 1 else f"{r[0]}-{r[-1]}" for r in runs)


def states_summary(states: list[PointState]) -> str:
    """The points by state, by grid index as the command line and the tables number them
    (--points, the CSVs' `point`; the GUI's "Point N" is index N - 1): 'captured 0-4, 6;
    skipped 5; pending 7-8; redone 2 (1x)'."""
    parts = []
    for state in ("captured", "partial", "skipped", "pending"):
        numbers = [st.index for st in states if st.state == state]
        if numbers:
            parts.append(f"{state} {_ranges(numbers)}")
    redone = [f"{st.index} ({st.redos}x)" for st in states if st.redos]
    if redone:
        parts.append(f"redone {', '.join(redone)}")
    return "; ".join(parts) or "no points"
