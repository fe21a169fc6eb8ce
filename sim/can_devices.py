"""The device ends of the CAN wires: a CiA 402 jack drive and a CiA 410 inclinometer as canopen LocalNodes.

Everything periodic (heartbeat, TPDOs) is emitted by ``tick(t_s)`` from the physics thread in data time, so the
devices keep their rates at any time scale; canopen's own wall-clock heartbeat timer is not used. RPDOs and SDO
writes arrive on the canopen thread and are applied at once (a state change answers with a TPDO at once).
"""

from __future__ import annotations

import logging
import math
import random
import struct
import threading
from pathlib import Path
from typing import Any

import canopen

from drivers.cia402 import is_fault
from sim import cia402
from sim.cia402 import State
from sim.faults import FaultKind, FaultState
from sim.jack import Jack

logger = logging.getLogger(__name__)

EDS_DIR = Path(__file__).resolve().parent.parent / "config" / "eds"
UM = 1e-6

_RPDO1 = struct.Struct("<Hi")
_TPDO1 = struct.Struct("<HiH")
_TPDO2 = struct.Struct("<iI")
_INCL_TPDO1 = struct.Struct("<hHB")
STO_FAULT_CODE = 0x5441  # EMCY: safe torque off active
NMT_ABORT_FAULT_CODE = 0x8140  # EMCY: recovered from bus off / communication aborted (left OPERATIONAL)
HEARTBEAT_FAULT_CODE = 0x8130  # EMCY: heartbeat (life guard) error


class SimCanDevice:
    """Common part: LocalNode, boot-up, heartbeat in data time, silence on a DEVICE_SILENT fault."""

    name = "device"

    def __init__(self, network: canopen.Network, node_id: int, eds: str, faults: FaultState) -> None:
        self.network = network
        self.node_id = node_id
        self.faults = faults
        self.node = canopen.LocalNode(node_id, eds)
        # heartbeats are sent by tick() in data time, not by canopen's wall-clock task
        self.node._write_callbacks.remove(self.node.nmt.on_write)
        network.add_node(self.node)
        self.lock = threading.RLock()
        self.heartbeat_s = self._od_default(0x1017) / 1000.0
        self._next_heartbeat_s = 0.0
        self._booted = False
        self._silent = False
        self.node.add_write_callback(self._on_write_common)

    def _od_default(self, index: int, sub: int = 0) -> Any:
        obj: Any = self.node.object_dictionary[index]
        return obj[sub].default if sub else obj.default

    def _on_write_common(self, index: int, subindex: int, od: Any, data: bytes) -> None:
        if index == 0x1017:
            (ms,) = struct.unpack_from("<H", data)
            self.heartbeat_s = ms / 1000.0

    @property
    def nmt_state(self) -> int:
        return int(self.node.nmt._state)

    def boot(self, t_s: float) -> None:
        """Power on: boot-up message, then PRE-OPERATIONAL with heartbeats."""
        self.node.nmt._state = 127
        self._send(0x700 + self.node_id, b"\x00")
        self._next_heartbeat_s = t_s + self.heartbeat_s
        self._booted = True

    def _send(self, cob_id: int, data: bytes) -> None:
        if not self._silent:
            self.network.send_message(cob_id, data)

    def _set_silent(self, silent: bool) -> None:
        if silent == self._silent:
            return
        self._silent = silent
        # a silent device does not answer SDO either
        if silent:
            self.network.unsubscribe(self.node.sdo.rx_cobid, self.node.sdo.on_request)
        else:
            self.network.subscribe(self.node.sdo.rx_cobid, self.node.sdo.on_request)
        logger.info("sim %s %s", self.name, "silent" if silent else "back on the bus")

    def tick(self, t_s: float) -> None:
        silent = self.faults.is_silent(self.name)
        if silent != self._silent:
            self._set_silent(silent)
        nmt = self.node.nmt
        if nmt._state == 0 or not self._booted:  # NMT reset node / reset communication
            self.boot(t_s)
        if self.heartbeat_s > 0 and t_s >= self._next_heartbeat_s:
            self._send(0x700 + self.node_id, bytes([int(nmt._state)]))
            self._next_heartbeat_s += self.heartbeat_s
            if self._next_heartbeat_s <= t_s:
                self._next_heartbeat_s = next_on_grid(t_s, self.heartbeat_s)
        if nmt._state == 5:
            self.tick_operational(t_s)

    def tick_operational(self, t_s: float) -> None:
        """Subclasses: PDOs due at data time t_s."""

    def close(self) -> None:
        if self.node_id in self.network:
            if self._silent:
                self._set_silent(False)
            del self.network[self.node_id]


