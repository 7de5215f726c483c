"""Sessions: the crash-safe SQLite store, and import/export of recordings."""

from labapp.session.store import Captures, SessionError, SessionStore, Status

__all__ = ["Captures", "SessionError", "SessionStore", "Status"]
