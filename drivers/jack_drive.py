"""CiA 402 jack drive (profile velocity mode) on CANopen.

PDOs (fixed, see config/eds/jack_drive.eds and docs/hardware.md):
  RPDO1 0x200+id: controlword 0x6040 (U16), target velocity 0x60FF (I32, um/s)
  TPDO1 0x180+id: statusword 0x6041 (U16), position actual 0x6064 (I32, um), status counter 0x2001 (U16)
  TPDO2 0x280+id: velocity actual 0x606C (I32, um/s), digital inputs 0x60FD (U32: bit 0 lower/home, bit 1 upper)
TPDO1+TPDO2 come every 20 ms and at once on a state change; a status is published when TPDO2 arrives.
"""

from __future__ import annotations

import logging
import struct
import threading
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import canopen

from drivers.canopen_common import HEARTBEAT_TIMEOUT_S, CanopenDevice, Clock, Stamp, describe_emcy
from drivers.cia402 import (
    CW_DISABLE_VOLTAGE,
    CW_ENABLE_OPERATION,
    CW_FAULT_RESET,
    CW_QUICK_STOP,
    CW_SHUTDOWN,
    CW_SWITCH_ON,
    SW_INTERNAL_LIMIT,
    Cia402State,
    is_fault,
    state_from_statusword,
)
from drivers.errors import ConfigurationError, DeviceFault, DeviceTimeout

logger = logging.getLogger(__name__)

DEFAULT_NODE_ID = 5
DEFAULT_EDS = str(Path(__file__).resolve().parent.parent / "config" / "eds" / "jack_drive.eds")
UM = 1e-6  # m per drive position/velocity unit
PROFILE_VELOCITY_MODE = 3
REST_POLL_S = 0.01  # clock s between two looks at the status while waiting for rest on a simulated deck's clock
REST_VELOCITY_M_S = 0.0005  # |velocity actual| that counts as at rest, m/s (the deck then moves ~0.015 deg/s)

DI_LOWER_LIMIT = 1 << 0
DI_UPPER_LIMIT = 1 << 1

_TPDO1 = struct.Struct("<HiH")
_TPDO2 = struct.Struct("<iI")
_RPDO1 = struct.Struct("<Hi")


def consumer_entry(node_id: int, timeout_ms: int) -> int:
    """The 0x1016:n entry: node id in bits 16-23, timeout in ms in bits 0-15 (values outside are refused)."""
    if not (1 <= node_id <= 127 and 1 <= timeout_ms <= 0xFFFF):
        raise ConfigurationError("drive", f"heartbeat consumer node {node_id} / {timeout_ms} ms is out of range")
    return ((node_id & 0x7F) << 16) | (timeout_ms & 0xFFFF)


@dataclass(frozen=True)
class DriveStatus:
    """One drive status sample: jack stroke position in m, velocity in m/s, limit switches, stamps."""

    statusword: int
    state: Cia402State
    position_m: float
    velocity_m_s: float
    lower_limit: bool
    upper_limit: bool
    internal_limit: bool
    stamp: Stamp

    @property
    def fault(self) -> bool:
        return is_fault(self.state)


StatusListener = Callable[[DriveStatus], None]


