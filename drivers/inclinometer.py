"""CiA 410 deck inclinometer on CANopen.

TPDO1 0x180+id every 10 ms: slope long16 0x6010 (I16, units of 0.001 deg), sample counter 0x2000 (U16),
sensor status 0x2001 (U8, bit 0 sensor fault). zero() writes the preset 0x6012 = 0 on a level deck.
The driver flags a stuck sensor (the same raw value for ``stuck_samples`` samples: real sensor noise makes that
improbable) and a jump (a step larger than ``max_step_rad`` between consecutive samples).
"""

from __future__ import annotations

import logging
import math
import struct
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import canopen

from drivers.canopen_common import HEARTBEAT_TIMEOUT_S, CanopenDevice, Clock, Stamp
from drivers.errors import DeviceFault, ProtocolError

logger = logging.getLogger(__name__)

DEFAULT_NODE_ID = 16
DEFAULT_EDS = str(Path(__file__).resolve().parent.parent / "config" / "eds" / "inclinometer.eds")
RESOLUTION_DEG = 0.001
RAD_PER_UNIT = math.radians(RESOLUTION_DEG)
STATUS_SENSOR_FAULT = 0x01

_TPDO1 = struct.Struct("<hHB")


@dataclass(frozen=True)
class AngleReading:
    """One inclinometer sample: deck angle in rad (positive = high side up) and stamps."""

    angle_rad: float
    raw: int
    sensor_fault: bool
    stamp: Stamp


AngleListener = Callable[[AngleReading], None]


class Inclinometer(CanopenDevice):
    """The deck inclinometer: latest angle, listeners, zero on a level deck, health."""

    def __init__(
        self,
        network: canopen.Network,
        node_id: int = DEFAULT_NODE_ID,
        *,
        clock: Clock | None = None,
        eds_path: str | None = DEFAULT_EDS,
        heartbeat_ms: int = 100,
        heartbeat_timeout_s: float = HEARTBEAT_TIMEOUT_S,
        stuck_samples: int = 25,
        max_step_rad: float = math.radians(0.2),
    ) -> None:
        super().__init__(network, node_id, "inclinometer", eds_path, clock, heartbeat_timeout_s)
        self.heartbeat_ms = heartbeat_ms
        self.stuck_samples = stuck_samples
        self.max_step_rad = max_step_rad
        self._reading: AngleReading | None = None
        self._listeners: list[AngleListener] = []
        self._same = 0
        self._stuck = False
        self._sensor_fault = False
        self._skip_step_check = False
        self._subscribe(0x180 + node_id, self._on_tpdo1)
        self._start_supervision()

    def configure(self) -> None:
        """SDO set-up (heartbeat producer time, resolution 0.001 deg), then NMT start and wait for heartbeat."""
        self.sdo_write(0x1017, self.heartbeat_ms)
        self.sdo_write(0x6000, 1)
        self.nmt_start()
        self.wait_for_heartbeat(max(1.0, 5 * self.heartbeat_ms / 1000.0))

    def zero(self) -> float:
        """Zero the sensor on a level deck (preset 0x6012 = 0); return the new offset 0x6013 in rad."""
        self._skip_step_check = True  # the output steps by the offset change: not a jump
        self.sdo_write(0x6012, 0)
        offset = int(self.sdo_read(0x6013))
        logger.info("inclinometer zeroed: offset %d x 0.001 deg", offset)
        return offset * RAD_PER_UNIT

    def _on_tpdo1(self, can_id: int, data: bytearray, timestamp: float) -> None:
        if len(data) != _TPDO1.size:
            self._report("bad_frames", ProtocolError("inclinometer", f"TPDO1 of {len(data)} bytes, expected 5"))
            return
        raw, counter, status = _TPDO1.unpack(bytes(data))
        now = self.clock.now_s()
        prev = self._reading
        self._track_counter(counter)
        reading = AngleReading(raw * RAD_PER_UNIT, raw, bool(status & STATUS_SENSOR_FAULT), Stamp(counter, now))
        self._check(prev, reading)
        self._reading = reading
        for cb in list(self._listeners):
            try:
                cb(reading)
            except Exception:  # noqa: BLE001 - never kill the canopen thread
                logger.exception("inclinometer listener failed")

    def _check(self, prev: AngleReading | None, cur: AngleReading) -> None:
        if cur.sensor_fault and not self._sensor_fault:
            self._fault = True
            self._report("sensor_fault", DeviceFault("inclinometer", "sensor reports a fault", "replace the sensor"))
        self._sensor_fault = cur.sensor_fault
        if prev is None:
            return
        if self._skip_step_check:
            self._skip_step_check = False
        elif abs(cur.angle_rad - prev.angle_rad) > self.max_step_rad:
            self._report(
                "jumps",
                DeviceFault(
                    "inclinometer",
                    f"angle jumped by {math.degrees(cur.angle_rad - prev.angle_rad):.3f} deg in one sample",
                    "check the sensor mounting and cable",
                ),
            )
        if cur.raw == prev.raw:
            self._same += 1
            if self._same + 1 >= self.stuck_samples and not self._stuck:
                self._stuck = True
                self._fault = True
                self._report(
                    "stuck",
                    DeviceFault(
                        "inclinometer",
                        f"angle frozen at {math.degrees(cur.angle_rad):.3f} deg for {self._same + 1} samples",
                        "the sensor is stuck: do not tilt; replace the sensor",
                    ),
                )
        else:
            self._same = 0
            if self._stuck:
                self._stuck = False
                self._fault = self._sensor_fault
                logger.info("inclinometer: angle moves again")

    def add_listener(self, callback: AngleListener) -> None:
        """``callback(reading)`` on every sample, from the canopen thread: keep it cheap."""
        self._listeners.append(callback)

    @property
    def reading(self) -> AngleReading | None:
        """The latest sample, or None before the first."""
        return self._reading

    @property
    def angle_rad(self) -> float | None:
        """The latest deck angle in rad, or None before the first sample."""
        r = self._reading
        return None if r is None else r.angle_rad

    @property
    def stuck(self) -> bool:
        return self._stuck

    def readings(self) -> dict[str, object]:
        """Live readings for maintenance displays."""
        r = self._reading
        if r is None:
            return {}
        return {
            "angle_deg": round(math.degrees(r.angle_rad), 4),
            "counter": r.stamp.device_counter,
            "sensor_fault": r.sensor_fault,
            "stuck": self._stuck,
        }