def next_on_grid(t_s: float, period_s: float) -> float:
    """The first multiple of ``period_s`` after ``t_s`` (s): a device that fell behind (or just started) sends in
    the same phase of data time whenever it started, so the same run sends the same frames at the same times."""
    return (math.floor(t_s / period_s + 1e-9) + 1) * period_s


class SimJackDrive(SimCanDevice):
    """CiA 402 drive in profile velocity mode, moving the simulated jack."""

    name = "drive"

    def __init__(self, network: canopen.Network, node_id: int, jack: Jack, faults: FaultState) -> None:
        super().__init__(network, node_id, str(EDS_DIR / "jack_drive.eds"), faults)
        self.jack = jack
        self.state = State.SWITCH_ON_DISABLED  # transitions 0 and 1 happen at power on
        self.controlword = 0
        self.target_raw = 0
        self.mode = 0
        self.error_code = 0
        self.counter = 0
        self.period_s = 0.02
        self._next_pdo_s = 0.0
        self._latched_fault: object | None = None
        self.transitions: list[int] = []  # every CiA 402 transition taken, for tests and training displays
        self.consumer_node_id = 0  # 0x1016:1 bits 16-23: the heartbeat this drive watches (0 = none)
        self.consumer_timeout_s = 0.0  # 0x1016:1 bits 0-15 in ms
        self._last_master_hb_s: float | None = None
        self._t_s = 0.0
        # safe torque off: the station's hardware safe-stop output wired to the drive's STO input (True = torque
        # off). Works whatever the CAN link does: the power stage is cut and the brake stops the jack.
        self.sto = False
        network.subscribe(0x200 + node_id, self._on_rpdo1)
        self.node.add_write_callback(self._on_write)
        self.node.add_read_callback(self._on_read)

    # ---- commands -------------------------------------------------------------------------------------------
    def _on_rpdo1(self, can_id: int, data: bytearray, timestamp: float) -> None:
        if self._silent or self.nmt_state != 5 or len(data) != _RPDO1.size:
            return
        cw, target = _RPDO1.unpack(bytes(data))
        with self.lock:
            self.target_raw = target
            self._apply_controlword(cw)

    def _on_master_heartbeat(self, can_id: int, data: bytearray, timestamp: float) -> None:
        self._last_master_hb_s = self._t_s

    def _on_write(self, index: int, subindex: int, od: Any, data: bytes) -> None:
        with self.lock:
            if index == 0x1016 and subindex == 1:
                (value,) = struct.unpack("<I", data)
                if self.consumer_node_id:
                    self.network.unsubscribe(0x700 + self.consumer_node_id, self._on_master_heartbeat)
                self.consumer_node_id = (value >> 16) & 0x7F
                self.consumer_timeout_s = (value & 0xFFFF) / 1000.0
                self._last_master_hb_s = self._t_s
                if self.consumer_node_id and self.consumer_timeout_s > 0:
                    self.network.subscribe(0x700 + self.consumer_node_id, self._on_master_heartbeat)
            elif index == 0x6040:
                self._apply_controlword(struct.unpack("<H", data)[0])
            elif index == 0x60FF:
                self.target_raw = struct.unpack("<i", data)[0]
                self._update_jack()
            elif index == 0x6060:
                self.mode = struct.unpack("<b", data)[0]

    def _on_read(self, index: int, subindex: int, od: Any) -> int | None:
        with self.lock:
            return {
                0x6041: self.statusword,
                0x6064: round(self.jack.position_m / UM),
                0x606C: round(self.jack.velocity_m_s / UM),
                0x60FD: self.digital_inputs,
                0x603F: self.error_code,
                0x6061: self.mode,
                0x2001: self.counter,
                0x6040: self.controlword,
                0x60FF: self.target_raw,
            }.get(index)

    def _apply_controlword(self, cw: int) -> None:
        old = self.state
        new, taken = cia402.step(self.state, cw, self.controlword)
        if self.sto and 15 in taken:
            new, taken = old, []  # no fault reset while the safe torque off input is active
        self.controlword = cw
        self.state = new
        self.transitions.extend(taken)
        if 15 in taken:
            self.error_code = 0
            self._send(0x80 + self.node_id, bytes(8))  # EMCY error reset
        self._update_jack()
        if new is not old:
            self._send_status()

    def _update_jack(self) -> None:
        qs_decel = self._od_default(0x6085) * UM
        if self.state is State.OPERATION_ENABLED and self.mode == 3:
            self.jack.command_velocity_m_s = self.target_raw * UM
            self.jack.decel_m_s2 = None
        elif self.state is State.OPERATION_ENABLED:
            self.jack.command_velocity_m_s = 0.0
            self.jack.decel_m_s2 = None
        else:  # quick stop, fault reaction, disabled: brake to standstill
            self.jack.command_velocity_m_s = 0.0
            self.jack.decel_m_s2 = qs_decel

    # ---- state -----------------------------------------------------------------------------------------------
    @property
    def digital_inputs(self) -> int:
        return (1 if self.jack.lower_switch else 0) | (2 if self.jack.upper_switch else 0)

    @property
    def statusword(self) -> int:
        v = self.jack.command_velocity_m_s
        limit = (v < 0 and self.jack.lower_switch) or (v > 0 and self.jack.upper_switch)
        reached = abs(self.jack.velocity_m_s - v) < 1e-6
        return cia402.statusword(self.state, internal_limit=limit, target_reached=reached)

    def _send_status(self) -> None:
        self.counter = (self.counter + 1) & 0xFFFF
        pos = round(self.jack.position_m / UM)
        vel = round(self.jack.velocity_m_s / UM)
        self._send(0x180 + self.node_id, _TPDO1.pack(self.statusword, pos, self.counter))
        self._send(0x280 + self.node_id, _TPDO2.pack(vel, self.digital_inputs))

    def tick(self, t_s: float) -> None:
        with self.lock:
            self._tick_state(t_s)
            super().tick(t_s)

    def _enter_fault(self, code: int) -> None:
        self.error_code = code
        self.state = State.FAULT_REACTION_ACTIVE  # transition 13
        self.transitions.append(13)
        self._update_jack()
        self._send(0x80 + self.node_id, struct.pack("<HB5s", code, 0x11 if code >> 12 == 8 else 0x03, bytes(5)))
        self._send_status()

    def set_sto(self, active: bool) -> None:
        """The STO input (the station's safe-stop output): True cuts the torque and brakes the jack at once."""
        with self.lock:
            self.sto = active
            if active and not is_fault(self.state):
                self._enter_fault(STO_FAULT_CODE)

    def _tick_state(self, t_s: float) -> None:
        self._t_s = t_s
        faulted = is_fault(self.state)
        if self.sto:
            self.jack.command_velocity_m_s = 0.0
            self.jack.decel_m_s2 = self._od_default(0x6085) * UM
            if not faulted:
                self._enter_fault(STO_FAULT_CODE)
                return
        if self.nmt_state != 5 and self.state in cia402.ENABLED_STATES and not faulted:
            # NMT stop (or pre-operational) while enabled: the abort-connection reaction (0x6007) faults the drive
            self._enter_fault(NMT_ABORT_FAULT_CODE)
            return
        if (
            self.consumer_node_id
            and self.consumer_timeout_s > 0
            and self._last_master_hb_s is not None
            and t_s - self._last_master_hb_s > self.consumer_timeout_s
        ):
            self._last_master_hb_s = None  # one EMCY per loss; re-armed by the next station heartbeat
            if not faulted:
                self._enter_fault(HEARTBEAT_FAULT_CODE)  # heartbeat / life guard error: the station is gone, stop
                return
        fault = self.faults.active(FaultKind.DRIVE_FAULT, "drive")
        if fault is not None and fault is not self._latched_fault and not faulted:
            self._latched_fault = fault
            self._enter_fault(int(fault.param("code", 0x2310)))
        if fault is None:
            self._latched_fault = None
        if self.state is State.FAULT_REACTION_ACTIVE and self.jack.at_rest:
            self.state = State.FAULT  # transition 14
            self.transitions.append(14)
            self._send_status()
        elif self.state is State.QUICK_STOP_ACTIVE and self.jack.at_rest:
            option = int(self._od_default(0x605A))
            if 0 <= option <= 4:
                self.state = State.SWITCH_ON_DISABLED  # transition 12 (automatic after the stop)
                self.transitions.append(12)
                self._update_jack()
                self._send_status()

    def tick_operational(self, t_s: float) -> None:
        if t_s >= self._next_pdo_s:
            self._send_status()
            self._next_pdo_s += self.period_s
            if self._next_pdo_s <= t_s:
                self._next_pdo_s = next_on_grid(t_s, self.period_s)


