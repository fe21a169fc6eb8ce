"""The one place that assembles a running station: ``open_station(config, ...)``.

The CLI (`station inspect`), the console (tui.session), the benches and the tests get their station here: the log
(repository, sample writer, event store), the hardware (real or the simulated deck, through station.hardware), the
deck port, the Inspection and its calibration service, and on the simulated deck the vehicle mover and the
``TrainingControls`` an instructor uses. ``open_station`` is a context manager that closes them in reverse order,
and closes what was opened so far when building fails half way. The mapping from the station config to runtime
settings (inspection settings, the recording's ``station`` block, the simulated deck's watchdog floors, the ticket's
extras and printer backend, the software version) lives here once.
"""

from __future__ import annotations

import logging
import math
import os
import tempfile
from collections.abc import Callable, Iterator
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from model.units import DEG
from station.config import StationConfig, config_hash
from station.errors import InputError
from station.hardware import SIM_HOST_FLOOR_S, scenario_titles

__all__ = [
    "Station",
    "TrainingControls",
    "inspection_config_from",
    "log_url",
    "open_station",
    "printer_backend",
    "scenario_titles",
    "sim_watchdog_floors",
    "software_version",
    "ticket_extras",
    "writable_dir",
]

log = logging.getLogger(__name__)


class TrainingControls:
    """The instructor's hold on the simulated deck: drive the vehicle, inject and clear faults, the scenario's
    truth. ``deck``: the SimDeck; ``mover``: a station.deck_port.SimVehicleMover (None on an empty deck);
    ``scenario``: the training scenario (None on an empty deck). Every action returns what it did, for the
    operator's message line."""

    def __init__(self, deck: Any, mover: Any = None, scenario: Any = None) -> None:
        self.deck = deck
        self.mover = mover
        self.scenario = scenario

    def drive_to_group(self, index: int) -> str:
        """Drive until group ``index`` (0 = front) is on the scale; past the last group, drive off the deck."""
        if self.mover is None:
            return "no simulated vehicle on this deck"
        groups = self.mover.groups()
        if not 0 <= index < len(groups):
            self.mover.drive_off()
            return "driving off the deck"
        self.mover.drive_to_group(index)
        return f"driving the {groups[index].replace('_', ' ')} onto the scale"

    def drive_forward(self, speed_mps: float = 0.5) -> str:
        """Drive forward at ``speed_mps`` (m/s)."""
        if self.mover is None:
            return "no simulated vehicle on this deck"
        self.mover.vehicle.drive(speed_mps)
        return f"driving forward at {speed_mps:.1f} m/s"

    def stop_vehicle(self) -> str:
        if self.mover is None:
            return "no simulated vehicle on this deck"
        self.mover.vehicle.stop()
        return "vehicle braking to a stop"

    def inject_fault(self, kind: str, target: str | None = None) -> str:
        """Inject a fault (sim/faults.py kinds and targets) now; a bad kind or target raises with a user_message."""
        from station.hardware import sim_fault

        f = self.deck.inject(sim_fault(kind, target, "instructor fault"))
        return f"injected {f.kind.value} on {f.target}"

    def clear_faults(self) -> str:
        self.deck.clear_faults()
        return "all injected faults cleared"

    def active_faults(self) -> list[str]:
        """``kind@target`` of every fault active at the deck's time now."""
        faults = getattr(self.deck, "faults", None)
        if faults is None:
            return []
        t = getattr(faults, "t_s", 0.0)
        return [f"{f.kind.value}@{f.target}" for f in faults.all() if f.active_at(t)]

    def truth(self) -> dict[str, Any] | None:
        """The scenario's true values (the training debrief), or None without a scenario."""
        t = getattr(self.scenario, "truth", None)
        return dict(t()) if callable(t) else None


@dataclass
class Station:
    """A running station (see ``open_station``). ``deck``, ``mover``, ``training`` and ``scenario`` are None on
    real hardware; ``recovered``: inspections a crash left open, closed as ABORTED when the station opened."""

    config: StationConfig
    repo: Any  # station.log.repository.LogRepository
    writer: Any  # station.log.writer.SampleWriter
    store: Any  # station.inspection.RepositoryLog
    hw: Any  # station.hardware.DeckHardware
    port: Any  # station.deck_port.HardwareDeckPort
    inspection: Any  # station.inspection.Inspection
    calibration: Any  # station.calibration.CalibrationService
    ticket_dir: Path
    recovered: list[int]
    deck: Any = None  # sim.deck.SimDeck
    mover: Any = None  # station.deck_port.SimVehicleMover
    training: TrainingControls | None = None
    scenario: Any = None  # the training scenario (its entries and truth)
    sync: Any = None  # station.fleet.background.BackgroundSync: the upload to the office, None without one

    @property
    def is_sim(self) -> bool:
        return self.deck is not None


