"""The simulated switch strip: a canopen LocalNode with the strip's object dictionary, stepped in data time.

The world calls ``tick(t_s)`` every step. Each tick is one scan: the closed switches come from the callable
given at construction (for example ``lambda: motion.closed_switches(strip)``), the input bytes 0x6000 are
updated (polarity 0x6002 applied), and when OPERATIONAL the input TPDOs whose bytes changed (change of state,
if 0x6005 and the 0x6006 mask allow, after the inhibit time) or whose event timer ran out are sent, followed by
the header TPDO (scan counter and scan time in us). The heartbeat (0x1017) is sent by the tick too, so that
everything the device does follows data time at any time scale. No threads.

Fault hooks: ``go_silent()`` (no heartbeat, no PDO, no SDO answers) and ``recover()`` (boots again);
``stick_switch(k, closed)`` forces an input, ``release_switch(k)`` frees it.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Iterable
from typing import Any

import canopen
from canopen import LocalNode
from canopen.nmt import NmtSlave

from drivers.switch_strip import (
    DEFAULT_EDS,
    DEFAULT_NODE_ID,
    HEADER_INDEX,
    INPUTS_INDEX,
    SCAN_PERIOD_INDEX,
    closed_to_image,
    od_default,
    pdo_layouts,
)

logger = logging.getLogger(__name__)

_STATE_OPERATIONAL = 5
_STATE_INITIALISING = 0
_STATE_PRE_OPERATIONAL = 127


class _DataTimeNmt(NmtSlave):
    """NMT slave whose heartbeat is sent by StripDevice.tick (data time) instead of a periodic thread."""

    def start_heartbeat(self, heartbeat_time_ms: int) -> None:
        self._heartbeat_time_ms = heartbeat_time_ms

    def stop_heartbeat(self) -> None:
        self._heartbeat_time_ms = 0

    def update_heartbeat(self) -> None:
        pass

    @property
    def code(self) -> int:
        return self._state

    def enter(self, state: int) -> None:
        self._state = state

    @property
    def heartbeat_ms(self) -> int:
        return self._heartbeat_time_ms


class _StripNode(LocalNode):
    def __init__(self, node_id: int, od: canopen.ObjectDictionary) -> None:
        super().__init__(node_id, od)
        self.nmt: _DataTimeNmt = _DataTimeNmt(node_id, self)
        # LocalNode registered the threaded NMT slave's 0x1017 handler; use ours instead
        self._write_callbacks = [self.nmt.on_write]
        self.nmt.start_heartbeat(od_default(od, 0x1017))


class StripDevice:
    """A CiA 401 switch strip on ``network`` (a canopen Network on the simulated deck's side of the bus)."""

    def __init__(
        self,
        network: canopen.Network,
        closed_switches: Callable[[], Iterable[int]],
        node_id: int = DEFAULT_NODE_ID,
        *,
        eds_path: str = DEFAULT_EDS,
        n_switches: int = 256,
    ) -> None:
        self.network = network
        self.node_id = node_id
        self.closed_switches = closed_switches
        self.n_switches = n_switches
        od = canopen.import_od(eds_path, node_id)
        self.node = _StripNode(node_id, od)
        network.add_node(self.node)
        self.layouts = pdo_layouts(od)
        self._n_bytes = od_default(od, INPUTS_INDEX, 0)
        self._input_pdos = [p for p in self.layouts if p.input_bytes]
        self._header = next(p for p in self.layouts if p.is_header)
        self._sent: dict[int, bytes] = {}  # last bytes sent per input TPDO
        self._last_tx_s: dict[int, float] = {}
        self._next_hb_s: float | None = None
        self._last_hb_s: float | None = None
        self._hb_period_s = 0.0
        self._booted = False
        self.silent = False
        self._forced: dict[int, bool] = {}
        self.scans = 0
        self.frames_sent = 0
        self.heartbeats_sent = 0
        self.headers_sent = 0
        self._image = bytearray(self._n_bytes)
        self._cache: dict[tuple[int, int], int] = {}
        self._scanned: set[int] | None = None  # the closed switches of the last full scan
        self._raw: object = None  # what closed_switches() returned at the last full scan (a cached object repeats)
        # change of state is looked for only after the inputs or the configuration changed: _gen counts those
        # changes, _quiet[pdo] is the _gen at which that TPDO's inputs were last found equal to what it sent
        self._gen = 0
        self._quiet: dict[int, int] = {}
        self._idle: tuple[int, float] = (-1, 0.0)  # (_gen, data time): _transmit has nothing to do before then
        self._tx: tuple[bool, list[tuple[Any, int, float, tuple[tuple[int, int, int], ...]]]] | None = None
        self.node.add_write_callback(self._on_write)

    # ---- fault hooks ---------------------------------------------------------------------------------------
    def go_silent(self) -> None:
        """The device falls silent: heartbeat, PDOs and SDO answers stop."""
        if not self.silent:
            self.silent = True
            self.node.remove_network()
            logger.info("sim strip: silent")

    def recover(self) -> None:
        """Power comes back: the device boots again (boot-up, PRE-OPERATIONAL)."""
        if self.silent:
            self.silent = False
            self.node.associate_network(self.network)
            self._booted = False
            self._sent.clear()
            self._last_tx_s.clear()
            self._quiet.clear()
            self._idle = (-1, 0.0)
            logger.info("sim strip: back")

    def stick_switch(self, k: int, closed: bool = True) -> None:
        """Force switch ``k`` closed (or open) whatever the tyres do."""
        if not 0 <= k < self.n_switches:
            raise ValueError(f"switch {k} is outside 0..{self.n_switches - 1}")
        self._forced[k] = closed
        self._scanned = None

    def release_switch(self, k: int) -> None:
        self._forced.pop(k, None)
        self._scanned = None

    # ---- object dictionary access --------------------------------------------------------------------------
    def _u(self, index: int, sub: int = 0) -> int:
        """An integer object, cached: the cache is dropped on every SDO write (a scan reads ~100 objects)."""
        key = (index, sub)
        v = self._cache.get(key)
        if v is None:
            v = self._cache[key] = int.from_bytes(self.node.get_data(index, sub), "little")
        return v

    def _on_write(self, **kwargs: Any) -> None:
        self._cache.clear()
        self._scanned = None
        self._tx = None
        self._gen += 1
        self._idle = (-1, 0.0)

    @property
    def nmt_state(self) -> int:
        return self.node.nmt.code

    # ---- stepping ------------------------------------------------------------------------------------------
    def boot(self, t_s: float) -> None:
        """Power-on (or NMT reset): boot-up message, PRE-OPERATIONAL, heartbeat from now."""
        self.network.send_message(0x700 + self.node_id, bytes([0]))
        self.node.nmt.enter(_STATE_PRE_OPERATIONAL)
        self._booted = True
        self._next_hb_s = t_s

    def tick(self, t_s: float) -> None:
        """One scan at data time ``t_s`` (s): inputs, change-of-state and timer TPDOs, heartbeat."""
        if self.silent:
            return
        if not self._booted or self.nmt_state == _STATE_INITIALISING:
            self.boot(t_s)
        self._scan(t_s)
        if self.nmt_state == _STATE_OPERATIONAL:
            self._transmit(t_s)
        self._heartbeat(t_s)

    def _scan(self, t_s: float) -> None:
        raw = self.closed_switches()
        if raw is self._raw and self._scanned is not None and isinstance(raw, (frozenset, tuple)):
            # the same immutable object again (sim.vehicle_motion caches it while the vehicle stands): no change
            self.scans += 1
            return
        self._raw = raw
        closed = {k for k in raw if 0 <= k < self.n_switches}
        for k, state in self._forced.items():
            if state:
                closed.add(k)
            else:
                closed.discard(k)
        if closed == self._scanned:  # nothing moved and no SDO write since: the image stands (1 kHz scans)
            self.scans += 1
            return
        self._scanned = closed
        self._gen += 1
        image = closed_to_image(closed, self._n_bytes)
        for b in range(self._n_bytes):
            image[b] ^= self._u(0x6002, b + 1)  # polarity
            if image[b] != self._image[b]:
                # straight into the data store: inputs are read-only to SDO clients, and not a configuration write
                self.node.data_store.setdefault(INPUTS_INDEX, {})[b + 1] = bytes([image[b]])
        self._image = image
        self.scans += 1

    def _frame(self, p: Any, t_s: float) -> bytes:
        out = bytearray(p.length)
        scan_ms = max(1, self._u(SCAN_PERIOD_INDEX))
        for f in p.fields:
            if f.kind == "input":
                v = self._image[f.byte_index]
            elif f.kind == "counter":
                v = int(t_s * 1000 // scan_ms)
            elif f.kind == "time":
                v = int(round(t_s * 1e6))
            else:
                v = 0
            out[f.offset : f.offset + f.size] = (v % (1 << (8 * f.size))).to_bytes(f.size, "little")
        return bytes(out)

    def _tx_config(self) -> tuple[bool, list[tuple[Any, int, float, tuple[tuple[int, int, int], ...]]]]:
        """(change of state enabled, per input TPDO: layout, event timer ms, inhibit time s, and its inputs as
        (frame offset, input byte, change mask)); rebuilt after an SDO write."""
        if self._tx is None:
            pdos = []
            for p in self._input_pdos:
                comm = 0x1800 + p.number - 1
                inputs = tuple(
                    (f.offset, f.byte_index, self._u(0x6006, f.byte_index + 1)) for f in p.fields if f.kind == "input"
                )
                pdos.append((p, self._u(comm, 5), self._u(comm, 3) * 1e-4, inputs))
            self._tx = (bool(self._u(0x6005)), pdos)
        return self._tx

    def _transmit(self, t_s: float) -> None:
        gen = self._gen
        if gen == self._idle[0] and t_s < self._idle[1]:
            return  # no input changed since every TPDO was found quiet, and no event timer is near: nothing due
        cos_enabled, pdos = self._tx_config()
        image = self._image
        sent_any = False
        for p, timer_ms, inhibit_s, inputs in pdos:
            num = p.number
            last = self._sent.get(num)
            last_t = self._last_tx_s.get(num)
            changed = last is None
            if last is not None and cos_enabled and self._quiet.get(num) != gen:
                # the frame's input bytes are the image's: compare those with what was sent, under the mask
                changed = any((image[b] ^ last[off]) & mask for off, b, mask in inputs)
                if not changed:
                    self._quiet[num] = gen
            if changed and last_t is not None and t_s - last_t < inhibit_s:
                changed = False  # sent again by a later scan once the inhibit time is over
            timer_due = timer_ms > 0 and last_t is not None and t_s - last_t >= timer_ms / 1000 - 1e-9
            if changed or timer_due:
                data = self._frame(p, t_s)
                self.network.send_message(p.cob_id, data)
                self.frames_sent += 1
                self._sent[num] = data
                self._last_tx_s[num] = t_s
                self._quiet[num] = gen
                sent_any = True
        if sent_any:
            self.network.send_message(self._header.cob_id, self._frame(self._header, t_s))
            self.frames_sent += 1
            self.headers_sent += 1
        self._idle = (-1, 0.0)
        if all(self._quiet.get(p.number) == gen for p, _, _, _ in pdos):
            # quiet until an input changes or the first event timer is within 1 us of running out (the exact
            # test above then decides; 1 us is far above the rounding of t_s - last_t)
            timers = [self._last_tx_s[p.number] + ms / 1000 for p, ms, _, _ in pdos if ms > 0]
            self._idle = (gen, (min(timers) if timers else math.inf) - 1e-6)

    def _heartbeat(self, t_s: float) -> None:
        period_s = self.node.nmt.heartbeat_ms / 1000
        if period_s != self._hb_period_s and self._last_hb_s is not None:
            self._next_hb_s = self._last_hb_s + period_s  # 0x1017 written: the new period counts from the last
        self._hb_period_s = period_s
        if period_s <= 0 or self._next_hb_s is None or t_s < self._next_hb_s - 1e-9:
            return
        self.network.send_message(0x700 + self.node_id, bytes([self.nmt_state]))
        self.heartbeats_sent += 1
        self._last_hb_s = t_s
        self._next_hb_s += period_s
        if self._next_hb_s <= t_s:  # the world stepped past several periods: do not burst
            self._next_hb_s = t_s + period_s

    def close(self) -> None:
        """Leave the network."""
        if self.node_id in self.network:
            del self.network[self.node_id]


__all__ = ["StripDevice", "HEADER_INDEX"]
