"""Shared CANopen helpers: clock, heartbeat watchdog, EMCY listener, identity read, stamped readings.

Every driver takes an already-open ``canopen.Network`` and a ``Clock``. On real hardware the clock is the host's
monotonic clock; the simulated deck passes its data-time clock so that timeouts and stamps are in data time at any
time scale.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from contextlib import AbstractContextManager, nullcontext
from dataclasses import dataclass, field
from typing import Any, Protocol

import canopen
from canopen.emcy import EmcyError
from canopen.sdo.exceptions import SdoAbortedError, SdoCommunicationError

from drivers.errors import ConfigurationError, DeviceError, DeviceFault, DeviceTimeout, HeartbeatLost, ProtocolError

logger = logging.getLogger(__name__)

HEARTBEAT_PERIOD_S = 0.1
HEARTBEAT_TIMEOUT_S = 0.25  # 2.5 periods: a silent device is reported within three heartbeat periods
WATCHDOG_CHECK_S = 0.01

NMT_STATE_NAMES = {
    0: "INITIALISING",
    4: "STOPPED",
    5: "OPERATIONAL",
    127: "PRE-OPERATIONAL",
}

# Human-readable EMCY error code classes (CiA 301 table 21, the high byte).
EMCY_CLASSES = {
    0x00: "error reset / no error",
    0x10: "generic error",
    0x20: "current",
    0x21: "current, device input side",
    0x22: "current inside the device",
    0x23: "current, device output side",
    0x30: "voltage",
    0x40: "temperature",
    0x50: "device hardware",
    0x60: "device software",
    0x70: "additional modules",
    0x71: "motor",
    0x73: "sensor",
    0x80: "monitoring",
    0x81: "communication",
    0x82: "protocol error",
    0x90: "external error",
    0xFF: "device specific",
}


class Clock(Protocol):
    """Time source in seconds. ``sleep_s`` waits ``dt_s`` of this clock's time."""

    def now_s(self) -> float: ...

    def sleep_s(self, dt_s: float) -> None: ...


def timekeeping(clock: Any) -> AbstractContextManager[Any]:
    """``with timekeeping(clock):`` around a thread's periodic loop on ``clock.sleep_s``: a simulated deck's
    virtual clock then waits for the thread's work at each wake-up (sim/clock.py); other clocks ignore it."""
    participant = getattr(clock, "participant", None)
    return participant() if callable(participant) else nullcontext()


class MonotonicClock:
    """The host's monotonic clock (real hardware)."""

    def now_s(self) -> float:
        return time.monotonic()

    def sleep_s(self, dt_s: float) -> None:
        time.sleep(max(0.0, dt_s))


class ScaledClock:
    """Host monotonic time times ``time_scale``: data time of a simulated deck run in another process."""

    def __init__(self, time_scale: float) -> None:
        if not time_scale > 0:
            raise ValueError(f"time_scale must be > 0, got {time_scale}")
        self.time_scale = time_scale
        self._t0 = time.monotonic()

    def now_s(self) -> float:
        return (time.monotonic() - self._t0) * self.time_scale

    def sleep_s(self, dt_s: float) -> None:
        time.sleep(max(0.0, dt_s / self.time_scale))


@dataclass(frozen=True)
class Stamp:
    """Device counter (or device time) and host receive time in s of the driver's clock."""

    device_counter: int
    host_time_s: float


@dataclass(frozen=True)
class Identity:
    """Identity object 0x1018 and device name 0x1008."""

    vendor_id: int
    product_code: int
    revision: int
    serial: int
    device_name: str

    def as_dict(self) -> dict[str, Any]:
        return {
            "vendor_id": f"0x{self.vendor_id:08X}",
            "product_code": f"0x{self.product_code:08X}",
            "revision": f"0x{self.revision:08X}",
            "serial": self.serial,
            "device_name": self.device_name,
        }