class JackDrive(CanopenDevice):
    """The screw-jack drive: enable, command jack velocity, stop, quick stop, fault reset."""

    def __init__(
        self,
        network: canopen.Network,
        node_id: int = DEFAULT_NODE_ID,
        *,
        clock: Clock | None = None,
        eds_path: str | None = DEFAULT_EDS,
        heartbeat_ms: int = 100,
        heartbeat_timeout_s: float = HEARTBEAT_TIMEOUT_S,
        state_timeout_s: float = 0.5,
        max_velocity_m_s: float = 0.02,
        master_node_id: int | None = None,
        master_heartbeat_ms: int = 100,
        consumer_timeout_ms: int = 300,
    ) -> None:
        """``master_node_id``: produce the station's heartbeat (0x700 + id, every ``master_heartbeat_ms``) and set
        the drive's heartbeat consumer 0x1016:1 to fault if it stops for ``consumer_timeout_ms``; None: off."""
        super().__init__(network, node_id, "drive", eds_path, clock, heartbeat_timeout_s)
        if master_node_id is not None and not (1 <= master_node_id <= 127 and master_node_id != node_id):
            raise ConfigurationError("drive", f"master node id {master_node_id} must be 1..127 and not the drive's")
        if not (isinstance(consumer_timeout_ms, int) and 1 <= consumer_timeout_ms <= 0xFFFF):
            raise ConfigurationError(
                "drive",
                f"consumer timeout {consumer_timeout_ms!r} ms does not fit 0x1016 (16 bits: 1..65535 ms)",
                "set [drive] consumer_timeout_ms to a few heartbeat periods (default 300)",
            )
        self.master_node_id = master_node_id
        self.master_heartbeat_ms = master_heartbeat_ms
        self.consumer_timeout_ms = consumer_timeout_ms
        self._next_master_hb_s = 0.0
        self._master_hb_on = False
        if max_velocity_m_s <= 0:
            raise ConfigurationError("drive", f"max_velocity_m_s must be > 0, got {max_velocity_m_s}")
        self.heartbeat_ms = heartbeat_ms
        self.state_timeout_s = state_timeout_s
        self.max_velocity_m_s = max_velocity_m_s
        self._cond = threading.Condition()
        self._statusword: int | None = None
        self._position_raw = 0
        self._status: DriveStatus | None = None
        self._listeners: list[StatusListener] = []
        self._controlword = 0
        self._target_raw = 0
        self._was_fault = False
        self._sent: list[tuple[int, int]] = []  # (controlword, target raw) history for diagnostics
        self._subscribe(0x180 + node_id, self._on_tpdo1)
        self._subscribe(0x280 + node_id, self._on_tpdo2)
        self._start_supervision()

    def _send_master_heartbeat(self) -> None:
        assert self.master_node_id is not None
        self.network.send_message(0x700 + self.master_node_id, b"\x05")
        self._next_master_hb_s = self.clock.now_s() + self.master_heartbeat_ms / 1000.0

    def _supervise(self) -> None:
        if self._master_hb_on and self.clock.now_s() >= self._next_master_hb_s:
            self._send_master_heartbeat()

    def stop_master_heartbeat(self) -> None:
        """Stop producing the station's heartbeat: the drive's consumer watchdog (0x1016) faults it within
        ``consumer_timeout_ms``. A safe-stop channel that needs nothing from the drive's transmitter."""
        self._master_hb_on = False

    def start_master_heartbeat(self) -> None:
        """Produce the station's heartbeat again (after a safe stop, before the fault reset)."""
        if self.master_node_id is not None:
            self._master_hb_on = True
            self._send_master_heartbeat()

    def _unsubscribe(self) -> None:
        self._master_hb_on = False
        super()._unsubscribe()

    # ---- configuration -------------------------------------------------------------------------------------
    def configure(self) -> None:
        """SDO set-up (heartbeat producer time, profile velocity mode), then NMT start and wait for heartbeat."""
        self.sdo_write(0x1017, self.heartbeat_ms)
        self.sdo_write(0x6060, PROFILE_VELOCITY_MODE)
        if self.master_node_id is not None:
            self._master_hb_on = True
            self._send_master_heartbeat()
            self.sdo_write(0x1016, consumer_entry(self.master_node_id, self.consumer_timeout_ms), 1)
        self.nmt_start()
        self.wait_for_heartbeat(max(1.0, 5 * self.heartbeat_ms / 1000.0))

    # ---- PDO reception -------------------------------------------------------------------------------------
    def _on_tpdo1(self, can_id: int, data: bytearray, timestamp: float) -> None:
        if len(data) != _TPDO1.size:
            self.count("bad_frames")
            return
        sw, pos, counter = _TPDO1.unpack(bytes(data))
        self._track_counter(counter)
        state = state_from_statusword(sw)
        with self._cond:
            self._statusword = sw
            self._position_raw = pos
            self._cond.notify_all()
        fault = is_fault(state)
        if fault and not self._was_fault:
            self._fault = True
            self._report("fault", DeviceFault("drive", f"drive in {state}", "clear the cause, then fault reset"))
        self._was_fault = fault

    def _on_tpdo2(self, can_id: int, data: bytearray, timestamp: float) -> None:
        if len(data) != _TPDO2.size or self._statusword is None:
            self.count("bad_frames")
            return
        vel, di = _TPDO2.unpack(bytes(data))
        sw = self._statusword
        st = DriveStatus(
            statusword=sw,
            state=state_from_statusword(sw),
            position_m=self._position_raw * UM,
            velocity_m_s=vel * UM,
            lower_limit=bool(di & DI_LOWER_LIMIT),
            upper_limit=bool(di & DI_UPPER_LIMIT),
            internal_limit=bool(sw & SW_INTERNAL_LIMIT),
            stamp=Stamp(self._sample_counter or 0, self.clock.now_s()),
        )
        self._status = st
        for cb in list(self._listeners):
            try:
                cb(st)
            except Exception:  # noqa: BLE001 - never kill the canopen thread
                logger.exception("drive status listener failed")

    def add_listener(self, callback: StatusListener) -> None:
        """``callback(status)`` on every status sample, from the canopen thread: keep it cheap."""
        self._listeners.append(callback)

    @property
    def status(self) -> DriveStatus | None:
        """The latest status sample, or None before the first."""
        return self._status

    @property
    def state(self) -> Cia402State:
        """The CiA 402 state from the latest statusword (``UNKNOWN`` before the first)."""
        sw = self._statusword
        return Cia402State.UNKNOWN if sw is None else state_from_statusword(sw)

    # ---- commands ------------------------------------------------------------------------------------------
    def _send(self, controlword: int, target_raw: int | None = None) -> None:
        if target_raw is not None:
            self._target_raw = target_raw
        self._controlword = controlword
        self._sent.append((controlword, self._target_raw))
        self.network.send_message(0x200 + self.node_id, _RPDO1.pack(controlword, self._target_raw))

    def _wait_state(self, wanted: tuple[Cia402State, ...], step: str) -> None:
        end = self.clock.now_s() + self.state_timeout_s
        with self._cond:
            while self._statusword is None or state_from_statusword(self._statusword) not in wanted:
                if self.clock.now_s() > end:
                    got = self.state
                    if is_fault(got):
                        raise DeviceFault("drive", f"{step}: drive is in {got}", "clear the cause, then fault reset")
                    raise DeviceTimeout(
                        "drive", f"{step}: expected {' or '.join(wanted)}, drive stays in {got}", "check the drive"
                    )
                self._cond.wait(0.002)

    def enable(self) -> None:
        """Shutdown 0x06 -> switch on 0x07 -> enable operation 0x0F, each waiting for its statusword state.

        Target velocity is 0 throughout. Raise ``DeviceFault`` if the drive is in FAULT (fault_reset first).
        """
        if is_fault(self.state):
            raise DeviceFault("drive", f"cannot enable: drive is in {self.state}", "fault reset first")
        self._send(CW_SHUTDOWN, 0)
        self._wait_state((Cia402State.READY_TO_SWITCH_ON,), "shutdown")
        self._send(CW_SWITCH_ON, 0)
        self._wait_state((Cia402State.SWITCHED_ON,), "switch on")
        self._send(CW_ENABLE_OPERATION, 0)
        self._wait_state((Cia402State.OPERATION_ENABLED,), "enable operation")

    def set_velocity(self, jack_m_s: float) -> None:
        """Command jack velocity in m/s (|v| <= max_velocity_m_s; positive raises the deck)."""
        if abs(jack_m_s) > self.max_velocity_m_s:
            raise ConfigurationError(
                "drive", f"jack velocity {jack_m_s:.4f} m/s exceeds the limit {self.max_velocity_m_s:.4f} m/s"
            )
        if self.state is not Cia402State.OPERATION_ENABLED:
            raise DeviceFault("drive", f"cannot move: drive is in {self.state}", "enable the drive first")
        self._send(CW_ENABLE_OPERATION, round(jack_m_s / UM))

    def stop(self) -> None:
        """Velocity 0; the drive stays enabled."""
        self._send(CW_ENABLE_OPERATION, 0)

    def quick_stop(self) -> None:
        """Quick stop 0x02: the drive brakes with its quick-stop deceleration, then disables."""
        self._send(CW_QUICK_STOP, 0)

    def disable(self) -> None:
        """Disable voltage 0x00 (motor unpowered, brake applied)."""
        self._send(CW_DISABLE_VOLTAGE, 0)

    def wait_at_rest(self, timeout_s: float, rest_m_s: float = REST_VELOCITY_M_S) -> None:
        """Wait until a status sample shows the drive not driving (any state but OPERATION ENABLED: a quick
        stop taken) and |velocity actual| <= ``rest_m_s`` (m/s). At most ``timeout_s`` of the drive's clock;
        raises ``DeviceTimeout`` saying what it last saw."""
        end, rest = self.clock.now_s() + timeout_s, rest_m_s
        gated = getattr(self.clock, "gated", False)  # a simulated deck's clock: look at each status in data time
        with self._cond:
            while True:
                st = self._status
                if st is not None and st.state is not Cia402State.OPERATION_ENABLED and abs(st.velocity_m_s) <= rest:
                    return
                if self.clock.now_s() > end:
                    seen = "no status" if st is None else f"{st.state}, {st.velocity_m_s * 1000:+.1f} mm/s"
                    raise DeviceTimeout(
                        "drive", f"the jacks are not at rest {timeout_s:.1f} s after the quick stop ({seen})"
                    )
                if gated and not getattr(self.clock, "running", True):
                    raise DeviceTimeout("drive", "the simulated deck stopped while the jacks were braking")
                if gated:
                    self._cond.release()
                    try:
                        self.clock.sleep_s(REST_POLL_S)
                    finally:
                        self._cond.acquire()
                else:
                    self._cond.wait(0.002)

    def fault_reset(self) -> None:
        """Fault reset: controlword bit 7 rising edge (0x00 then 0x80), wait for SWITCH ON DISABLED, then 0x00."""
        self._send(CW_DISABLE_VOLTAGE, 0)
        self._send(CW_FAULT_RESET, 0)
        self._wait_state((Cia402State.SWITCH_ON_DISABLED,), "fault reset")
        self._send(CW_DISABLE_VOLTAGE, 0)
        self._fault = False
        self._was_fault = False

    def last_emcy(self) -> str | None:
        """The drive's last EMCY error as text ('EMCY 0x2310 (current)'), None when it sent none."""
        codes = [e.code for e in list(self.node.emcy.log) if e.code & 0xFF00]
        return describe_emcy(codes[-1]) if codes else None

    @property
    def sent_controlwords(self) -> list[int]:
        """Every controlword sent so far (for diagnostics and tests)."""
        return [cw for cw, _ in self._sent]

    def readings(self) -> dict[str, object]:
        """Live readings for maintenance displays."""
        st = self._status
        if st is None:
            return {"state": self.state}
        return {
            "state": st.state,
            "statusword": f"0x{st.statusword:04X}",
            "position_m": round(st.position_m, 6),
            "velocity_m_s": round(st.velocity_m_s, 6),
            "lower_limit": st.lower_limit,
            "upper_limit": st.upper_limit,
            "counter": st.stamp.device_counter,
        }
