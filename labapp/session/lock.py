"""The recorder's lock: "is anyone recording this session?" answered by the operating system.

A pid and a host name outlive their process (a killed recorder, a reused pid, a renamed
machine); an OS file lock does not: the kernel drops it the moment its process dies, however
it dies. The lock lives in ``S.labapp.lock`` beside the session, exists only while a recorder
holds it (or after one was killed, until the next recorder takes it over), and is removed when
the recorder closes the session, so a finished session is one file.
"""

from __future__ import annotations

import os
import sys
from contextlib import suppress
from pathlib import Path

if sys.platform == "win32":
    import msvcrt

    def _try_lock(fd: int) -> bool:
        try:
            msvcrt.locking(fd, msvcrt.LK_NBLCK, 1)
        except OSError:
            return False
        return True

    def _unlock(fd: int) -> None:
        with suppress(OSError):
            msvcrt.locking(fd, msvcrt.LK_UNLCK, 1)
else:
    import fcntl

    def _try_lock(fd: int) -> bool:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            return False
        return True

    def _unlock(fd: int) -> None:
        fcntl.flock(fd, fcntl.LOCK_UN)


def lock_path(session: Path) -> Path:
    return Path(f"{session}.lock")


class RecorderLock:
    """Held by the one process that records a session; `acquire` never waits."""

    def __init__(self, session: Path) -> None:
        self.path = lock_path(session)
        self.fd: int | None = None

    def acquire(self) -> bool:
        """True when this process now holds the lock, False when another process does."""
        while True:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            if not _try_lock(fd):
                os.close(fd)
                return False
            # the holder before us may have removed the file between our open and our lock:
            # then we hold a lock on a name nobody else can find, so take the new file instead
            with suppress(FileNotFoundError):
                if os.fstat(fd).st_ino == os.stat(self.path).st_ino:
                    self.fd = fd
                    return True
            _unlock(fd)
            os.close(fd)

    def release(self) -> None:
        """Remove the lock file, then drop the lock (in that order, so no one takes a lock on
        a file that is about to disappear without noticing: see `acquire`)."""
        if self.fd is None:
            return
        with suppress(OSError):
            os.unlink(self.path)  # POSIX; Windows refuses while the file is open
        _unlock(self.fd)
        os.close(self.fd)
        self.fd = None
        if sys.platform == "win32":
            with suppress(OSError):
                os.unlink(self.path)


def is_held(session: Path) -> bool:
    """Whether some live process holds the session's recorder lock (never creates the file)."""
    try:
        fd = os.open(lock_path(session), os.O_RDONLY)
    except OSError:
        return False
    try:
        if not _try_lock(fd):
            return True
        _unlock(fd)
        return False
    finally:
        os.close(fd)
