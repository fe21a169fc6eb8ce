"""Can the raw-sample log take a tilt? Write access and room, checked before a tilt starts (station.safety's
interlocks): a log that fails in mid-tilt is a trip, one that is known to be short is a refused tilt; a failed log
is reopened once ``log_not_writable`` finds it writable again."""

from __future__ import annotations

import os
import shutil
from pathlib import Path
from typing import Any

# Room a tilt needs: ~50 s of samples at 100 Hz is ~5,000 rows, about 1 MB with the indexes; eight times that.
TILT_LOG_BYTES = 8 * 1024 * 1024


def log_not_ready(engine: Any, need_bytes: int = TILT_LOG_BYTES) -> str | None:
    """Why the SQLite log behind ``engine`` could not take ``need_bytes`` more (plain words), or None.

    Checks the file's and its directory's write access, the free space of its file system and SQLite's own
    page limit (``PRAGMA max_page_count``). Other databases: None (the server reports its own errors)."""
    url = engine.url
    if url.get_backend_name() != "sqlite" or url.database in (None, "", ":memory:"):
        return None
    path = Path(url.database)
    folder = path.parent if str(path.parent) else Path(".")
    if path.exists() and not os.access(path, os.W_OK):
        return f"the log file {path} is not writable: fix its permissions"
    if not os.access(folder, os.W_OK):
        return f"the log folder {folder} is not writable (SQLite needs it for its journal): fix its permissions"
    free = shutil.disk_usage(folder).free
    if free < need_bytes:
        return f"only {free / 1e6:.1f} MB free for the log in {folder} (a tilt needs {need_bytes / 1e6:.0f} MB)"
    with engine.connect() as conn:
        size = int(conn.exec_driver_sql("PRAGMA page_size").scalar() or 4096)
        count = int(conn.exec_driver_sql("PRAGMA page_count").scalar() or 0)
        most = int(conn.exec_driver_sql("PRAGMA max_page_count").scalar() or 0)
        spare = int(conn.exec_driver_sql("PRAGMA freelist_count").scalar() or 0)
    room = (most - count + spare) * size
    if room < need_bytes:
        return f"the log is nearly at its size limit ({room / 1e6:.1f} MB left, a tilt needs {need_bytes / 1e6:.0f} MB)"
    return None


def log_not_writable(engine: Any, need_bytes: int = TILT_LOG_BYTES) -> str | None:
    """``log_not_ready`` and, on SQLite, whether the write lock can be taken now (another process holding the
    database waits out the connection's busy timeout): the check before a failed log is reopened."""
    why = log_not_ready(engine, need_bytes)
    if why is not None or engine.url.get_backend_name() != "sqlite":
        return why
    try:
        with engine.connect() as conn:
            conn.exec_driver_sql("BEGIN IMMEDIATE")
            conn.exec_driver_sql("ROLLBACK")
    except Exception as exc:  # noqa: BLE001 - any failure to take the lock is the reason
        text = str(getattr(exc, "orig", None) or exc).splitlines()[0]
        return f"the log cannot be written yet ({text}): release the database (another program holds it)"
    return None
