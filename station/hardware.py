"""The hardware factory: ``build_hardware(config, sim=...)`` -> DeckHardware (drivers on real or simulated wires).

``[hardware] kind = "sim"`` (or ``sim=True``) builds a SimDeck in process and connects the same drivers to its
virtual CAN bus and pseudo-terminal; ``"canopen+serial"`` opens the configured python-can interface and serial
port. This is the only module outside sim/ and tests that imports sim.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from typing import Any, Protocol

import can
import canopen
import serial

from drivers.canopen_common import Clock, MonotonicClock, ScaledClock
from drivers.cia402 import Cia402State
from drivers.inclinometer import Inclinometer
from drivers.jack_drive import JackDrive
from drivers.kinematics import DeckGeometry, DeckKinematics
from drivers.loadcells import ChannelMap, LoadCells
from drivers.strip_decoder import StripGeometry
from drivers.switch_strip import SwitchStrip
from station.config import StationConfig
from station.errors import UserFacingError

logger = logging.getLogger(__name__)
# host seconds a data-time watchdog of the simulated deck allows at least: a pseudo-terminal's or a busy
# process's latency spikes past 100 ms under load
SIM_HOST_FLOOR_S = 0.25


class HardwareError(RuntimeError, UserFacingError):
    """The station cannot reach its devices; ``user_message`` says which and what to do."""

    def __init__(self, message: str) -> None:
        super().__init__(message)
        self.user_message = message


def deck_geometry(config: StationConfig) -> DeckGeometry:
    d = config.deck
    return DeckGeometry(d.lever_arm_m, d.jack_base_x_m, d.jack_base_y_m, d.stroke_at_level_m)


class SafeStopOutput(Protocol):
    """A hardware output that stops the jacks without the CAN bus (the drive's STO input or a contactor in its
    power feed; docs/hardware.md says what to wire). ``trip`` must be quick and must not raise for a mere
    report; ``active`` is what was last commanded."""

    name: str
    wired: bool

    @property
    def active(self) -> bool: ...

    def trip(self, reason: str) -> None: ...

    def release(self) -> None: ...


class NoSafeStopOutput:
    """No safe-stop output is wired: a trip can only use the CAN channels (logged as such on every trip)."""

    name = "none"
    wired = False

    def __init__(self) -> None:
        self._active = False

    @property
    def active(self) -> bool:
        return self._active

    def trip(self, reason: str) -> None:
        self._active = True
        logger.error("safe stop (%s): no hardware safe-stop output is wired; only CAN channels were used", reason)

    def release(self) -> None:
        self._active = False


class SimSafeStopOutput:
    """The simulated deck's safe-stop wire: the output drives the simulated drive's STO input."""

    name = "sim STO"
    wired = True

    def __init__(self, deck: Any) -> None:
        self._deck = deck
        self._active = False

    @property
    def active(self) -> bool:
        return self._active

    def trip(self, reason: str) -> None:
        self._active = True
        drive = self._deck.drive
        if drive is not None:
            drive.set_sto(True)
        logger.warning("safe stop (%s): STO output of the simulated drive de-energised", reason)

    def release(self) -> None:
        self._active = False
        drive = self._deck.drive
        if drive is not None:
            drive.set_sto(False)


@dataclass
class DeckHardware:
    """The four device drivers, the deck kinematics, the clock all stamps use, and the SimDeck (or None)."""

    drive: JackDrive
    inclinometer: Inclinometer
    strip: SwitchStrip
    loadcells: LoadCells
    kinematics: DeckKinematics
    clock: Clock
    network: canopen.Network
    sim: Any = None  # sim.deck.SimDeck when simulated
    safe_stop: SafeStopOutput = field(default_factory=NoSafeStopOutput)
    _serial: Any = field(default=None, repr=False)
    _closed: bool = field(default=False, repr=False)

    def devices(self) -> dict[str, Any]:
        return {
            "drive": self.drive,
            "inclinometer": self.inclinometer,
            "strip": self.strip,
            "loadcells": self.loadcells,
        }

    def close(self) -> None:
        """Leave the drive disabled, stop every driver, close the port and bus, stop the SimDeck."""
        if self._closed:
            return
        self._closed = True
        if self.sim is not None:
            self.sim.detach_station()  # virtual time no longer waits for a station that is closing
        try:
            if self.drive.state not in (Cia402State.UNKNOWN, Cia402State.SWITCH_ON_DISABLED):
                self.drive.disable()
        except Exception:  # noqa: BLE001 - closing must go on whatever the bus does
            logger.exception("could not disable the drive on close")
        self.loadcells.stop()
        for dev in (self.drive, self.inclinometer, self.strip):
            dev.close()
        if self._serial is not None:
            self._serial.close()
        self.network.disconnect()
        if self.sim is not None:
            self.sim.stop()

    def __enter__(self) -> DeckHardware:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def sim_deck_config(
    config: StationConfig,
    time_scale: float | None = None,
    serial_mode: str = "pty",
    serial_port: int = 0,
    virtual_time: bool = False,
) -> Any:
    """The SimDeckConfig (sim.deck) that matches a station config. ``virtual_time``: the deck's data time
    advances only as fast as the station keeps up (tests, headless runs; docs/hardware.md), else it is paced
    by the wall clock at ``time_scale``."""
    from sim.deck import SimDeckConfig

    return SimDeckConfig(
        geometry=deck_geometry(config),
        max_angle_deg=config.deck.max_angle_deg,
        drive_node_id=config.drive.node_id,
        inclinometer_node_id=config.inclinometer.node_id,
        strip_node_id=config.strip.node_id,
        time_scale=time_scale if time_scale is not None else config.hardware.time_scale,
        pad_tare_high_n=config.deck.pad_tare_high_n,
        pad_tare_low_n=config.deck.pad_tare_low_n,
        full_scale_n=config.loadcells.full_scale_n,
        loadcell_rate_hz=config.loadcells.rate_hz,
        channel_map=config.loadcells.channel_map,
        serial=serial_mode,
        serial_port=serial_port,
        virtual_time=virtual_time,
    )


def build_sim_deck(
    config: StationConfig,
    *,
    time_scale: float | None = None,
    serial_mode: str = "pty",
    serial_port: int = 0,
    scenario: str | None = None,
    virtual_time: bool = False,
) -> Any:
    """A SimDeck (not started) for a station config, optionally with a training scenario from config/scenarios."""
    from sim.deck import SimDeck
    from sim.scenarios import build_sim_deck as builder

    cfg = sim_deck_config(config, time_scale, serial_mode, serial_port, virtual_time)
    if scenario is None:
        return SimDeck(cfg)
    d = config.deck
    return builder(scenario, cfg, strip_x_m=d.strip_x_m, scale_start_m=d.scale_start_x_m, scale_end_m=d.scale_end_x_m)


def build_hardware(
    config: StationConfig,
    sim: bool | None = None,
    *,
    time_scale: float | None = None,
    sim_deck: Any = None,
    configure: bool = True,
) -> DeckHardware:
    """Connect the drivers to the simulated deck (``sim`` or kind = "sim") or to the configured hardware.

    ``sim_deck``: an already built (not started) SimDeck to use, e.g. with a vehicle on it. ``configure``: run each
    driver's SDO set-up and NMT start (and start the load-cell reader).
    """
    use_sim = sim if sim is not None else config.hardware.kind == "sim"
    deck: Any = None
    clock: Clock
    if use_sim:
        from sim.deck import SimDeck

        deck = sim_deck if sim_deck is not None else SimDeck(sim_deck_config(config, time_scale))
        deck.start()
        bus = deck.open_can_bus()
        clock = deck.clock
        scale = float(deck.config.time_scale)
        port_url = deck.serial_url
    else:
        h = config.hardware
        try:
            bus = can.Bus(interface=h.can_interface, channel=h.can_channel, bitrate=h.can_bitrate)
        except (can.CanError, OSError, ValueError, ImportError) as exc:
            raise HardwareError(
                f"cannot open CAN interface {h.can_interface!r} channel {h.can_channel!r}: {exc}; check [hardware] "
                "can_interface/can_channel in the station config, the adapter and its driver, or use --sim"
            ) from None
        # a `station sim-deck` process may run faster than real time: stamps and timeouts follow its data time
        scale = h.time_scale
        clock = MonotonicClock() if scale == 1.0 else ScaledClock(scale)
        port_url = h.serial_port
    network = canopen.Network(bus)
    network.NOTIFIER_CYCLE = 0.1  # s: a quick shutdown of the receive thread
    if deck is not None:
        deck.attach_station_network(network)  # before connect(): every frame it takes is counted
    network.connect()
    hb_timeout_s = config.safety.heartbeat_timeout_ms / 1000.0
    drivers: list[Any] = []
    port: Any = None
    try:
        drive = JackDrive(
            network,
            config.drive.node_id,
            clock=clock,
            heartbeat_ms=config.drive.heartbeat_ms,
            heartbeat_timeout_s=hb_timeout_s,
            max_velocity_m_s=config.drive.max_velocity_m_s,
            # the CiA 402 steps wait for the statusword in data time: give a fast simulation host time for it
            state_timeout_s=0.5,
            master_node_id=config.drive.master_node_id or None,
            master_heartbeat_ms=config.drive.heartbeat_ms,
            consumer_timeout_ms=config.drive.consumer_timeout_ms,
        )
        drivers.append(drive)
        incl = Inclinometer(
            network,
            config.inclinometer.node_id,
            clock=clock,
            heartbeat_ms=config.inclinometer.heartbeat_ms,
            heartbeat_timeout_s=hb_timeout_s,
        )
        drivers.append(incl)
        geometry = StripGeometry(config.strip.switches, config.strip.pitch_m, config.strip.first_switch_y_m)
        strip = SwitchStrip(
            network,
            config.strip.node_id,
            geometry=geometry,
            clock=clock,
            heartbeat_ms=config.strip.heartbeat_ms,
            heartbeat_timeout_s=hb_timeout_s,
        )
        drivers.append(strip)
        try:
            port = serial.serial_for_url(port_url, baudrate=config.hardware.serial_baud, timeout=0.05)
        except (serial.SerialException, OSError, ValueError) as exc:
            raise HardwareError(
                f"cannot open the load-cell serial port {port_url!r}: {exc}; check [hardware] serial_port"
            ) from None
        lc = config.loadcells
        if deck is not None:  # the reader stamps and watches in the deck's data time, like the CAN drivers
            loadcells = LoadCells(
                port,
                ChannelMap(lc.high_front, lc.high_rear, lc.low_front, lc.low_rear),
                full_scale_n=lc.full_scale_n,
                clock=clock.now_s,
            )
            deck.attach_serial_reader(lambda: loadcells.bytes_consumed)
            loadcells.on_consumed = deck.clock.poke
        else:
            loadcells = LoadCells(
                port,
                ChannelMap(lc.high_front, lc.high_rear, lc.low_front, lc.low_rear),
                full_scale_n=lc.full_scale_n,
                time_scale=scale,
            )
        safe_stop: SafeStopOutput = SimSafeStopOutput(deck) if deck is not None else NoSafeStopOutput()
        hw = DeckHardware(
            drive, incl, strip, loadcells, DeckKinematics(deck_geometry(config)), clock, network, deck, safe_stop
        )
        hw._serial = port
        if configure:
            loadcells.start()  # first: the indicator streams from power-on, the reader must not fall behind
            for dev in (drive, incl, strip):
                dev.configure()
        return hw
    except BaseException:
        for d in drivers:
            d.close()
        if port is not None:
            port.close()
        network.disconnect()
        if deck is not None:
            deck.stop()
        raise


def wait_until(predicate: Any, clock: Clock, timeout_s: float) -> bool:
    """Poll ``predicate()`` until true or ``timeout_s`` of clock time passes; return its last value."""
    end = clock.now_s() + timeout_s
    while not predicate():
        if clock.now_s() > end:
            return bool(predicate())
        time.sleep(0.002)
    return True


def scenario_titles() -> list[tuple[str, str]]:
    """(name, title) of every training scenario in config/scenarios, for the console's picker; a scenario file
    that does not load is listed with its problem instead of its title."""
    from sim import scenarios as sc

    out: list[tuple[str, str]] = []
    for name in sc.scenario_names():
        try:
            title = sc.load_scenario(name).title
        except Exception as exc:  # noqa: BLE001 - a broken file is listed with its problem, not fatal
            title = f"(cannot load: {getattr(exc, 'user_message', exc)})"
        out.append((name, title))
    return out


def load_scenario(name: str) -> Any:
    """The training scenario ``name`` (config/scenarios/NAME.toml): its vehicle, entries and truth."""
    from sim.scenarios import load_scenario as load

    return load(name)


def sim_fault(kind: str, target: str | None = None, where: str = "fault") -> Any:
    """A simulated-deck fault (sim.faults.Fault) of ``kind`` on ``target`` (None: the kind's default), active now."""
    from sim.faults import fault_from_mapping

    return fault_from_mapping({"kind": kind, **({"target": target} if target else {})}, where)
