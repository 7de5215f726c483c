"""Output files written whole or not at all, and output folders checked before the work.

A file is written under a temporary name beside it and given its own only once complete; a
write that fails (a full or read-only disk, a stop) removes what it had written, and an
OSError becomes one sentence naming the file. Where a command makes new files only (an
export, a calibration, a sweep), an existing file is refused, never overwritten.
"""

from __future__ import annotations

import errno
import os
import re
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager, suppress
from pathlib import Path
from typing import TYPE_CHECKING, Any

from labapp.errors import UserError

if TYPE_CHECKING:
    import pandas as pd

_ADVICE = {errno.ENOSPC: "make room on its disk or choose another folder",
           errno.EDQUOT: "make room within your quota or choose another folder",
           errno.EROFS: "choose a folder on a disk that is not read-only",
           errno.EACCES: "choose a folder you can write to",
           errno.EPERM: "choose a folder you can write to"}


def refuse_existing(path: Path, option: str = "--out") -> None:
    """`option` must name a new file, in a folder that exists or can be made."""
    path = Path(path)
    if path.exists():
        raise UserError(f"{path} already exists: choose another {option} (nothing is "
                        "overwritten).")
    folder = path.parent
    while not folder.exists() and folder != folder.parent:  # the part that exists already
        folder = folder.parent
    if not folder.is_dir():
        raise UserError(f"{option} {path} is not allowed: {folder} is an existing file, not "
                        "a folder.")


def new_file(path: Path, option: str = "--out") -> Path:
    """A new file's path (refuse_existing), its folder made if missing (as record's is)."""
    path = Path(path)
    refuse_existing(path, option)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"{option} {path} is not allowed: its folder {path.parent} cannot be "
                        f"made ({exc.strerror or exc}).") from None
    return path


def write_error(path: Path, exc: OSError, option: str = "") -> UserError:
    """The sentence for a file that could not be written (option: the one that named it)."""
    code = exc.errno
    if code is None:  # HDF5 puts the errno inside its text, several lines of it
        found = re.search(r"errno = (\d+)", str(exc))
        code = int(found.group(1)) if found else None
    reason = os.strerror(code) if code else (exc.strerror or str(exc).splitlines()[0])
    named = f"{option} {path}" if option else str(path)
    return UserError(f"{named} cannot be written ({reason}); nothing half-written is left: "
                     f"{_ADVICE.get(code or 0, 'choose another file')}.")


def partial_path(path: Path) -> Path:
    """The temporary name a file is written under (hidden, beside it)."""
    return path.with_name(f".{path.name}.partial")


@contextmanager
def written(path: Path, option: str = "", new: bool = False) -> Iterator[Path]:
    """The temporary path to write `path` through: renamed to `path` when the block ends
    (new=True: never over an existing file), removed when it fails; an OSError is one
    sentence (write_error)."""
    path = Path(path)
    partial = partial_path(path)
    try:
        with suppress(FileNotFoundError):
            partial.unlink()  # left by a write that was killed
        yield partial
        if new:
            try:
                os.link(partial, path)  # atomic, and fails rather than overwrite
            except FileExistsError:
                raise UserError(f"{path} already exists: choose another {option} (nothing "
                                "is overwritten).") from None
            except OSError as exc:  # a file system without hard links (FAT): rename, checked
                if exc.errno not in (errno.EPERM, errno.EOPNOTSUPP, errno.EXDEV, errno.EMLINK):
                    raise
                if path.exists():
                    raise UserError(f"{path} already exists: choose another {option} "
                                    "(nothing is overwritten).") from None
                os.replace(partial, path)
        else:
            os.replace(partial, path)
    except OSError as exc:
        raise write_error(path, exc, option) from None
    finally:
        with suppress(OSError):
            partial.unlink()


def write_csv(table: pd.DataFrame, path: Path, **options: Any) -> Path:
    """table.to_csv(path, **options), written whole or not at all (written)."""
    with written(path) as partial:
        table.to_csv(partial, **options)
    return path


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
