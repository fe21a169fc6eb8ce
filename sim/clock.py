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
- no *hold* is open (a station command queued and not yet done by its command thread).

So a busy host only makes a run take longer (or, wall-paced, makes data time fall behind the wall clock): no
frame ever looks late in data time, and no watchdog of either side fires because the host starved a thread.
A consumer that consumes nothing for ``VIRTUAL_ABSENT_AFTER_WALL_S`` of host time (``ABSENT_AFTER_WALL_S``
wall-paced; nobody reads the port) is no longer waited for until it consumes again, so a deck with no station
attached still runs; a hold kept for ``HOLD_LAPSE_WALL_S`` lapses (its command waits for something only data time
brings).

In virtual time the physics steps as discrete events (sim/deck.py): steps run back to back while nothing is due,
and a participant starts on the ``ALIGN_S`` grid, so the periodic threads wake at the same steps as the devices'
frames (one gate round per 10 ms instead of one per thread); a thread due at a step wakes once the station has
handled that step's frames (``wait_settled``): the same order in every run.
"""

from __future__ import annotations

import logging
import math
import queue
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

import can
from can.interfaces.virtual import VirtualBus
from can.interfaces.virtual import channels_lock as virtual_channels_lock

logger = logging.getLogger(__name__)

# host s without progress after which a consumer or a thread is treated as absent (no longer waited for): wall-paced
# (training) a stuck part must not freeze the deck for long; virtual, a starved part must not change the run (a
# load-cell reader on a host at load 12 went 5 s without a read once in 14 runs, and the run ended otherwise)
ABSENT_AFTER_WALL_S = 5.0
VIRTUAL_ABSENT_AFTER_WALL_S = 60.0
# host s after which a hold no longer holds data time: a station command that waits for something only data time
# brings (a drive braking to rest before its fault reset, a silent drive) goes on in data time after this
HOLD_LAPSE_WALL_S = 2.0
PACED_HOLD_LAPSE_WALL_S = 0.1  # the same, wall-paced (training): a hold there is for order, not for repeatability
DUE_EPS_S = 1e-9  # a wake-up this close is due: the physics and the sleepers must agree on it (float sums)
ALIGN_S = 0.01  # s: a thread starts keeping time on this grid of data time (periodic ones wake in one gate round)


@dataclass
class _Waiter:
    """A thread on the gate's books: asleep until ``wake_s``, or (a participant) awake and at work."""

    name: str
    participant: bool
    wake_s: float
    sleeping: bool = True
    due_wall: float | None = None  # host time the gate first found it due (or at work)
    absent: bool = False
    absent_after_wall_s: float = ABSENT_AFTER_WALL_S  # host s due (or at work) after which it is not waited for
    event: threading.Event = field(default_factory=threading.Event)  # set by the physics when it is due


@dataclass(eq=False)
class _Hold:
    """A hold on data time (a station command queued and not yet done), since host time ``since_wall``."""

    since_wall: float
    lapsed: bool = False


@dataclass
class _Consumer:
    """Something the station must consume before data time moves on; ``pending()`` -> units not yet consumed."""

    name: str
    pending: Callable[[], int]
    last_pending: int = 0
    stuck_since_wall: float | None = None
    absent: bool = False

    def blocking(self, now_wall: float, absent_after_wall_s: float) -> bool:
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
        if not self.absent and now_wall - self.stuck_since_wall > absent_after_wall_s:
            self.absent = True
            logger.warning(
                "simulated clock: %s consumed nothing for %.0f s of host time: no longer waited for",
                self.name,
                absent_after_wall_s,
            )
        return not self.absent


class _CountingQueue(queue.Queue):  # type: ignore[type-arg]
    """A receive queue that counts the frames put into it, under its own lock, before the reader can take them:
    a frame is then counted from the moment it is queued until its reader has handled it (a count of frames
    taken, kept by the reader after ``get`` returns, leaves a moment in which a frame is in no count)."""

    delivered = 0

    def _put(self, item: Any) -> None:
        if item:  # as can.Notifier tests it: a frame without data is falsy and never reaches a listener
            self.delivered += 1
        super()._put(item)