@contextmanager
def open_station(
    config: StationConfig,
    *,
    sim: bool | None = None,
    db: str | None = None,
    scenario: str | None = None,
    time_scale: float | None = None,
    virtual_time: bool | None = None,
    ticket_dir: str | Path | None = None,
    inspection_config: Any = None,
    analyse: Callable[[Any], Any] | None = None,
    deck_angle_rad: float = 0.0,
    office: str | None = None,
    on_clock: bool = False,
) -> Iterator[Station]:
    """The station for ``config``, devices open and acquisition running; closed in reverse order on exit.

    ``sim``: the simulated deck (default: ``[hardware] kind``), with the training ``scenario`` on it (None: an
    empty deck). ``db``: the log (path or URL; default $STATION_DB, else ``[log] url``). ``time_scale``: simulated
    data time per wall time (default ``[hardware] time_scale``); off virtual time the data-time watchdogs get the
    host floors of ``sim_watchdog_floors``. ``virtual_time``: the simulated deck's data time advances only as fast
    as the station keeps up (None: build_sim_deck's default; docs/hardware.md). ``ticket_dir``: the ticket files
    (default ``[ticket] directory``), checked writable before anything opens. ``inspection_config`` overrides
    ``inspection_config_from(config)`` (tests use a quicker tilt); ``analyse`` replaces the in-process analysis
    (the console runs it in a process of its own). ``deck_angle_rad``: the simulated deck starts tilted at this
    angle, as a crash of the station left it (the screw jacks hold the deck where they stopped): the inspection
    then starts in recovery. ``office``: the office database to upload to in the background (default ``[fleet]
    office_url``; "" or none: no upload). ``on_clock``: on virtual time, the calling thread stays on the simulated
    clock until the block ends (its waits must then be data-time sleeps: the automatic operator), so its first
    action comes at the same data time in every run. Either way, on virtual time the start-up itself is on the
    clock: data time moves only while the start-up waits for the devices. Errors carry a user_message.
    """
    from station.calibration import CalibrationService
    from station.deck_port import HardwareDeckPort, SimVehicleMover
    from station.hardware import build_hardware, build_sim_deck, load_scenario
    from station.inspection import Inspection, LogSampleSink, RepositoryLog, entries_problem
    from station.log.repository import LogRepository
    from station.log.writer import SampleWriter

    use_sim = sim if sim is not None else config.hardware.kind == "sim"
    if scenario and not use_sim:
        raise InputError("a scenario needs the simulated deck", "add --sim")
    scale = time_scale if time_scale is not None else config.hardware.time_scale
    if not scale > 0:
        raise InputError(f"time scale must be > 0, got {scale}")
    # on virtual time the data time never runs ahead of the station: the host floors are for wall-clock pacing
    cfg = sim_watchdog_floors(config, scale) if use_sim and not virtual_time else config
    tdir = writable_dir(ticket_dir if ticket_dir is not None else cfg.ticket.directory)
    printer = printer_backend(cfg, tdir)
    with ExitStack() as stack:

        def closing(obj: Any, method: str = "close") -> None:
            stack.callback(_quietly, getattr(obj, method), f"{type(obj).__name__}.{method}")

        repo = LogRepository.open(log_url(cfg, db))
        closing(repo)
        repo.ensure_station(cfg.station.id, cfg.station.name)
        writer = SampleWriter(repo.engine)
        closing(writer)
        store = RepositoryLog(repo, cfg.station.id, str(tdir), software_version=software_version())
        closing(store, "stop")
        store.printer = printer
        store.config_hash = config_hash(cfg)
        store.ticket_extras = lambda: ticket_extras(cfg, repo)
        recovered = store.recover_open()
        deck = the_scenario = None
        if use_sim:
            clock: dict[str, Any] = {} if virtual_time is None else {"virtual_time": virtual_time}
            deck = build_sim_deck(cfg, time_scale=scale, scenario=scenario, **clock)
            if deck_angle_rad:
                _tilt_sim_deck(deck, deck_angle_rad)
            the_scenario = load_scenario(scenario) if scenario else None
        startup = _StartupOnClock(deck)
        try:
            hw = build_hardware(cfg, sim=use_sim, sim_deck=deck, time_scale=scale)
            closing(hw)
            d = cfg.deck
            port = HardwareDeckPort(
                hw,
                max_angle_rad=d.max_angle_rad,
                scale_length_m=d.scale_end_x_m - d.scale_start_x_m,
                tare_high_n=d.pad_tare_high_n,
                tare_low_n=d.pad_tare_low_n,
                clock=hw.clock.now_s,
                strip_to_scale_m=d.scale_start_x_m - d.strip_x_m,
            )
            closing(port)
            insp = Inspection(
                port,
                inspection_config or inspection_config_from(cfg),
                sink=LogSampleSink(writer),
                log_store=store,
                clock=hw.clock.now_s,
                ticket_writer=store.ticket_writer,
                entries_check=entries_problem,
                **({} if analyse is None else {"analyse": analyse}),
            )
            insp.open()
            closing(insp)
            calibration = CalibrationService(
                hw,
                port,
                insp,
                repo,
                cfg.station.id,
                interval_days=cfg.calibration.interval_days,
                policy=cfg.calibration.overdue,
                full_scale_n=cfg.loadcells.full_scale_n,
                level_tol_rad=insp.config.safety.level_tol_rad,
            )
            insp.start_checks.append(calibration.start_refusal)
            mover = training = None
            if deck is not None:
                if getattr(deck.world, "vehicle", None) is not None:
                    mover = SimVehicleMover(
                        deck.world.vehicle,
                        (d.scale_start_x_m + d.scale_end_x_m) / 2,
                        float(getattr(the_scenario, "approach_speed_mps", 1.0)),
                        scale_m=(d.scale_start_x_m, d.scale_end_x_m),
                        strip_x_m=d.strip_x_m,
                    )
                training = TrainingControls(deck, mover, the_scenario)
            sync = None
            office_url = office if office is not None else cfg.fleet.office_url
            if office_url:
                from station.fleet.background import BackgroundSync
                from station.fleet.sync import Syncer
                from station.log.db import resolve_url

                # after the log is open and upgraded; a bad URL is refused here, before the first round
                syncer = Syncer(resolve_url(log_url(cfg, db)), office_url, cfg.station.id)
                sync = BackgroundSync(syncer, cfg.fleet.interval_s)
                closing(sync)
                sync.start()
            station = Station(
                cfg,
                repo,
                writer,
                store,
                hw,
                port,
                insp,
                calibration,
                tdir,
                recovered,
                deck,
                mover,
                training,
                the_scenario,
                sync=sync,
            )
        except BaseException:
            startup.leave()  # before the stack closes the devices: their threads' last sleeps need data time
            raise
        if on_clock:
            stack.callback(startup.leave)  # undone first: closing waits for the threads' sleeps in data time
        else:
            startup.leave()
        yield station


