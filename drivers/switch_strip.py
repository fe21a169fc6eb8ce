"""CiA 401 track-width switch strip on CANopen (config/eds/switch_strip.eds, docs/hardware-strip.md).

Switch k is bit (k % 8) of 0x6000 sub (k // 8 + 1). The input TPDOs (TPDO1-4 in the EDS: 8 input bytes each)
are sent on change of state and on their event timer; after the input TPDOs of each transmitting scan the
device sends a header TPDO (TPDO5) with the scan counter 0x2000:1 (U32) and the scan time 0x2000:2 (U32, us,
device clock). The driver reads the PDO layout from the object dictionary, so a re-mapped device only needs
its EDS: the input bytes received since the last header make up, with the bytes kept from earlier scans, the
image stamped by that header. Images are complete once every input TPDO has been seen at least once.

Events carry the device time (unwrapped scan time, s) and the host time; a ContactTracker turns them into tyre
contacts and ``decode()`` turns contacts into axle groups (drivers/strip_decoder.py).
"""

from __future__ import annotations

import logging
import threading
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import canopen

from drivers.canopen_common import HEARTBEAT_TIMEOUT_S, CanopenDevice, Clock, DeviceHealth, counter_delta
from drivers.errors import ConfigurationError, DeviceFault, ProtocolError
from drivers.strip_decoder import (
    DEFAULT_CONTACT_LENGTH_M,
    Contact,
    ContactTracker,
    DecodedGroup,
    StripGeometry,
    decode_groups,
)

logger = logging.getLogger(__name__)

DEFAULT_NODE_ID = 32
DEFAULT_EDS = str(Path(__file__).resolve().parent.parent / "config" / "eds" / "switch_strip.eds")
INPUTS_INDEX = 0x6000
HEADER_INDEX = 0x2000  # sub 1 scan counter U32, sub 2 scan time U32 in us
SCAN_PERIOD_INDEX = 0x2010  # ms
N_TPDO_MAX = 8
STALE_AFTER_S = 0.35  # no image for this long with a 100 ms event timer: inputs are stale
EVENT_HISTORY = 10_000  # events and contacts kept for draining


@dataclass(frozen=True)
class SwitchEvent:
    """The strip changed: closed switches after the change, device time (s), scan counter, host time (s)."""

    device_t_s: float
    host_t_s: float
    counter: int
    closed: frozenset[int]


@dataclass(frozen=True)
class _Field:
    kind: str  # "input" (byte of 0x6000), "counter", "time", "skip"
    offset: int  # byte offset in the frame
    size: int  # bytes
    byte_index: int = -1  # for inputs: which input byte


@dataclass(frozen=True)
class _PdoLayout:
    number: int  # 1-based TPDO number
    cob_id: int
    fields: tuple[_Field, ...]
    length: int  # expected DLC

    @property
    def is_header(self) -> bool:
        return any(f.kind == "time" for f in self.fields)

    @property
    def input_bytes(self) -> tuple[int, ...]:
        return tuple(f.byte_index for f in self.fields if f.kind == "input")


def od_default(od: canopen.ObjectDictionary, index: int, sub: int | None = None) -> int:
    """The default value of an integer object of the EDS (node id resolved)."""
    obj: Any = od[index]
    if sub is not None:
        obj = obj[sub]
    return int(obj.default or 0)


def pdo_layouts(od: canopen.ObjectDictionary) -> list[_PdoLayout]:
    """The TPDO layouts in an object dictionary (node id resolved): COB-ID and mapped fields."""
    out: list[_PdoLayout] = []
    for k in range(N_TPDO_MAX):
        comm, mapping = 0x1800 + k, 0x1A00 + k
        if comm not in od or mapping not in od:
            continue
        cob = od_default(od, comm, 1)
        if cob & 0x80000000:
            continue  # PDO not valid
        n = od_default(od, mapping, 0)
        fields: list[_Field] = []
        offset = 0
        for s in range(1, n + 1):
            entry = od_default(od, mapping, s)
            index, sub, bits = entry >> 16, (entry >> 8) & 0xFF, entry & 0xFF
            if bits % 8:
                raise ConfigurationError(
                    "strip", f"TPDO{k + 1} maps 0x{index:04X}:{sub} with {bits} bits", "map whole bytes only"
                )
            size = bits // 8
            if index == INPUTS_INDEX and size == 1:
                fields.append(_Field("input", offset, 1, sub - 1))
            elif index == HEADER_INDEX and sub == 1:
                fields.append(_Field("counter", offset, size))
            elif index == HEADER_INDEX and sub == 2:
                fields.append(_Field("time", offset, size))
            else:
                fields.append(_Field("skip", offset, size))
            offset += size
        if offset > 8:
            raise ConfigurationError("strip", f"TPDO{k + 1} maps {offset} bytes (max 8)", "fix the EDS mapping")
        out.append(_PdoLayout(k + 1, cob & 0x7FF, tuple(fields), offset))
    if not any(p.is_header for p in out):
        raise ConfigurationError("strip", "no TPDO maps the scan time 0x2000:2", "use config/eds/switch_strip.eds")
    return out


