"""SimDeck: the whole simulated deck in process.

A python-can ``virtual`` bus (a unique channel per instance) with the drive, inclinometer and switch-strip
LocalNodes, the serial load-cell indicator behind a pseudo-terminal or a loopback TCP socket, and one World
stepped by a physics thread in data time. Wall time = data time / time_scale.

The station side opens its own bus on ``can_channel`` (``open_can_bus()``) and its serial port at ``serial_url``;
it reads time from ``clock`` (data time) so that stamps and timeouts are the same at any time scale.
"""

from __future__ import annotations

import logging
import math
import threading
import time
import uuid
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any

import can
import canopen

from drivers.kinematics import DeckGeometry, DeckKinematics
from sim.can_devices import SimCanDevice, SimInclinometer, SimJackDrive
from sim.clock import DUE_EPS_S, GatedVirtualBus, HandledCounter, SimClock
from sim.faults import Fault, FaultKind, FaultState
from sim.jack import Jack, JackLimits
from sim.world import InclinometerMount, PadLoadModel, PadTare, Truth, World

logger = logging.getLogger(__name__)

PAD_ORDER = ("high_front", "high_rear", "low_front", "low_rear")
# virtual time: the physics stops at every step that sent a frame, so every frame is handled at its step's data
# time (the same stamps however busy the host); at most VIRTUAL_BATCH_S of steps between two looks at the gate
VIRTUAL_QUANTUM_S = 0.001
VIRTUAL_BATCH_S = 0.01
STATION_CAN = "the station's CAN receive"


@dataclass(frozen=True)
class SimDeckConfig:
    """Everything the simulated deck needs, in SI units (the station's factory fills it from its config)."""

    geometry: DeckGeometry = field(default_factory=DeckGeometry)
    max_angle_deg: float = 7.5
    drive_node_id: int = 5
    inclinometer_node_id: int = 16
    strip_node_id: int = 32
    time_scale: float = 20.0
    step_s: float = 0.001
    jack_max_velocity_m_s: float = 0.02
    jack_max_accel_m_s2: float = 0.02
    inclinometer_offset_deg: float = 0.05
    inclinometer_tau_s: float = 0.05
    inclinometer_noise_deg: float = 0.003
    pad_tare_high_n: float = 8000.0
    pad_tare_low_n: float = 8000.0
    full_scale_n: float = 100_000.0
    loadcell_rate_hz: int = 100
    channel_map: tuple[int, int, int, int] = (0, 1, 2, 3)  # indicator channel of high_front .. low_rear
    serial: str = "pty"  # "pty" | "tcp" (socket://127.0.0.1:PORT) | "none"
    serial_port: int = 0  # TCP port for serial = "tcp" (0 = any free port)
    faults: tuple[Fault, ...] = ()
    seed: int = 0
    virtual_time: bool = False  # True: no wall-clock pacing, as fast as the station keeps up (sim/clock.py)

    def __post_init__(self) -> None:
        if not self.time_scale > 0:
            raise ValueError(f"sim time_scale must be > 0, got {self.time_scale}")
        if not 0 < self.step_s <= 0.01:
            raise ValueError(f"sim step_s must be in (0, 0.01] s, got {self.step_s}")
        if self.serial not in ("pty", "tcp", "none"):
            raise ValueError(f"sim serial must be 'pty', 'tcp' or 'none', got {self.serial!r}")