class _StartupOnClock:
    """The opening thread on a virtual clock (sim/clock.py) from before the deck's physics starts: data time
    moves only while it sleeps in data time (waiting for the devices), so the station is up at the same data time
    in every run, however long the host takes to build it."""

    ABSENT_AFTER_WALL_S = 120.0  # host s: a start-up (or an operator) at work this long is no longer waited for

    def __init__(self, deck: Any) -> None:
        self._block: Any = None
        if deck is not None and getattr(getattr(deck, "config", None), "virtual_time", False):
            self._block = deck.clock.participant(self.ABSENT_AFTER_WALL_S)
            self._block.__enter__()

    def leave(self) -> None:
        block, self._block = self._block, None
        if block is not None:
            block.__exit__(None, None, None)


def _quietly(close: Callable[[], Any], what: str) -> None:
    """Closing goes on whatever one part does: its failure is logged."""
    try:
        close()
    except Exception:  # noqa: BLE001 - close everything whatever fails
        log.exception("closing the station: %s failed", what)


def _tilt_sim_deck(deck: Any, angle_rad: float) -> None:
    """Put a simulated deck (built, not started) at ``angle_rad``: its jack stroke, deck angle and inclinometer."""
    deck.jack.position_m = deck.kinematics.stroke_from_angle(angle_rad)
    world = deck.world
    world.deck_angle_rad = deck.jack.angle_rad
    world.inclinometer_element_rad = world.deck_angle_rad + world.mount.offset_rad


# --- the config's mapping to runtime settings ---------------------------------------------------------------------
def log_url(cfg: StationConfig, db: str | None = None) -> str:
    """The station log to open: ``db`` if given, else $STATION_DB, else the config's ``[log] url``."""
    from station.log.db import DB_ENV

    return db or os.environ.get(DB_ENV) or cfg.log.url


def writable_dir(path: str | Path, option: str = "--ticket-dir") -> Path:
    """`path` as a folder the station can write tickets into (created if missing), else InputError: checked
    before an inspection starts, not found out when its ticket cannot be written."""
    p = Path(path)
    hint = "give a folder the station may write, or fix its permissions"
    try:
        p.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=p):
            pass
    except (OSError, ValueError) as exc:
        raise InputError(
            f"{option} {str(p)[:200]!r}: cannot write there ({getattr(exc, 'strerror', None) or exc})", hint
        ) from None
    return p