class SimInclinometer(SimCanDevice):
    """CiA 410 single-axis inclinometer: slope at 100 Hz, 0.001 deg, preset/offset, stuck and jump faults."""

    name = "inclinometer"

    def __init__(
        self,
        network: canopen.Network,
        node_id: int,
        faults: FaultState,
        *,
        noise_deg: float = 0.003,
        seed: int = 16,
    ) -> None:
        super().__init__(network, node_id, str(EDS_DIR / "inclinometer.eds"), faults)
        self.input_rad = 0.0  # the sensor element's angle (the world sets it: true angle, lag, mounting offset)
        self.noise_deg = noise_deg
        self.seed = seed
        self._t_s = 0.0  # data time of the last tick (s)
        self._noise_k: int | None = None
        self._noise = 0.0
        self.offset = 0  # 0x6013, units 0.001 deg
        self.diff_offset = 0  # 0x6014
        self.operating = 0x02  # 0x6011: bit 1 scaling (offsets applied)
        self.counter = 0
        self.period_s = 0.01
        self._next_pdo_s = 0.0
        self._stuck_raw: int | None = None
        self.last_raw = 0
        self.node.add_write_callback(self._on_write)
        self.node.add_read_callback(self._on_read)

    def _element_raw(self) -> int:
        deg = math.degrees(self.input_rad) + self._noise_deg()
        return round(deg / 0.001)

    def _noise_deg(self) -> float:
        """The element's noise in the current output period (deg): a function of the seed and the period's
        number in data time, so it does not depend on how many reads came before (SDO reads, a late start)."""
        k = math.floor(self._t_s / self.period_s + 1e-9)
        if k != self._noise_k:
            self._noise_k = k
            self._noise = random.Random(self.seed * 1_000_003 + k).gauss(0.0, self.noise_deg)
        return self._noise

    def output_raw(self) -> int:
        raw = self._element_raw()
        if self.operating & 0x02:
            raw += self.offset + self.diff_offset
        jump = self.faults.active(FaultKind.INCLINOMETER_JUMP, "inclinometer")
        if jump is not None:
            raw += round(jump.param("jump_deg", 1.0) / 0.001)
        if self.faults.active(FaultKind.INCLINOMETER_STUCK, "inclinometer") is not None:
            if self._stuck_raw is None:
                self._stuck_raw = self.last_raw
            raw = self._stuck_raw
        else:
            self._stuck_raw = None
        return max(-32768, min(32767, raw))

    def _on_write(self, index: int, subindex: int, od: Any, data: bytes) -> None:
        with self.lock:
            if index == 0x6012:  # preset: make the current slope read the preset
                (preset,) = struct.unpack("<h", data)
                self.offset = preset - self._element_raw() - self.diff_offset
            elif index == 0x6014:
                (self.diff_offset,) = struct.unpack("<h", data)
            elif index == 0x6011:
                self.operating = data[0]

    def _on_read(self, index: int, subindex: int, od: Any) -> int | None:
        with self.lock:
            if index == 0x6010:
                return self.output_raw()
            return {0x6013: self.offset, 0x6014: self.diff_offset, 0x6011: self.operating, 0x2000: self.counter}.get(
                index
            )

    def tick(self, t_s: float) -> None:
        with self.lock:
            self._t_s = t_s
            super().tick(t_s)

    def tick_operational(self, t_s: float) -> None:
        if t_s >= self._next_pdo_s:
            self.counter = (self.counter + 1) & 0xFFFF
            raw = self.output_raw()
            self.last_raw = raw
            self._send(0x180 + self.node_id, _INCL_TPDO1.pack(raw, self.counter, 0))
            self._next_pdo_s += self.period_s
            if self._next_pdo_s <= t_s:
                self._next_pdo_s = next_on_grid(t_s, self.period_s)
