"""Which driver recorded a session, so simulated data is never mistaken for a measurement."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

DRIVERS = {"mock": "recorded with the mock DAQ (simulated room)",
           "nidaq": "recorded with an NI USB-6212", "import": "imported from a bundle"}


@dataclass(frozen=True)
class Provenance:
    driver: str  # "mock", "nidaq" or "import"
    simulated: bool | None  # None: an import that does not say

    def as_meta(self) -> dict[str, Any]:
        return {"driver": self.driver, "simulated": self.simulated}

    @property
    def label(self) -> str:
        """One phrase for tables, titles and banners: SIMULATED stands out in any of them."""
        kind = {True: "SIMULATED", False: "measured", None: "origin unknown"}[self.simulated]
        return f"{kind}: {DRIVERS.get(self.driver, f'recorded with {self.driver}')}"


def recorded_with(kind: str) -> Provenance:
    """What a recording with the set-up's device kind will be."""
    return Provenance(kind, kind == "mock")


def provenance(meta: dict[str, Any]) -> Provenance:
    """A session's provenance from its metadata; sessions written before labapp stored it
    are read from their set-up's device kind (an import then says 'origin unknown')."""
    stored = meta.get("recorded_with")
    if isinstance(stored, dict) and "driver" in stored:
        return Provenance(str(stored["driver"]), stored.get("simulated"))
    if "origin" in meta:
        return Provenance("import", None)
    kind = meta.get("setup", {}).get("device", {}).get("kind", "mock")
    return recorded_with(str(kind))
