"""Output folders a command writes its tables and figures into, checked before the work."""

from __future__ import annotations

import tempfile
from pathlib import Path

from labapp.errors import UserError


def writable_folder(out: Path, what: str = "--out") -> None:
    """Make the tables' and figures' folder (`what`, as the user named it), before any work:
    one that cannot be made or written fails now, in one sentence, not after the replay."""
    folder = Path(out)
    while not folder.exists() and folder != folder.parent:  # the part that exists already
        folder = folder.parent
    if not folder.is_dir():
        raise UserError(f"{what} {out} is not allowed: {folder} is an existing file; "
                        "give a folder (new or existing) for the tables and figures.")
    try:
        Path(out).mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"{what} {out} cannot be made ({exc.strerror or exc}).") from None
    try:
        with tempfile.TemporaryFile(dir=out):
            pass
    except OSError as exc:
        raise UserError(f"{what} {out} is not allowed: no file can be written in it "
                        f"({exc.strerror or exc}); give a folder you can write to.") from None
