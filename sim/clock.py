"""The simulated deck's data time, and the gate that keeps it from running ahead of the station.

Pacing: wall-paced (training, ``station sim-deck``: the physics steps at most ``time_scale`` x the wall clock) or
virtual (tests, headless runs: as fast as the host allows). Either way, before every quantum the physics waits at
a **gate** until the station has caught up with everything the deck has done so far:

- every CAN frame the deck sent has been received *and handled* by the station's CANopen network (and every
  frame the station sent has been handled by the simulated devices);
- every byte the simulated indicator wrote has been read and decoded by the station's load-cell reader
  (bytes sent minus bytes consumed, wired by the station's hardware factory);
- every thread that keeps time on this clock (a *participant*: the drivers' watchdogs, the station's guard
  ticker) has woken at its due time and gone back to sleep, and every other sleeper has woken at its due time;
- no *hold* is open (a station command queued but not yet taken by its command thread).

So a busy host only makes a run take longer (or, wall-paced, makes data time fall behind the wall clock): no
frame ever looks late in data time, and no watchdog of either side fires because the host starved a thread.
A consumer that consumes nothing for ``ABSENT_AFTER_WALL_S`` of host time (nobody reads the port, a test's extra
bus) is no longer waited for until it consumes again, so a deck with no station attached still runs.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

import can
from can.interfaces.virtual import VirtualBus

logger = logging.getLogger(__name__)

ABSENT_AFTER_WALL_S = 5.0  # host s without progress after which a consumer or thread is treated as absent
DUE_EPS_S = 1e-9  # a wake-up this close is due: the physics and the sleepers must agree on it (float sums)


@dataclass
class _Waiter:
    """A thread on the gate's books: asleep until ``wake_s``, or (a participant) awake and at work."""

    name: str
    participant: bool
    wake_s: float
    sleeping: bool = True
    due_wall: float | None = None  # host time the gate first found it due (or at work)
    absent: bool = False
    event: threading.Event = field(default_factory=threading.Event)  # set by the physics when it is due


@dataclass
class _Consumer:
    """Something the station must consume before data time moves on; ``pending()`` -> units not yet consumed."""

    name: str
    pending: Callable[[], int]
    last_pending: int = 0
    stuck_since_wall: float | None = None
    absent: bool = False

    def blocking(self, now_wall: float) -> bool:
        try:
            n = self.pending()
        except Exception:  # noqa: BLE001 - a consumer that cannot say is not waited for
            return False
        if n <= 0:
            self.last_pending, self.stuck_since_wall, self.absent = 0, None, False
            return False
        if self.stuck_since_wall is None or n < self.last_pending:  # first seen, or it consumed something
            if self.absent:
                logger.info("simulated clock: %s consumes again", self.name)
            self.absent = False
            self.stuck_since_wall = now_wall
        self.last_pending = n
        if not self.absent and now_wall - self.stuck_since_wall > ABSENT_AFTER_WALL_S:
            self.absent = True
            logger.warning(
                "simulated clock: %s consumed nothing for %.0f s of host time: no longer waited for",
                self.name,
                ABSENT_AFTER_WALL_S,
            )
        return not self.absent