@dataclass
class DeviceHealth:
    """Snapshot of a device's link health; ``errors`` counts events by kind."""

    device: str
    node_id: int
    nmt_state: str = "UNKNOWN"
    heartbeat_age_s: float | None = None
    heartbeat_ok: bool = False
    fault: bool = False
    last_error: str | None = None
    errors: dict[str, int] = field(default_factory=dict)

    @property
    def healthy(self) -> bool:
        return self.heartbeat_ok and not self.fault and self.nmt_state == "OPERATIONAL"

    def as_dict(self) -> dict[str, Any]:
        return {
            "device": self.device,
            "node_id": self.node_id,
            "healthy": self.healthy,
            "nmt_state": self.nmt_state,
            "heartbeat_age_s": None if self.heartbeat_age_s is None else round(self.heartbeat_age_s, 4),
            "heartbeat_ok": self.heartbeat_ok,
            "fault": self.fault,
            "last_error": self.last_error,
            "errors": dict(self.errors),
        }


ErrorListener = Callable[[DeviceError], None]


def describe_emcy(code: int) -> str:
    """A short text for an EMCY error code."""
    return f"EMCY 0x{code:04X} ({EMCY_CLASSES.get(code >> 8, EMCY_CLASSES.get((code >> 12) << 4, 'unknown'))})"


def counter_delta(previous: int, current: int, modulo: int = 1 << 16) -> int:
    """Steps from ``previous`` to ``current`` of a wrapping counter, in (-modulo/2, modulo/2]."""
    d = (current - previous) % modulo
    return d - modulo if d > modulo // 2 else d