class SimDeck:
    """The simulated deck: build, ``start()``, use ``can_channel`` / ``serial_url`` / ``clock``, ``stop()``."""

    def __init__(
        self,
        config: SimDeckConfig | None = None,
        *,
        vehicle: Any = None,
        pad_load_model: PadLoadModel | None = None,
        strip_placement: Any = None,
    ) -> None:
        """``vehicle``: a sim.vehicle_motion.VehicleMotion (or None: empty deck); ``strip_placement``: where the
        strip lies (sim.vehicle_motion.StripPlacement); ``pad_load_model(world)`` -> cell loads in N."""
        self.config = cfg = config or SimDeckConfig()
        self.strip_placement = strip_placement
        self.kinematics = DeckKinematics(cfg.geometry)
        s0 = cfg.geometry.stroke_at_level_m
        upper = self.kinematics.stroke_from_angle(math.radians(cfg.max_angle_deg + 0.2))
        limits = JackLimits(
            max_velocity_m_s=cfg.jack_max_velocity_m_s,
            max_accel_m_s2=cfg.jack_max_accel_m_s2,
            lower_switch_m=s0 + 0.0005,
            upper_switch_m=upper,
            lower_stop_m=s0,
            upper_stop_m=self.kinematics.stroke_from_angle(math.radians(cfg.max_angle_deg + 0.5)),
        )
        self.faults = FaultState(cfg.faults)
        self.jack = Jack(self.kinematics, limits)
        self.world = World(
            self.kinematics,
            self.jack,
            self.faults,
            mount=InclinometerMount(math.radians(cfg.inclinometer_offset_deg), cfg.inclinometer_tau_s),
            tare=PadTare(cfg.pad_tare_high_n, cfg.pad_tare_low_n),
            vehicle=vehicle,
            pad_load_model=pad_load_model,
        )
        self.clock = SimClock(lambda: self.world.t_s, cfg.time_scale, virtual=cfg.virtual_time)
        self.can_channel = f"simdeck-{uuid.uuid4().hex[:10]}"
        self.serial_url: str | None = None
        self._bus: can.BusABC | None = None
        self.network: canopen.Network | None = None
        self.drive: SimJackDrive | None = None
        self.inclinometer: SimInclinometer | None = None
        self.strip: Any = None
        self.indicator: Any = None
        self._devices: list[SimCanDevice] = []
        self._extra_tickers: list[Any] = []
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._loadcell_faults: frozenset[tuple[str, str]] = frozenset()
        self.steps = 0
        self.physics_error: BaseException | None = None

    # ---- life cycle -----------------------------------------------------------------------------------------
    def start(self, run: bool = True) -> SimDeck:
        """Build the bus, the devices and the indicator; boot the devices; start the physics thread (if run)."""
        cfg = self.config
        self._bus = GatedVirtualBus(channel=self.can_channel, receive_own_messages=False)
        self.network = canopen.Network(self._bus)
        self.network.NOTIFIER_CYCLE = 0.1  # s: a quick shutdown of the receive thread
        self._count_handled(self.network, self._bus, "the simulated devices' CAN receive")
        self.network.connect()
        self.drive = SimJackDrive(self.network, cfg.drive_node_id, self.jack, self.faults)
        self.inclinometer = SimInclinometer(
            self.network, cfg.inclinometer_node_id, self.faults, noise_deg=cfg.inclinometer_noise_deg, seed=cfg.seed
        )
        self._devices = [self.drive, self.inclinometer]
        self.strip = self._make_strip()
        self.indicator = self._make_indicator()
        for dev in self._devices:
            dev.boot(self.world.t_s)
        if run:
            self._stop.clear()
            self.clock.running = True
            self._thread = threading.Thread(target=self._run, name="simdeck-physics", daemon=True)
            self._thread.start()
        return self

    @property
    def died_wall_s(self) -> float | None:
        """Host monotonic time the physics thread died (None while it lives)."""
        return self.clock.died_wall_s

    def _count_handled(self, network: canopen.Network, bus: GatedVirtualBus, name: str) -> None:
        if getattr(network, "notifier", None) is not None:
            raise RuntimeError("count a network's frames before it is connected (every frame it takes must count)")
        network.listeners.append(HandledCounter(bus, self.clock.poke))  # type: ignore[arg-type]  # notifier gets these
        self.clock.watch(name, bus.pending)

    def attach_station_network(self, network: canopen.Network) -> None:
        """The station's CANopen network on ``open_can_bus()``, before its ``connect()``: data time waits until
        it has handled every frame."""
        bus = network.bus
        if isinstance(bus, GatedVirtualBus):
            self._count_handled(network, bus, STATION_CAN)

    def attach_serial_reader(self, consumed_bytes: Callable[[], int]) -> None:
        """The station's load-cell reader, on a port it has just opened: virtual time waits until it consumed
        every byte the indicator writes from now on (``consumed_bytes()``: bytes read and decoded so far)."""
        ind = self.indicator
        if ind is None:
            return
        transport = ind.transport
        with ind._lock:  # no frame half written across the baseline
            if isinstance(transport, _SilentUntilAttached):
                transport.attached = True
            sent0, used0 = int(transport.sent_bytes), consumed_bytes()
        self.clock.watch(
            "the station's load-cell reader",
            lambda: int(transport.sent_bytes) - sent0 - (consumed_bytes() - used0),
        )

    def detach_station(self) -> None:
        """The station closed its side: stop waiting for it."""
        self.clock.unwatch(STATION_CAN)
        self.clock.unwatch("the station's load-cell reader")

    def _make_strip(self) -> Any:
        from sim.strip_device import StripDevice

        assert self.network is not None
        strip = StripDevice(self.network, self._closed_switches, self.config.strip_node_id)
        self._extra_tickers.append(strip)
        return strip

    def _closed_switches(self) -> Iterable[int]:
        vehicle = self.world.vehicle
        if vehicle is None or self.strip_placement is None:
            return ()
        return vehicle.closed_switches(self.strip_placement)

    def _make_indicator(self) -> Any:
        cfg = self.config
        if cfg.serial == "none":
            return None
        from sim import indicator as ind

        transport: Any
        if cfg.serial == "pty":
            fd, path = ind.open_pty_pair()
            transport = ind.FdTransport(fd)
            self.serial_url = path
        else:
            transport = ind.TcpServerTransport("127.0.0.1", cfg.serial_port)
            self.serial_url = transport.url
        if cfg.serial == "pty":  # in process: the station's hardware factory attaches its reader
            transport = _SilentUntilAttached(transport)
        return ind.SimIndicator(
            self._channel_loads,
            transport,
            rate_hz=cfg.loadcell_rate_hz,
            full_scale_n=cfg.full_scale_n,
            seed=cfg.seed,
            t0_s=self.world.t_s,
        )

    def _channel_loads(self, t_s: float) -> tuple[float, float, float, float]:
        loads = self.world.pad_loads_n()
        out = [0.0, 0.0, 0.0, 0.0]
        for value, ch in zip(loads, self.config.channel_map, strict=True):
            out[ch] = value
        return (out[0], out[1], out[2], out[3])

    def stop(self) -> None:
        """Stop the physics thread, close the devices, the indicator and the bus."""
        self._stop.set()
        self.clock.stopped()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
        for dev in self._devices:
            dev.close()
        self._devices = []
        if self.indicator is not None:
            self.indicator.close()
            self.indicator = None
        for t in self._extra_tickers:
            close = getattr(t, "close", None)
            if close is not None:
                close()
        self._extra_tickers = []
        if self.network is not None:
            self.network.disconnect()
            self.network = None
            self._bus = None

    def __enter__(self) -> SimDeck:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def open_can_bus(self) -> can.BusABC:
        """A new bus on the deck's virtual channel, for the station side (the caller shuts it down; a CANopen
        network on it should be passed to ``attach_station_network`` for virtual time)."""
        return GatedVirtualBus(channel=self.can_channel, receive_own_messages=False)

    # ---- stepping -------------------------------------------------------------------------------------------
    def advance(self, dt_s: float) -> None:
        """Step the world and the devices by dt_s of data time from the calling thread (for start(run=False))."""
        n = max(1, round(dt_s / self.config.step_s))
        for _ in range(n):
            self._step()
        if self.indicator is not None:
            self.indicator.emit(self.world.t_s)

    def _step(self) -> None:
        with self._lock:
            self.world.step(self.config.step_s)
            t = self.world.t_s
            assert self.inclinometer is not None
            self.inclinometer.input_rad = self.world.inclinometer_element_rad
            for dev in self._devices:
                dev.tick(t)
            if self.strip is not None:
                silent = self.faults.is_silent("strip")
                if silent and not self.strip.silent:
                    self.strip.go_silent()
                elif not silent and self.strip.silent:
                    self.strip.recover()
            for ticker in self._extra_tickers:
                ticker.tick(t)
            self.steps += 1

    def _apply_loadcell_faults(self) -> None:
        ind = self.indicator
        if ind is None:
            return
        active: set[tuple[str, str]] = set()
        for kind in (
            FaultKind.LOADCELL_DEAD,
            FaultKind.LOADCELL_SATURATED,
            FaultKind.LOADCELL_NOISY,
            FaultKind.SERIAL_CRC_ERRORS,
            FaultKind.SERIAL_DROPOUT,
            FaultKind.DEVICE_SILENT,
        ):
            for f in self.faults.all():
                if f.kind is kind and f.active_at(self.world.t_s):
                    if kind is FaultKind.DEVICE_SILENT and f.target != "loadcells":
                        continue
                    active.add((kind.value, f.target))
        frozen = frozenset(active)
        if frozen == self._loadcell_faults:
            return
        self._loadcell_faults = frozen
        ind.clear_faults()
        ind.set_silent(False)
        for kind_name, target in frozen:
            kind = FaultKind(kind_name)
            fault = self.faults.active(kind, target)
            if fault is None:
                continue
            if kind is FaultKind.DEVICE_SILENT or kind is FaultKind.SERIAL_DROPOUT:
                ind.set_silent(True)
            elif kind is FaultKind.SERIAL_CRC_ERRORS:
                ind.set_crc_error_rate(fault.param("rate", 0.2))
            else:
                ch = self._channel_of(target)
                if kind is FaultKind.LOADCELL_DEAD:
                    ind.set_dead(ch, "fault")
                elif kind is FaultKind.LOADCELL_SATURATED:
                    ind.set_saturated(ch, True)
                else:
                    ind.set_noise(ch, fault.param("sigma_n", 2000.0))

    def _channel_of(self, target: str) -> int:
        if target in PAD_ORDER:
            return self.config.channel_map[PAD_ORDER.index(target)]
        return int(target)  # sim.faults.Fault only lets "0".."3" through

    def _run(self) -> None:
        """Step in data time. Wall-paced: no faster than ``time_scale`` x the wall clock; virtual: as fast as the
        host allows (``_run_virtual``). Either way the clock's gate holds the physics until the station has caught
        up (sim/clock.py), so a slow host makes data time fall behind the wall clock instead of starving the
        station."""
        cfg = self.config
        if cfg.virtual_time:
            self._run_virtual()
            return
        clock = self.clock
        wall0 = time.monotonic()
        t0 = self.world.t_s
        max_steps = max(1, round(0.01 / cfg.step_s))  # at most 10 ms of data time per pass, then yield
        try:
            while not self._stop.is_set():
                pass_start = time.monotonic()
                target = t0 + (pass_start - wall0) * cfg.time_scale
                limit = clock.horizon_s(self.world.t_s)
                n = 0
                while (
                    n < max_steps and self.world.t_s + cfg.step_s / 2 <= target and self.world.t_s < limit - DUE_EPS_S
                ):
                    self._step()
                    n += 1
                gated = self.world.t_s >= limit - DUE_EPS_S and self.world.t_s + cfg.step_s / 2 <= target
                if n:
                    self._apply_loadcell_faults()
                    if self.indicator is not None:
                        self.indicator.emit(self.world.t_s)
                    clock.advanced()
                elif self.indicator is not None:
                    self.indicator.service()
                if n >= max_steps or gated:  # behind: data time falls behind the wall, no burst
                    wall0 = time.monotonic()
                    t0 = self.world.t_s
                if gated:
                    clock.wait_for_station()
                else:  # leave the station's threads at least ~25 % of the time
                    time.sleep(max(0.0005, 0.3 * (time.monotonic() - pass_start)))
        except BaseException as exc:  # noqa: BLE001 - recorded for the owner: a dead physics thread must be seen
            logger.exception("simulated deck physics thread died")
            self.physics_error = exc
            self._die()

    def _run_virtual(self) -> None:
        """Virtual data time, stepped as discrete events: the physics runs its 1 ms steps back to back, without a
        look at the gate, until a step sent a frame, a sleeper is due or an indicator frame is due; then the gate
        holds until the station has handled that step. The same steps and the same frames at the same data times
        as one step per gate round, with far fewer hand-overs."""
        clock = self.clock
        bus = self._bus if isinstance(self._bus, GatedVirtualBus) else None
        ind = self.indicator
        step_s = self.config.step_s
        max_steps = max(1, round(VIRTUAL_BATCH_S / step_s))
        idle = True
        try:
            while not self._stop.is_set():
                limit = clock.horizon_s(self.world.t_s)
                if self.world.t_s >= limit - DUE_EPS_S:
                    if idle and ind is not None:  # nothing moved for a moment: someone may wait for a reply
                        ind.service()
                    idle = not clock.wait_for_station()
                    continue
                idle = False
                sent0 = bus.sent if bus is not None else 0
                changes0 = clock.changes
                n = 0
                while n < max_steps and self.world.t_s < limit - DUE_EPS_S:
                    self._step()
                    n += 1
                    if bus is not None and bus.sent != sent0:
                        break  # the station handles this step's frames at this step's data time
                    if clock.changes != changes0:
                        break  # a sleeper, a hold or a consumer came meanwhile (a thread off the gate)
                    if ind is not None and ind.due(self.world.t_s):
                        break
                self._apply_loadcell_faults()
                if ind is not None:
                    if ind.due(self.world.t_s):
                        # the angle and drive frames of this step first: a load frame always meets the deck
                        # state of its own step at the station
                        clock.wait_consumed((STATION_CAN,))
                    ind.emit(self.world.t_s)
                if clock.due(self.world.t_s):
                    # then the threads due now, on a station that has handled the step's frames and the commands
                    # they gave: they see the same station in every run
                    clock.wait_settled()
                    clock.advanced()
        except BaseException as exc:  # noqa: BLE001 - recorded for the owner: a dead physics thread must be seen
            logger.exception("simulated deck physics thread died")
            self.physics_error = exc
            self._die()

    def _die(self) -> None:
        """The physics is gone: every device falls silent (the station sees lost devices, never frozen ones)."""
        self.clock.died_wall_s = time.monotonic()
        self.clock.stopped()
        for dev in self._devices:
            try:
                with dev.lock:
                    dev._set_silent(True)
            except Exception:  # noqa: BLE001 - silence the others anyway
                logger.exception("could not silence the simulated %s", dev.name)
        if self.strip is not None and not self.strip.silent:
            self.strip.go_silent()
        if self.indicator is not None:
            self.indicator.set_silent(True)

    # ---- instructor / tests ---------------------------------------------------------------------------------
    def inject(self, fault: Fault) -> Fault:
        """Inject a fault now (or at its start time)."""
        return self.faults.inject(fault)

    def clear_faults(self, kind: FaultKind | None = None, target: str | None = None) -> None:
        self.faults.clear(kind, target)

    def truth(self) -> Truth:
        """The world's true values now."""
        with self._lock:
            return self.world.truth()

    def wait_data_time(self, dt_s: float, timeout_wall_s: float = 30.0) -> None:
        """Block until dt_s of data time has passed (the physics thread must run)."""
        end_t = self.world.t_s + dt_s
        deadline = time.monotonic() + timeout_wall_s
        while self.world.t_s < end_t:
            if self.physics_error is not None:
                raise RuntimeError("simulated deck physics thread died") from self.physics_error
            if time.monotonic() > deadline:
                raise TimeoutError(f"data time did not advance by {dt_s} s within {timeout_wall_s} s of wall time")
            time.sleep(0.001)


class _SilentUntilAttached:
    """The indicator's line in virtual time: frames written before the station's reader is attached are lost,
    as on a line nobody listens to (the port's open flushes them anyway), so bytes sent and bytes consumed
    count from the same moment. Commands from the station pass at any time."""

    def __init__(self, inner: Any) -> None:
        self.inner = inner
        self.attached = False
        self.sent_bytes = 0

    def send(self, data: bytes) -> None:
        if not self.attached:
            return
        before = int(self.inner.sent_bytes)
        self.inner.send(data)
        self.sent_bytes += int(self.inner.sent_bytes) - before

    def receive(self) -> bytes:
        return bytes(self.inner.receive())

    def close(self) -> None:
        self.inner.close()

    def __getattr__(self, name: str) -> Any:
        return getattr(self.inner, name)