class GatedVirtualBus(VirtualBus):  # type: ignore[misc]
    """A python-can virtual bus that counts the frames queued for its reader and those it handled (for the gate)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        counting: _CountingQueue = _CountingQueue(self.queue.maxsize)
        with virtual_channels_lock:
            self.channel[self.channel.index(self.queue)] = counting
            self.queue = counting
        self.counted = counting
        self.handled = 0
        self.sent = 0  # frames sent on this bus (the physics stops a run of steps at a step that sent one)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        """VirtualBus.send with a plain copy per receiver instead of ``deepcopy`` (a third of a frame's cost)."""
        self._check_if_open()
        timestamp = msg.timestamp if self.preserve_timestamps else time.time()
        all_sent = True
        for bus_queue in self.channel:
            if bus_queue is self.queue and not self.receive_own_messages:
                continue
            copy = can.Message(
                timestamp=timestamp,
                arbitration_id=msg.arbitration_id,
                is_extended_id=msg.is_extended_id,
                is_remote_frame=msg.is_remote_frame,
                is_error_frame=msg.is_error_frame,
                channel=self.channel_id,
                dlc=msg.dlc,
                data=bytearray(msg.data),
                is_fd=msg.is_fd,
                is_rx=bus_queue is not self.queue,
                bitrate_switch=msg.bitrate_switch,
                error_state_indicator=msg.error_state_indicator,
            )
            try:
                bus_queue.put(copy, block=True, timeout=timeout)
            except queue.Full:
                all_sent = False
        self.sent += 1
        if not all_sent:
            raise can.CanOperationError("Could not send message to one or more recipients")

    def pending(self) -> int:
        """Frames queued for this bus's reader and not yet handled by every listener; 0 once the bus is shut
        down."""
        if not getattr(self, "_open", True):
            return 0
        return self.counted.delivered - self.handled


class HandledCounter(can.Listener):  # type: ignore[misc]
    """Added last to a notifier: each call means every listener before it has handled that frame; ``poke`` is
    called when the bus has nothing left to handle."""

    def __init__(self, bus: GatedVirtualBus, poke: Callable[[], None]) -> None:
        self.bus = bus
        self.poke = poke

    def on_message_received(self, msg: can.Message) -> None:
        bus = self.bus
        bus.handled += 1
        if bus.handled >= bus.counted.delivered:
            self.poke()


def on_grid_at_or_after(t_s: float, grid_s: float) -> float:
    """The first multiple of ``grid_s`` at or after ``t_s`` (s), a hair early so that the physics step landing on it
    (a float sum of steps) finds it due."""
    return math.ceil(t_s / grid_s - 1e-6) * grid_s - grid_s * 1e-6


class SimClock:
    """Data time of a simulated deck (``now_s``), with ``sleep_s`` in data time; virtual or wall-paced."""

    gated = True  # the deck waits for the station: timekeeping threads should sleep on this clock (inspection)

    def __init__(self, world_time: Callable[[], float], time_scale: float, *, virtual: bool = True) -> None:
        self._world_time = world_time
        self.time_scale = time_scale
        self._virtual = virtual
        self.hold_lapse_wall_s = HOLD_LAPSE_WALL_S if virtual else PACED_HOLD_LAPSE_WALL_S
        self.absent_after_wall_s = VIRTUAL_ABSENT_AFTER_WALL_S if virtual else ABSENT_AFTER_WALL_S
        self.died_wall_s: float | None = None  # host time the physics died: data time then runs on with the wall
        self.running = False  # the physics thread is stepping (sleeps wait for it)
        self._lock = threading.Lock()
        self._poked = threading.Event()  # something the gate waits for may have changed
        self._waiters: dict[int, _Waiter] = {}
        self._consumers: dict[str, _Consumer] = {}
        self._holds: list[_Hold] = []
        self.changes = 0  # bumped when a sleeper, a hold or a consumer comes: the physics then looks at the gate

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
        self._sleep_until(self._world_time() + max(0.0, dt_s))

    def _sleep_until(self, wake: float) -> None:
        me = threading.get_ident()
        with self._lock:
            w = self._waiters.get(me)
            if w is None:
                w = self._waiters[me] = _Waiter(
                    threading.current_thread().name, False, wake, absent_after_wall_s=self.absent_after_wall_s
                )
            w.wake_s, w.sleeping, w.due_wall, w.absent = wake, True, None, False
            w.event.clear()
            self.changes += 1
            last = not self._awake_besides(w)
        if last:  # the gate may open now (while another thread is at work or due, it cannot: no hand-over)
            self._poked.set()
        while self._world_time() < wake - DUE_EPS_S and self.running and self.died_wall_s is None:
            w.event.wait(0.05)
            w.event.clear()
        with self._lock:
            if w.participant:  # at work now: the gate stays closed until it sleeps again
                w.sleeping, w.due_wall = False, None
                return
            self._waiters.pop(me, None)
        self._poked.set()

    def _awake_besides(self, me: _Waiter) -> bool:
        """Another thread on the books is at work, or due and not yet run (the caller holds the lock)."""
        now = self._world_time() + DUE_EPS_S
        return any(w is not me and not w.absent and not (w.sleeping and w.wake_s > now) for w in self._waiters.values())

    @contextmanager
    def participant(self, absent_after_wall_s: float | None = None) -> Iterator[None]:
        """While in this block the calling thread keeps time on this clock: between two ``sleep_s`` calls the
        physics waits for it, so its periodic work happens at its data time however busy the host. Nested blocks of
        one thread are one participation (the outermost ends it). ``absent_after_wall_s``: host s at work after
        which the thread is no longer waited for (a thread that waits on the host for something only data time
        brings would otherwise stop the deck for good; default the clock's ``absent_after_wall_s``)."""
        me = threading.get_ident()
        with self._lock:
            w = self._waiters.get(me)
            nested = w is not None and w.participant
            if not nested:
                self._waiters[me] = _Waiter(
                    threading.current_thread().name,
                    True,
                    self._world_time(),
                    sleeping=False,
                    absent_after_wall_s=self.absent_after_wall_s
                    if absent_after_wall_s is None
                    else absent_after_wall_s,
                )
                self.changes += 1
        if nested:  # already on the clock: the outer block ends it
            yield
            return
        try:
            # start on the grid: periodic threads then wake at the same steps, in one gate round (again if the
            # physics stepped past the grid while this thread came on the books)
            while ALIGN_S > 0 and self.running and self.died_wall_s is None:
                grid = on_grid_at_or_after(self._world_time(), ALIGN_S)
                if self._world_time() >= grid:
                    break
                self._sleep_until(grid)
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
            self.changes += 1

    def unwatch(self, name: str) -> None:
        with self._lock:
            self._consumers.pop(name, None)
        self._poked.set()

    def poke(self) -> None:
        """A consumer made progress: the gate looks again at once."""
        self._poked.set()

    def hold(self) -> Callable[[], None]:
        """Hold data time until the returned release is called (once; later calls do nothing). A hold kept for
        ``hold_lapse_wall_s`` of host time lapses (logged): its holder waits for something data time must bring."""
        h = _Hold(time.monotonic())
        with self._lock:
            self._holds.append(h)
            self.changes += 1

        def release() -> None:
            with self._lock:
                if h not in self._holds:
                    return
                self._holds.remove(h)
            self._poked.set()

        return release

    # ---- the physics thread's side ---------------------------------------------------------------------------------
    def horizon_s(self, now_s: float) -> float:
        """How far the physics may step from ``now_s``: the earliest due sleeper, or ``now_s`` itself when something
        is still to be consumed or a participant is at work."""
        wall = time.monotonic()
        with self._lock:
            if self._held(wall):
                return now_s
            for c in self._consumers.values():
                if c.blocking(wall, self.absent_after_wall_s):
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
                elif wall - w.due_wall > w.absent_after_wall_s:
                    w.absent = True
                    logger.warning(
                        "simulated clock: thread %s did not get on for %.0f s of host time: no longer waited for",
                        w.name,
                        w.absent_after_wall_s,
                    )
                    continue
                limit = now_s
            return limit

    def _held(self, wall: float) -> bool:
        """A hold is open and has not lapsed (the caller holds the lock)."""
        held = False
        for h in self._holds:
            if h.lapsed:
                continue
            if wall - h.since_wall <= self.hold_lapse_wall_s:
                held = True
                continue
            h.lapsed = True
            # virtual time: a lapse ends repeatability, say so; wall-paced (training) it is the normal end of a
            # slow command's hold and needs no warning
            log_lapse = logger.warning if self._virtual else logger.debug
            log_lapse("simulated clock: a hold kept %.1f s of host time lapses", wall - h.since_wall)
        return held

    def wait_settled(self) -> None:
        """Hold the physics until the station has consumed everything and no hold is open: the threads due at
        this step then wake to a station that has handled the step's frames and the commands they caused."""
        while self.running and self.died_wall_s is None:
            wall = time.monotonic()
            with self._lock:
                absent_s = self.absent_after_wall_s
                busy = self._held(wall) or any(c.blocking(wall, absent_s) for c in self._consumers.values())
            if not busy:
                return
            self.wait_for_station()

    def wait_consumed(self, names: tuple[str, ...]) -> None:
        """Hold the physics until the consumers ``names`` have consumed everything (or are absent): the station
        then handles what one device sent before it receives the next device's data (a fixed order)."""
        while self.running and self.died_wall_s is None:
            wall = time.monotonic()
            with self._lock:
                busy = any(c.blocking(wall, self.absent_after_wall_s) for n, c in self._consumers.items() if n in names)
            if not busy:
                return
            self.wait_for_station()

    def due(self, now_s: float) -> bool:
        """A sleeper is due at data time ``now_s``."""
        with self._lock:
            return any(w.sleeping and w.wake_s - DUE_EPS_S <= now_s for w in self._waiters.values())

    def advanced(self) -> None:
        """The physics stepped: wake the sleepers that are due (only those)."""
        now = self._world_time()
        with self._lock:
            due = [w.event for w in self._waiters.values() if w.sleeping and w.wake_s - DUE_EPS_S <= now]
        for e in due:
            e.set()

    def wait_for_station(self, timeout_wall_s: float = 0.002) -> bool:
        """The gate is closed: wait until a consumer, a sleeper or a hold changes something (or a moment); True
        when poked."""
        poked = self._poked.wait(timeout_wall_s)
        self._poked.clear()
        return poked

    def stopped(self) -> None:
        """The physics stopped: every sleeper falls back to the wall clock."""
        self.running = False
        with self._lock:
            events = [w.event for w in self._waiters.values()]
        for e in events:
            e.set()
        self._poked.set()