class GatedVirtualBus(VirtualBus):  # type: ignore[misc]
    """A python-can virtual bus that counts the frames its reader took off the queue (for the gate)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.taken = 0
        self.handled = 0

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        msg, filtered = super()._recv_internal(timeout)
        if msg:  # as can.Notifier tests it: a frame without data is falsy and never reaches a listener
            self.taken += 1
        return msg, filtered

    def pending(self) -> int:
        """Frames queued or taken but not yet handled by every listener; 0 once the bus is shut down."""
        if not getattr(self, "_open", True):
            return 0
        return self.queue.qsize() + self.taken - self.handled


class HandledCounter(can.Listener):  # type: ignore[misc]
    """Added last to a notifier: each call means every listener before it has handled that frame; ``poke`` is
    called when the bus has nothing left to handle."""

    def __init__(self, bus: GatedVirtualBus, poke: Callable[[], None]) -> None:
        self.bus = bus
        self.poke = poke

    def on_message_received(self, msg: can.Message) -> None:
        bus = self.bus
        bus.handled += 1
        if bus.handled >= bus.taken and bus.queue.empty():
            self.poke()


class SimClock:
    """Data time of a simulated deck (``now_s``), with ``sleep_s`` in data time; virtual or wall-paced."""

    gated = True  # the deck waits for the station: timekeeping threads should sleep on this clock (inspection)

    def __init__(self, world_time: Callable[[], float], time_scale: float) -> None:
        self._world_time = world_time
        self.time_scale = time_scale
        self.died_wall_s: float | None = None  # host time the physics died: data time then runs on with the wall
        self.running = False  # the physics thread is stepping (sleeps wait for it)
        self._lock = threading.Lock()
        self._poked = threading.Event()  # something the gate waits for may have changed
        self._waiters: dict[int, _Waiter] = {}
        self._consumers: dict[str, _Consumer] = {}
        self._holds = 0

    # ---- time -------------------------------------------------------------------------------------------------
    def now_s(self) -> float:
        died = self.died_wall_s
        if died is not None:  # a dead physics thread freezes data time: let it run on so every watchdog fires
            return self._world_time() + (time.monotonic() - died) * self.time_scale
        return self._world_time()

    def sleep_s(self, dt_s: float) -> None:
        """Wait ``dt_s`` of data time; the physics does not pass the wake-up before this thread has run."""
        if not (self.running and self.died_wall_s is None):
            time.sleep(max(0.0002, dt_s / self.time_scale))
            return
        me = threading.get_ident()
        wake = self._world_time() + max(0.0, dt_s)
        with self._lock:
            w = self._waiters.get(me)
            if w is None:
                w = self._waiters[me] = _Waiter(threading.current_thread().name, False, wake)
            w.wake_s, w.sleeping, w.due_wall, w.absent = wake, True, None, False
            w.event.clear()
        self._poked.set()
        while self._world_time() < wake - DUE_EPS_S and self.running and self.died_wall_s is None:
            w.event.wait(0.05)
            w.event.clear()
        with self._lock:
            if w.participant:
                w.sleeping, w.due_wall = False, None
            else:
                self._waiters.pop(me, None)
        self._poked.set()

    @contextmanager
    def participant(self) -> Iterator[None]:
        """While in this block the calling thread keeps time on this clock: between two ``sleep_s`` calls the
        physics waits for it, so its periodic work happens at its data time however busy the host."""
        me = threading.get_ident()
        with self._lock:
            self._waiters[me] = _Waiter(threading.current_thread().name, True, self._world_time(), sleeping=False)
        try:
            yield
        finally:
            with self._lock:
                self._waiters.pop(me, None)
            self._poked.set()

    # ---- what the station must consume ---------------------------------------------------------------------------
    def watch(self, name: str, pending: Callable[[], int]) -> None:
        """The physics waits while ``pending()`` > 0 (units sent to the station and not yet consumed); the consumer
        should ``poke()`` when it consumed something."""
        with self._lock:
            self._consumers[name] = _Consumer(name, pending)

    def unwatch(self, name: str) -> None:
        with self._lock:
            self._consumers.pop(name, None)
        self._poked.set()

    def poke(self) -> None:
        """A consumer made progress: the gate looks again at once."""
        self._poked.set()

    def hold(self) -> Callable[[], None]:
        """Hold data time until the returned release is called (once; later calls do nothing)."""
        with self._lock:
            self._holds += 1
        done = [False]

        def release() -> None:
            with self._lock:
                if done[0]:
                    return
                done[0] = True
                self._holds -= 1
            self._poked.set()

        return release

    # ---- the physics thread's side ---------------------------------------------------------------------------------
    def horizon_s(self, now_s: float) -> float:
        """How far the physics may step from ``now_s``: the earliest due sleeper, or ``now_s`` itself when something
        is still to be consumed or a participant is at work."""
        wall = time.monotonic()
        with self._lock:
            if self._holds > 0:
                return now_s
            for c in self._consumers.values():
                if c.blocking(wall):
                    return now_s
            limit = float("inf")
            for w in self._waiters.values():
                if w.absent:
                    continue
                if w.sleeping and w.wake_s - DUE_EPS_S > now_s:
                    w.due_wall = None
                    limit = min(limit, w.wake_s)
                    continue
                if w.due_wall is None:
                    w.due_wall = wall
                elif wall - w.due_wall > ABSENT_AFTER_WALL_S:
                    w.absent = True
                    logger.warning(
                        "simulated clock: thread %s did not get on for %.0f s of host time: no longer waited for",
                        w.name,
                        ABSENT_AFTER_WALL_S,
                    )
                    continue
                limit = now_s
            return limit

    def wait_consumed(self, names: tuple[str, ...]) -> None:
        """Hold the physics until the consumers ``names`` have consumed everything (or are absent): the station
        then handles what one device sent before it receives the next device's data (a fixed order)."""
        while self.running and self.died_wall_s is None:
            wall = time.monotonic()
            with self._lock:
                busy = any(c.blocking(wall) for n, c in self._consumers.items() if n in names)
            if not busy:
                return
            self.wait_for_station()

    def advanced(self) -> None:
        """The physics stepped: wake the sleepers that are due (only those)."""
        now = self._world_time()
        with self._lock:
            due = [w.event for w in self._waiters.values() if w.sleeping and w.wake_s - DUE_EPS_S <= now]
        for e in due:
            e.set()

    def wait_for_station(self, timeout_wall_s: float = 0.002) -> None:
        """The gate is closed: wait until a consumer, a sleeper or a hold changes something (or a moment)."""
        self._poked.wait(timeout_wall_s)
        self._poked.clear()

    def stopped(self) -> None:
        """The physics stopped: every sleeper falls back to the wall clock."""
        self.running = False
        with self._lock:
            events = [w.event for w in self._waiters.values()]
        for e in events:
            e.set()
        self._poked.set()