class CanopenDevice:
    """Common part of a CANopen device driver: remote node, heartbeat watchdog, EMCY, error counters.

    Subclasses call ``_start_supervision()`` once subscribed. Errors are counted, logged and passed to error
    listeners (from the canopen thread or the watchdog thread: keep listeners cheap).

    A node the station has started (``nmt_start``, normally from ``configure()``) that reboots (power loss, a
    watchdog reset) announces itself with its boot-up message and comes back PRE-OPERATIONAL with its defaults:
    the driver resynchronises its counters (``_on_bootup``) and runs ``configure()`` again on a thread of its own
    (SDO set-up, NMT start), unless the station stopped the node on purpose (``nmt_stop``).
    """

    restart_on_bootup = True

    def __init__(
        self,
        network: canopen.Network,
        node_id: int,
        device: str,
        eds_path: str | None,
        clock: Clock | None = None,
        heartbeat_timeout_s: float = HEARTBEAT_TIMEOUT_S,
    ) -> None:
        if not 1 <= node_id <= 127:
            raise ConfigurationError(device, f"node id {node_id} is outside 1..127", "fix the station configuration")
        self.network = network
        self.node_id = node_id
        self.device = device
        self.clock: Clock = clock or MonotonicClock()
        self.heartbeat_timeout_s = heartbeat_timeout_s
        od: Any = eds_path if eds_path is not None else canopen.ObjectDictionary()
        self.node = canopen.RemoteNode(node_id, od)
        self.node.sdo.RESPONSE_TIMEOUT = 0.5
        network.add_node(self.node)
        self._lock = threading.Lock()
        self._errors: dict[str, int] = {}
        self._last_error: str | None = None
        self._error_listeners: list[ErrorListener] = []
        self._last_heartbeat_s: float | None = None
        self._nmt_state = "UNKNOWN"
        self._heartbeat_lost = False
        self._fault = False
        self._stop = threading.Event()
        self._watchdog: threading.Thread | None = None
        self._subscriptions: list[tuple[int, Any]] = []
        self._sample_counter: int | None = None
        self._started = False  # the station wants the node OPERATIONAL (NMT start sent, no NMT stop since)
        self._restarting = False
        self.node.nmt.add_heartbeat_callback(self._on_heartbeat)
        self.node.emcy.add_callback(self._on_emcy)

    def _subscribe(self, cob_id: int, callback: Any) -> None:
        """Receive frames of ``cob_id``; dropped again by close()."""
        self.network.subscribe(cob_id, callback)
        self._subscriptions.append((cob_id, callback))

    def _track_counter(self, counter: int) -> None:
        """Count lost and reordered samples from the device's 16-bit sample counter."""
        if self._sample_counter is not None:
            d = counter_delta(self._sample_counter, counter)
            if d > 1:
                self.count("lost_samples", d - 1)
            elif d <= 0:
                self.count("reordered_samples")
        self._sample_counter = counter

    # ---- errors -------------------------------------------------------------------------------------------
    def add_error_listener(self, callback: ErrorListener) -> None:
        """``callback(error)`` for every detected error (lost heartbeat, EMCY, fault, protocol error)."""
        self._error_listeners.append(callback)

    def _report(self, kind: str, error: DeviceError) -> None:
        with self._lock:
            self._errors[kind] = self._errors.get(kind, 0) + 1
            self._last_error = error.user_message
        logger.warning("%s", error.user_message)
        for cb in list(self._error_listeners):
            try:
                cb(error)
            except Exception:  # noqa: BLE001 - a listener must not kill the canopen thread
                logger.exception("error listener failed")

    def count(self, kind: str, n: int = 1) -> None:
        """Count an event without reporting it as an error (e.g. reordered samples)."""
        with self._lock:
            self._errors[kind] = self._errors.get(kind, 0) + n

    # ---- heartbeat ----------------------------------------------------------------------------------------
    def _on_heartbeat(self, state: int) -> None:
        now = self.clock.now_s()
        with self._lock:
            self._last_heartbeat_s = now
            self._nmt_state = NMT_STATE_NAMES.get(state, f"UNKNOWN({state})")
            recovered = self._heartbeat_lost
            self._heartbeat_lost = False
        if recovered:
            logger.info("%s: heartbeat back", self.device)
        if state == 0:
            self.count("bootups")
            self._on_bootup()
            self._restart_after_bootup()

    def _on_bootup(self) -> None:
        """Hook (canopen thread, keep it cheap): the node rebooted; its counters start again."""
        self._sample_counter = None

    def _restart_after_bootup(self) -> None:
        configure = getattr(self, "configure", None)
        with self._lock:
            if not (self.restart_on_bootup and self._started and callable(configure)) or self._restarting:
                return
            self._restarting = True

        def restart() -> None:
            try:
                logger.warning("%s: node %d rebooted: configuring and starting it again", self.device, self.node_id)
                configure()
                self.count("restarts")
            except DeviceError as exc:
                self._report("restart_failed", exc)
            except Exception as exc:  # noqa: BLE001 - reported, never raised on a helper thread
                self._report("restart_failed", DeviceError(self.device, f"restart after boot-up failed: {exc}"))
            finally:
                with self._lock:
                    self._restarting = False

        threading.Thread(target=restart, name=f"{self.device}-restart", daemon=True).start()

    def _check_heartbeat(self) -> None:
        now = self.clock.now_s()
        with self._lock:
            last = self._last_heartbeat_s
            lost = last is not None and not self._heartbeat_lost and now - last > self.heartbeat_timeout_s
            if lost:
                self._heartbeat_lost = True
        if lost:
            self._report(
                "heartbeat_lost",
                HeartbeatLost(
                    self.device,
                    f"no heartbeat from node {self.node_id} for {now - (last or now):.3f} s",
                    "check the CAN cable, termination and the device's power",
                ),
            )

    def _start_supervision(self) -> None:
        if self._watchdog is not None:
            return
        self._watchdog = threading.Thread(target=self._watch, name=f"{self.device}-watchdog", daemon=True)
        self._watchdog.start()

    def _watch(self) -> None:
        with timekeeping(self.clock):
            while not self._stop.is_set():
                try:
                    self._check_heartbeat()
                    self._supervise()
                except Exception:  # noqa: BLE001 - keep watching
                    logger.exception("%s watchdog", self.device)
                self.clock.sleep_s(WATCHDOG_CHECK_S)

    def _supervise(self) -> None:
        """Hook for subclasses: periodic checks in the watchdog thread."""

    def wait_for_heartbeat(self, timeout_s: float = 1.0) -> None:
        """Wait (in clock time) for a first heartbeat; raise ``DeviceTimeout`` if none comes."""
        end = self.clock.now_s() + timeout_s
        while self._last_heartbeat_s is None:
            if self.clock.now_s() > end:
                raise DeviceTimeout(
                    self.device,
                    f"no heartbeat from node {self.node_id} within {timeout_s:.2f} s",
                    "is the device powered, on this bus, and at this node id?",
                )
            self.clock.sleep_s(0.005)

    # ---- EMCY ---------------------------------------------------------------------------------------------
    def _on_emcy(self, err: EmcyError) -> None:
        if err.code == 0:
            logger.info("%s: EMCY error reset", self.device)
            return
        self._fault = True
        self._report("emcy", DeviceFault(self.device, describe_emcy(err.code), "see the device's fault log"))

    # ---- SDO ----------------------------------------------------------------------------------------------
    def sdo_read(self, index: int, subindex: int = 0) -> Any:
        """Read an object by SDO; raise ``DeviceTimeout`` or ``ProtocolError``."""
        try:
            var = self.node.sdo[index] if subindex == 0 and not _is_compound(self.node, index) else None
            if var is None:
                var = self.node.sdo[index][subindex]
            return var.raw
        except SdoCommunicationError as exc:
            raise DeviceTimeout(self.device, f"no SDO answer reading 0x{index:04X}:{subindex}", str(exc)) from exc
        except SdoAbortedError as exc:
            raise ProtocolError(self.device, f"SDO read of 0x{index:04X}:{subindex} aborted: {exc}") from exc

    def sdo_write(self, index: int, value: Any, subindex: int = 0) -> None:
        """Write an object by SDO; raise ``DeviceTimeout`` or ``ProtocolError``."""
        try:
            var = self.node.sdo[index] if subindex == 0 and not _is_compound(self.node, index) else None
            if var is None:
                var = self.node.sdo[index][subindex]
            var.raw = value
        except SdoCommunicationError as exc:
            raise DeviceTimeout(self.device, f"no SDO answer writing 0x{index:04X}:{subindex}", str(exc)) from exc
        except SdoAbortedError as exc:
            raise ProtocolError(self.device, f"SDO write of 0x{index:04X}:{subindex} aborted: {exc}") from exc

    def read_identity(self) -> Identity:
        """Read 0x1018:1..4 and 0x1008 by SDO."""
        return Identity(
            vendor_id=int(self.sdo_read(0x1018, 1)),
            product_code=int(self.sdo_read(0x1018, 2)),
            revision=int(self.sdo_read(0x1018, 3)),
            serial=int(self.sdo_read(0x1018, 4)),
            device_name=str(self.sdo_read(0x1008)),
        )

    def nmt_start(self) -> None:
        """NMT start remote node (OPERATIONAL); a reboot of the node is followed by a restart from now on."""
        self._started = True
        self.network.send_message(0x000, bytes([0x01, self.node_id]))

    def nmt_stop(self) -> None:
        """NMT stop remote node (STOPPED): a CiA 402 drive leaves OPERATIONAL and runs its abort-connection
        reaction (0x6007); the frame needs nothing from the device's own transmitter. A stopped node that reboots
        is not started again (until the next ``nmt_start``)."""
        self._started = False
        self.network.send_message(0x000, bytes([0x02, self.node_id]))

    # ---- health -------------------------------------------------------------------------------------------
    def health(self) -> DeviceHealth:
        now = self.clock.now_s()
        with self._lock:
            last = self._last_heartbeat_s
            age = None if last is None else now - last
            return DeviceHealth(
                device=self.device,
                node_id=self.node_id,
                nmt_state=self._nmt_state,
                heartbeat_age_s=age,
                heartbeat_ok=age is not None and age <= self.heartbeat_timeout_s,
                fault=self._fault,
                last_error=self._last_error,
                errors=dict(self._errors),
            )

    def close(self) -> None:
        """Stop the watchdog and detach from the network (the network itself stays open)."""
        self._stop.set()
        if self._watchdog is not None:
            self._watchdog.join(timeout=2.0)
            self._watchdog = None
        self._unsubscribe()
        if self.node_id in self.network:
            del self.network[self.node_id]

    def _unsubscribe(self) -> None:
        for cob_id, callback in self._subscriptions:
            self.network.unsubscribe(cob_id, callback)
        self._subscriptions.clear()


def _is_compound(node: canopen.RemoteNode, index: int) -> bool:
    od = node.object_dictionary
    if index not in od:
        return False
    return isinstance(od[index], (canopen.objectdictionary.ODRecord, canopen.objectdictionary.ODArray))
