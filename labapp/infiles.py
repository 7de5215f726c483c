"""Input files read within bounds: a set-up or calibration file named as a device file
(/dev/zero) or an endless stream is refused once it holds more than any real one could,
instead of being read until the memory runs out."""

from __future__ import annotations

from pathlib import Path

MAX_TEXT_BYTES = 8 << 20  # 8 MiB: a set-up of 100,000 grid points is about 5 MiB


def read_bounded(path: Path, limit: int = MAX_TEXT_BYTES) -> bytes | None:
    """The bytes of path, or None when it holds more than `limit` (reading stops there).
    OSError (a missing file, a folder) is the caller's to word."""
    with open(path, "rb") as fh:
        data = fh.read(limit + 1)
    return None if len(data) > limit else data


def too_large(what: str, limit: int = MAX_TEXT_BYTES) -> str:
    """The reason a file read_bounded refused is not allowed, for the caller's sentence."""
    return (f"{what} is not allowed: it holds more than {limit >> 20} MiB, more than any "
            "such file (is it a device or a stream?)")