def image_to_closed(image: bytes | bytearray, n_switches: int) -> frozenset[int]:
    """Closed switch indices from the input bytes (switch k = bit k % 8 of byte k // 8)."""
    return frozenset(
        8 * b + bit for b, v in enumerate(image) if v for bit in range(8) if v >> bit & 1 and 8 * b + bit < n_switches
    )


def closed_to_image(closed: frozenset[int] | set[int], n_bytes: int) -> bytearray:
    """Input bytes from closed switch indices."""
    image = bytearray(n_bytes)
    for k in closed:
        image[k // 8] |= 1 << (k % 8)
    return image


EventListener = Callable[[SwitchEvent], None]


class SwitchStrip(CanopenDevice):
    """The switch strip: switch events, tyre contacts, decoded axles, health.

    Listeners run on the canopen receive thread: keep them cheap. ``drain_events()`` hands the same events to a
    polling reader.
    """

    def __init__(
        self,
        network: canopen.Network,
        node_id: int = DEFAULT_NODE_ID,
        *,
        geometry: StripGeometry | None = None,
        clock: Clock | None = None,
        eds_path: str | None = DEFAULT_EDS,
        heartbeat_ms: int = 100,
        heartbeat_timeout_s: float = HEARTBEAT_TIMEOUT_S,
        stale_after_s: float = STALE_AFTER_S,
        tracker: ContactTracker | None = None,
    ) -> None:
        super().__init__(network, node_id, "strip", eds_path, clock, heartbeat_timeout_s)
        self.geometry = geometry or StripGeometry()
        self.heartbeat_ms = heartbeat_ms
        self.stale_after_s = stale_after_s
        self.tracker = tracker or ContactTracker(self.geometry)
        self._layouts = pdo_layouts(self.node.object_dictionary)
        self._n_bytes = 1 + max((b for p in self._layouts for b in p.input_bytes), default=-1)
        if self._n_bytes * 8 < self.geometry.n_switches:
            raise ConfigurationError(
                "strip",
                f"the EDS maps {self._n_bytes * 8} inputs but the strip geometry has {self.geometry.n_switches}",
                "make the strip's n_switches match the device",
            )
        self._rx_lock = threading.Lock()
        self.images = 0  # headers taken in (scans received), reordered ones excluded
        self._image = bytearray(self._n_bytes)
        self._seen: set[int] = set()  # input TPDOs seen at least once
        self._pending: set[int] = set()  # input TPDOs received since the last header
        self._counter: int | None = None
        self._time_raw: int | None = None
        self._device_t_s = 0.0
        self._last_image_host_s: float | None = None
        self._closed: frozenset[int] = frozenset()
        self._stale = False
        self._emitted_any = False
        self._stuck_reported: frozenset[int] = frozenset()
        self._events: deque[SwitchEvent] = deque(maxlen=EVENT_HISTORY)
        self._all_contacts: list[Contact] = []
        self._event_listeners: list[EventListener] = []
        self._by_cob = {p.cob_id: p for p in self._layouts}
        for p in self._layouts:
            self._subscribe(p.cob_id, self._on_tpdo)
        self._start_supervision()

    # ---- set-up --------------------------------------------------------------------------------------------
    def configure(self) -> None:
        """SDO set-up (heartbeat time), check the input count, NMT start, wait for the first heartbeat."""
        self.sdo_write(0x1017, self.heartbeat_ms)
        n_bytes = int(self.sdo_read(INPUTS_INDEX, 0))
        if n_bytes * 8 < self.geometry.n_switches:
            raise ConfigurationError(
                "strip",
                f"the device has {n_bytes * 8} inputs but the strip geometry has {self.geometry.n_switches}",
                "make the strip's n_switches match the device",
            )
        self.nmt_start()
        self.wait_for_heartbeat(max(1.0, 5 * self.heartbeat_ms / 1000.0))

    def _on_bootup(self) -> None:
        """The strip rebooted: its scan time and counter start from zero again (not reordered images), and its
        input image is unknown until every input TPDO has come again."""
        super()._on_bootup()
        with self._rx_lock:
            self._time_raw = None
            self._pending.clear()
            self._seen.clear()

    # ---- reception -----------------------------------------------------------------------------------------
    def _on_tpdo(self, can_id: int, data: bytearray, timestamp: float) -> None:
        p = self._by_cob.get(can_id)
        if p is None:
            return
        if len(data) != p.length:
            self._report(
                "bad_frames",
                ProtocolError(
                    "strip",
                    f"TPDO{p.number} of {len(data)} bytes, expected {p.length}",
                    "check the device's PDO mapping",
                ),
            )
            return
        now = self.clock.now_s()
        event: SwitchEvent | None = None
        done: list[Contact] = []
        with self._rx_lock:
            counter = time_raw = None
            for f in p.fields:
                v = int.from_bytes(data[f.offset : f.offset + f.size], "little")
                if f.kind == "input":
                    self._image[f.byte_index] = v
                elif f.kind == "counter":
                    counter = v
                elif f.kind == "time":
                    time_raw = v
            if p.input_bytes:
                if p.number in self._pending:
                    # a second copy before a header: the header of the previous scan was lost
                    self.count("missing_headers")
                self._pending.add(p.number)
                self._seen.add(p.number)
            if not p.is_header or time_raw is None:
                return
            event, done = self._commit(now, counter, time_raw, p)
        for c in done:
            self._emit_contact(c)
        if event is not None:
            self._emit_event(event)

    def _commit(
        self, now: float, counter: int | None, time_raw: int, p: _PdoLayout
    ) -> tuple[SwitchEvent | None, list[Contact]]:
        time_field = next(f for f in p.fields if f.kind == "time")
        modulo = 1 << (8 * time_field.size)
        if self._time_raw is not None:
            d = counter_delta(self._time_raw, time_raw, modulo)
            if d <= 0:
                self.count("reordered_images")
                self._pending.clear()
                return None, []
            self._device_t_s += d * 1e-6
        self._time_raw = time_raw
        self.images += 1
        if not self._pending and not p.input_bytes:
            self.count("headers_without_inputs")  # the inputs of this scan were lost
        self._pending.clear()
        self._counter = counter if counter is not None else (self._counter or 0) + 1
        self._last_image_host_s = now
        if self._stale:
            self._stale = False
            logger.info("strip: inputs fresh again")
        input_pdos = {q.number for q in self._layouts if q.input_bytes}
        if not input_pdos <= self._seen:
            return None, []  # not every part of the image is known yet
        closed = image_to_closed(self._image, self.geometry.n_switches)
        done = self.tracker.feed(self._device_t_s, closed)
        self._check_stuck()
        if closed == self._closed and self._emitted_any:
            return None, done
        self._emitted_any = True
        self._closed = closed
        return SwitchEvent(self._device_t_s, now, self._counter, closed), done

    def _check_stuck(self) -> None:
        suspect = frozenset(self.tracker.suspect)
        new = suspect - self._stuck_reported
        self._stuck_reported = suspect
        if new:
            self._report(
                "stuck_switches",
                DeviceFault(
                    "strip",
                    f"switch(es) {', '.join(str(k) for k in sorted(new))} closed with no tyre on the strip",
                    "clear debris from the strip; if it stays, the switch is stuck: have the strip repaired",
                ),
            )

    def _emit_event(self, e: SwitchEvent) -> None:
        self._events.append(e)
        for cb in list(self._event_listeners):
            try:
                cb(e)
            except Exception:  # noqa: BLE001 - never kill the canopen thread
                logger.exception("strip event listener failed")

    def _emit_contact(self, c: Contact) -> None:
        self._all_contacts.append(c)

    def _supervise(self) -> None:
        last = self._last_image_host_s
        if last is None or self._stale:
            return
        age = self.clock.now_s() - last
        if age > self.stale_after_s:
            self._stale = True
            self._report(
                "stale_inputs",
                ProtocolError(
                    "strip",
                    f"no input image for {age:.3f} s (event timer 100 ms)",
                    "is the strip OPERATIONAL? check its PDO configuration",
                ),
            )

    # ---- readers -------------------------------------------------------------------------------------------
    def add_event_listener(self, callback: EventListener) -> None:
        """``callback(event)`` on every change of the closed set (canopen thread)."""
        self._event_listeners.append(callback)

    def drain_events(self) -> list[SwitchEvent]:
        """Events since the last drain, oldest first."""
        out: list[SwitchEvent] = []
        while self._events:
            out.append(self._events.popleft())
        return out

    @property
    def closed(self) -> frozenset[int]:
        """The switches closed in the latest complete image."""
        return self._closed

    @property
    def device_time_s(self) -> float:
        """Device time of the latest image, s (unwrapped scan time since the first image)."""
        return self._device_t_s

    @property
    def contacts(self) -> tuple[Contact, ...]:
        """Every contact since the last ``reset_contacts()``."""
        with self._rx_lock:
            return tuple(self._all_contacts)

    def reset_contacts(self) -> None:
        """Forget the contacts (start of a new inspection)."""
        with self._rx_lock:
            self._all_contacts.clear()

    def decode(
        self,
        *,
        speed_mps: float | None = None,
        contact_length_m: float = DEFAULT_CONTACT_LENGTH_M,
        stops_s: tuple[tuple[float, float], ...] = (),
    ) -> list[DecodedGroup]:
        """Axle groups from the contacts so far (``stops_s``: device-time intervals at rest, s); raises
        DecodeError with what to do."""
        return decode_groups(
            self.contacts, self.geometry, speed_mps=speed_mps, contact_length_m=contact_length_m, stops_s=stops_s
        )

    def health(self) -> DeviceHealth:
        h = super().health()
        if self._stale or self.tracker.suspect:
            h.fault = True
        return h

    def readings(self) -> dict[str, Any]:
        """Live readings for maintenance displays."""
        return {
            "closed": sorted(self._closed),
            "device_time_s": round(self._device_t_s, 6),
            "counter": self._counter,
            "contacts": len(self._all_contacts),
            "tyres_on_strip": self.tracker.active_count,
            "suspect_switches": sorted(self.tracker.suspect),
        }
