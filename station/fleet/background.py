"""The console's background upload: ``Syncer.run`` on a thread of its own (docs/fleet.md).

The inspection never waits for it: the thread only reads the log and writes the outbox in short transactions,
and a slow or absent office only delays the next round. ``status()`` is what the Deck screen shows (no I/O);
``close()`` stops the loop, waiting a bounded time for a round in progress (a hung connection is abandoned
with its daemon thread: the records it carried stay pending and go with the next start).
"""

from __future__ import annotations

import logging
import threading

from .sync import DEFAULT_INTERVAL_S, Syncer, SyncStatus

log = logging.getLogger(__name__)

CLOSE_WAIT_S = 15.0  # longer than the office connect timeout (10 s), so a normal round ends first


class BackgroundSync:
    """Upload the station's sealed records every ``interval_s`` (s) while the station runs."""

    def __init__(self, syncer: Syncer, interval_s: float = DEFAULT_INTERVAL_S):
        self.syncer = syncer
        self.interval_s = float(interval_s)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self) -> BackgroundSync:
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name="fleet-sync", daemon=True)
            self._thread.start()
        return self

    def _run(self) -> None:
        try:
            self.syncer.run(self._stop, self.interval_s)
        except Exception:  # noqa: BLE001 - the upload must never take the station down; the status says it stopped
            log.exception("the background upload stopped")

    def status(self) -> SyncStatus:
        return self.syncer.status()

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def close(self) -> None:
        self._stop.set()
        t = self._thread
        if t is not None:
            t.join(CLOSE_WAIT_S)
            if t.is_alive():
                log.warning("the background upload did not stop within %.0f s: left behind", CLOSE_WAIT_S)
                return  # its engines are in use: let the process end close them
        self.syncer.close()