def printer_backend(cfg: StationConfig, ticket_dir: Path) -> Any:
    """The ticket printer of ``[ticket] backend``: ``file`` writes into ``ticket_dir``, ``lp`` prints on the CUPS
    default printer. ``escpos`` needs the printer's device, which the station config has no key for yet."""
    from station import ticket as tk

    name = cfg.ticket.backend
    if name == "file":
        return tk.FileBackend(ticket_dir)
    if name == "escpos":
        raise InputError(
            "[ticket] backend = 'escpos' needs the receipt printer's device, which the station config cannot give yet",
            "use backend = 'file' or 'lp' in the station config's [ticket] table",
        )
    return tk.make_backend(name)


def sim_watchdog_floors(cfg: StationConfig, time_scale: float) -> StationConfig:
    """The station config for a simulated deck run ``time_scale`` times faster than real time.

    The drivers' heartbeat timeouts and the drive's watch on the station's heartbeat count data time, so at
    x20 a 250 ms timeout is 12.5 ms of host time: any scheduling hiccup of a busy host would trip it (and
    fault the simulated drive with EMCY 0x8130). As the load cells already do (station.hardware), each gets a
    floor of SIM_HOST_FLOOR_S of host time; at time scale 1 nothing changes.
    """
    floor_ms = math.ceil(SIM_HOST_FLOOR_S * time_scale * 1000.0)
    d, s = cfg.drive, cfg.safety
    consumer_ms = min(max(d.consumer_timeout_ms, floor_ms + d.heartbeat_ms), 0xFFFF)  # 0x1016: 16-bit ms
    if consumer_ms == d.consumer_timeout_ms and s.heartbeat_timeout_ms >= floor_ms:
        return cfg
    return replace(
        cfg,
        drive=replace(d, consumer_timeout_ms=consumer_ms),
        safety=replace(s, heartbeat_timeout_ms=max(s.heartbeat_timeout_ms, floor_ms)),
    )


def inspection_config_from(cfg: StationConfig) -> Any:
    """InspectionConfig from the station config's [tilt] and [safety] tables, with the recording's station block."""
    from station.inspection import InspectionConfig
    from station.safety import SafetyConfig

    t, s = cfg.tilt, cfg.safety
    safety = SafetyConfig(
        min_high_share=s.high_side_min_share,
        trend_margin_rad=s.lift_margin_deg * DEG,
        standstill_window_s=s.standstill_window_s,
        standstill_max_std_n=s.standstill_max_std_n,
        standstill_release_s=s.standstill_release_s,
        creep_total_frac=s.creep_total_frac,
        creep_front_share=s.creep_front_share,
        cargo_shift_share=s.cargo_shift_share,
        angle_disagree_rad=s.angle_disagreement_deg * DEG,
        estop_input=s.estop_input or "estop",
    )
    return InspectionConfig(
        tilt_angle_rad=t.target_deg * DEG,
        tilt_rate_rad_s=t.rate_deg_s * DEG,
        hold_s=t.hold_s,
        station={
            "id": cfg.station.id,
            "name": cfg.station.name,
            "software_version": software_version(),
            # the limits this station applies, carried in the record so a replay judges by the same ones
            "thresholds": {k: {"threshold_g": th.threshold_g, "source": th.source} for k, th in cfg.thresholds.items()},
            # the pads' own weight: the recorded loads exclude it at level (the port or the indicator removes it),
            # so the analysis takes out its cos(theta) remainder during the tilt, as the replay does
            "pad_tare_n": {"high": cfg.deck.pad_tare_high_n, "low": cfg.deck.pad_tare_low_n},
            "indicator_zeroed_on_empty_deck": True,
            "model": {"conventions": cfg.model.conventions},  # which roll-model conventions judge this record
        },
        safety=safety,
    )


def ticket_extras(cfg: StationConfig, repo: Any) -> dict[str, Any]:
    """Where the station is, its time zone and its last calibration, for the ticket."""
    from station.calibration import calibration_status

    c = cfg.calibration
    st = calibration_status(repo, cfg.station.id, c.interval_days, c.overdue)
    return {"location": cfg.station.location, "timezone": cfg.station.timezone, "last_calibration": st.text()}


def software_version() -> str:
    """The installed tiltdeck version ("0+checkout" when run from a checkout that is not installed)."""
    try:
        from importlib.metadata import version

        return version("tiltdeck")
    except Exception:  # noqa: BLE001 - not installed: run from a checkout
        return "0+checkout"
