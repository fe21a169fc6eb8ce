"""The inspection's watchdog ticker: a thread that runs the slow checks that cannot wait for a sample (the
data-age watchdogs, the drivers' health), and ``DeviceEvents``, what those checks have told of the devices so
far, so that every change of a device's health and every failed deck command leaves one event. Times s."""

from __future__ import annotations

import logging
import math
import threading
from collections.abc import Callable, Mapping, Sequence
from typing import Any

from drivers.canopen_common import timekeeping

from .ports import DeviceHealth

log = logging.getLogger(__name__)

DEVICE_ERROR_EVENT_S = 1.0  # data s: a device's errors (that leave it healthy) are logged at most this often
STARTUP_GRACE_S = 0.5  # data s after the first watchdog tick in which a device that is not up yet is not an event


class DeviceEvents:
    """The device events told so far: ``check`` tells (through ``event(kind, text)``) the deck commands that
    failed since the last check, each device whose health changed, and the errors a healthy device reported (at
    most once per DEVICE_ERROR_EVENT_S per device, with their count)."""

    def __init__(self, event: Callable[[str, str], None]) -> None:
        self.event = event
        self.command_errors_told = 0  # of the deck's command_errors
        self.healthy: dict[str, bool] = {}  # device name -> healthy when last told
        self.errors_told: dict[str, tuple[int, float]] = {}  # device name -> (its error count, time) when told
        self.since_s: float | None = None  # the first check's time

    def check(
        self, health: Mapping[str, DeviceHealth], command_errors: Sequence[str], clock: Callable[[], float]
    ) -> None:
        """Tell what is new in ``health`` and ``command_errors``; ``clock``: the station's (s), read once the
        failed commands are told."""
        for text in list(command_errors[self.command_errors_told :]):
            self.event("fault", f"deck command failed: {text}")
            self.command_errors_told += 1
        seen, counted = self.healthy, self.errors_told
        now_s = clock()
        if self.since_s is None:
            self.since_s = now_s
        for name, h in health.items():
            if name not in seen and not h.ok and now_s - self.since_s < STARTUP_GRACE_S:
                continue  # not up yet: its first heartbeat may still be on the way (no event for that)
            if seen.get(name, True) != h.ok:
                self.event("device", f"{name}: {h.message or 'not healthy'}" if not h.ok else f"{name}: healthy again")
            seen[name] = h.ok
            # a device error that leaves the device healthy (an angle jump, a CRC error) is logged too, at most
            # once a second per device, with how many came since the last event
            n0, t0 = counted.setdefault(name, (h.errors, -math.inf))
            if h.errors > n0 and h.ok and now_s - t0 >= DEVICE_ERROR_EVENT_S:
                self.event("device", f"{name}: {h.errors - n0} new error(s): {h.message or 'see the device screen'}")
                counted[name] = (h.errors, now_s)


class Ticker:
    """Calls ``tick()`` every period on a thread of its own: of data time on a simulated deck's gated clock
    (``timebase.gated``: the deck waits for each tick), of host time otherwise. A tick that fails is logged and
    the next one runs. Stopped once, it stays stopped."""

    def __init__(self, tick: Callable[[], None]) -> None:
        self._tick = tick
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()

    def start(self, period_s: float, timebase: Any = None) -> None:
        """Start ticking every ``period_s`` (s) unless the thread runs already; ``timebase``: the deck's clock
        (drivers.canopen_common.Clock: ``gated``, ``sleep_s``), None for host time."""
        if self._thread is None:
            self._thread = threading.Thread(target=self._loop, args=(period_s, timebase), daemon=True)
            self._thread.start()

    def stop(self, timeout_s: float = 2.0) -> None:
        """Stop ticking; wait up to ``timeout_s`` (host s) for the thread."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout_s)
            self._thread = None

    def _loop(self, period_s: float, timebase: Any) -> None:
        if timebase is not None and getattr(timebase, "gated", False):
            # a simulated deck's clock: tick every period of data time, and the deck waits for each tick
            with timekeeping(timebase):
                while not self._stop.is_set():
                    timebase.sleep_s(period_s)
                    if not self._stop.is_set():
                        self._tick_safely()
            return
        while not self._stop.wait(period_s):
            self._tick_safely()

    def _tick_safely(self) -> None:
        try:
            self._tick()
        except Exception:  # noqa: BLE001 - the watchdog must keep running
            log.exception("watchdog tick failed")
