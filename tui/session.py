"""What the console drives: a ``ConsoleSession`` (the station's Inspection, its log, and on the simulated deck
the training controls). The console only calls these methods; it never opens a bus or a port itself.

``build_session(config_path, sim=..., db=..., scenario=..., time_scale=...)`` wires the station layer for a live
console: hardware (real or simulated) -> HardwareDeckPort -> Inspection with the SQLite log and the file ticket.
"""

from __future__ import annotations

import logging
import threading
import traceback
from collections.abc import Callable, Mapping
from concurrent.futures import Future, ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

from model.recording import OperatorEntries

log = logging.getLogger(__name__)


class SessionError(Exception):
    """The console cannot start: ``user_message`` says what is wrong and what to do."""

    def __init__(self, message: str):
        super().__init__(message)
        self.user_message = message


class AnalysisProcessError(Exception):
    """The analysis raised in its process: ``user_message`` (when it had one) is what the operator reads."""

    def __init__(self, message: str, user_message: str | None = None, detail: str = ""):
        super().__init__(message)
        if user_message is not None:
            self.user_message = user_message
        self.detail = detail


def _analyse_in_worker(recording: Any, options: Any) -> tuple[str, Any, Any]:
    """In the analysis process: ``("ok", result, None)`` or ``("error", message, (user_message, traceback))``.

    Errors travel as text: an exception class with its own ``__init__`` need not survive pickling."""
    try:
        from model.analysis import analyse
    except ModuleNotFoundError as exc:
        if exc.name and exc.name.startswith("model.analysis"):
            msg = "the analysis (model.analysis) is not installed in this build: the measurements are kept"
            return "error", msg, (msg, "")
        raise
    try:
        return "ok", analyse(recording, options=options), None
    except Exception as exc:  # noqa: BLE001 - sent back to the station, which ends "not assessed"
        return "error", f"{type(exc).__name__}: {exc}", (getattr(exc, "user_message", None), traceback.format_exc())


def _warm_up() -> bool:
    """Import the analysis in the worker while the operator is still measuring (numpy, the model)."""
    import model.analysis  # noqa: F401

    return True


class AnalysisProcess:
    """``model.analysis.analyse`` in a separate process, for ``Inspection(analyse=...)``.

    The analysis is pure Python and numpy for several seconds; in a thread it would share the interpreter lock
    with the acquisition, the drivers and (on the simulated deck) the physics, and each would slow the others
    many times over. One spawned worker (never forked: this process has many threads) is started and warmed up
    when the session opens, so the first inspection does not wait for the imports. A worker that dies is
    replaced once; ``close()`` stops it, even in the middle of an analysis.
    """

    def __init__(self, options: Any = None) -> None:
        self.options = options
        self._lock = threading.Lock()
        self._pool: ProcessPoolExecutor | None = None
        self._closed = False

    def start(self) -> Future[bool]:
        return self._executor().submit(_warm_up)

    def _executor(self) -> ProcessPoolExecutor:
        import multiprocessing

        with self._lock:
            if self._closed:
                raise AnalysisProcessError("the console is closing", "the console is closing: no analysis")
            if self._pool is None:
                self._pool = ProcessPoolExecutor(max_workers=1, mp_context=multiprocessing.get_context("spawn"))
            return self._pool

    def _drop(self, pool: ProcessPoolExecutor) -> None:
        with self._lock:
            if self._pool is pool:
                self._pool = None
        _stop_pool(pool)

    def __call__(self, recording: Any) -> Any:
        for attempt in (1, 2):
            pool = self._executor()
            try:
                status, value, extra = pool.submit(_analyse_in_worker, recording, self.options).result()
            except BrokenProcessPool:
                self._drop(pool)
                if attempt == 2 or self._closed:
                    raise AnalysisProcessError(
                        "analysis process died", "the analysis process stopped unexpectedly: the measurements are kept"
                    ) from None
                log.warning("the analysis process died: starting a new one")
                continue
            if status == "ok":
                return value
            user_message, detail = extra
            if user_message is None:
                log.error("analysis failed in its process: %s\n%s", value, detail)
            raise AnalysisProcessError(value, user_message, detail)
        raise AssertionError("unreachable")

    def close(self) -> None:
        with self._lock:
            self._closed = True
            pool, self._pool = self._pool, None
        if pool is not None:
            _stop_pool(pool)


def _stop_pool(pool: ProcessPoolExecutor) -> None:
    """Shut the pool down without waiting for a running analysis: its worker is terminated."""
    procs = list(getattr(pool, "_processes", {}).values())  # no public way to stop a busy worker
    pool.shutdown(wait=False, cancel_futures=True)
    for p in procs:
        if p.is_alive():
            p.terminate()
    for p in procs:
        p.join(2.0)


class InspectionLike(Protocol):
    """The part of station.inspection.Inspection the console calls (all return quickly except submit_entries)."""

    def snapshot(self) -> Any: ...

    def start(
        self, vehicle_id: str, vehicle_class: str, operator: str, *, vehicle: Mapping[str, str] | None = None
    ) -> None: ...

    def weigh(self) -> None: ...

    def tilt(self) -> None: ...

    def lower(self) -> None: ...

    def next_group(self) -> None: ...

    def repeat_tilt(self) -> None: ...

    def confirm_lowering(self) -> None: ...

    def skip_group(self, reason: str) -> None: ...

    def abort(self, reason: str) -> None: ...

    def estop(self, source: str = "console key") -> None: ...

    def acknowledge_fault(self) -> None: ...

    def reset_drive_fault(self) -> None: ...

    def submit_entries(self, entries: OperatorEntries) -> None: ...


@dataclass
class ConsoleSession:
    """Everything one console needs. ``sim_deck`` is None on real hardware (no training controls then).

    ``vehicle_classes``: class name -> (threshold in g, its source); ``data_dir``: where the PIN file lives.
    """

    inspection: InspectionLike
    station_id: str = "station"
    station_name: str = ""
    vehicle_classes: Mapping[str, tuple[float, str]] = field(default_factory=lambda: {"general": (0.35, "")})
    repo: Any = None  # station.log.repository.LogRepository
    ticket_dir: Path | None = None
    data_dir: Path = Path(".")
    sim_deck: Any = None  # sim.deck.SimDeck
    mover: Any = None  # station.deck_port.SimVehicleMover
    scenario: Any = None  # sim.scenarios.Scenario (its truth, for training)
    calibration: Any = None  # a station-layer calibration service, when the build has one
    max_angle_rad: float = 7.5 * 0.017453292519943295  # the deck's angle limit (gauge full scale), rad
    strip_switches: int = 256
    closers: list[Callable[[], None]] = field(default_factory=list)

    @property
    def is_sim(self) -> bool:
        return self.sim_deck is not None

    def result_dict(self) -> dict[str, Any] | None:
        """The analysis result as AnalysisResult.to_dict() (None before the analysis ran)."""
        view = self.inspection.snapshot()
        r = getattr(view, "result", None)
        if r is None:
            r = getattr(self.inspection, "result", None)
        if r is None:
            verdict = getattr(view, "verdict", None)
            if verdict and verdict.lower() == "not assessed":
                reasons = getattr(self.inspection, "not_assessed", None) or []
                return {"assessed": False, "verdict": "NOT_ASSESSED", "reason": "; ".join(reasons) or "no verdict"}
            return None
        if isinstance(r, Mapping):
            return dict(r)
        to_dict = getattr(r, "to_dict", None)
        return dict(to_dict()) if callable(to_dict) else None

    # --- training (simulated deck only) ------------------------------------------------------
    def drive_to_group(self, index: int) -> str:
        """Drive the simulated vehicle until group ``index`` (0 = front) is on the scale; returns what it did."""
        if self.mover is None:
            return "no simulated vehicle on this deck"
        groups = self.mover.groups()
        if not 0 <= index < len(groups):
            self.mover.drive_off()
            return "driving off the deck"
        self.mover.drive_to_group(index)
        return f"driving the {groups[index].replace('_', ' ')} onto the scale"

    def drive_forward(self, speed_mps: float = 0.5) -> str:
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
        if self.sim_deck is None:
            return "faults can only be injected on the simulated deck"
        from sim.faults import fault_from_mapping  # tui may use the sim for training; station does the wiring

        data: dict[str, Any] = {"kind": kind}
        if target:
            data["target"] = target
        f = self.sim_deck.inject(fault_from_mapping(data, "instructor fault"))
        return f"injected {f.kind.value} on {f.target}"

    def clear_faults(self) -> str:
        if self.sim_deck is None:
            return "no simulated deck"
        self.sim_deck.clear_faults()
        return "all injected faults cleared"

    def truth(self) -> dict[str, Any] | None:
        """The scenario's true values (training comparison), or None."""
        if self.scenario is None:
            return None
        t = getattr(self.scenario, "truth", None)
        return dict(t()) if callable(t) else None

    def close(self) -> None:
        """Close everything the session opened, last opened first."""
        while self.closers:
            fn = self.closers.pop()
            try:
                fn()
            except Exception:  # noqa: BLE001 - closing goes on
                log.exception("closing the console session")


def build_session(
    config_path: str | Path | None = None,
    *,
    sim: bool | None = None,
    db: str | None = None,
    scenario: str | None = None,
    time_scale: float | None = None,
    ticket_dir: str | Path | None = None,
    data_dir: str | Path | None = None,
    analyse: Callable[[Any], Any] | None = None,
    analysis_options: Any = None,
) -> ConsoleSession:
    """Build the station for the console (devices open, acquisition running). Raises SessionError.

    The analysis runs in its own process (``AnalysisProcess``, with ``analysis_options``: a
    model.analysis.AnalysisOptions, None for the defaults) unless ``analyse`` is given (tests)."""
    from station.cli import inspect as headless
    from station.config import load_station_config
    from station.deck_port import HardwareDeckPort, SimVehicleMover
    from station.hardware import build_hardware, build_sim_deck
    from station.inspection import Inspection, LogSampleSink, RepositoryLog, entries_problem
    from station.log.repository import LogRepository
    from station.log.writer import SampleWriter

    try:
        cfg = load_station_config(config_path)
    except ValueError as exc:
        raise SessionError(getattr(exc, "user_message", str(exc))) from None
    use_sim = sim if sim is not None else cfg.hardware.kind == "sim"
    if scenario and not use_sim:
        raise SessionError("a scenario needs the simulated deck: add --sim")
    scale = time_scale if time_scale is not None else cfg.hardware.time_scale
    if not scale > 0:
        raise SessionError(f"time scale must be > 0, got {scale}")
    closers: list[Callable[[], None]] = []
    session_scenario = None
    try:
        repo = LogRepository.open(db or cfg.log.url)
        closers.append(repo.close)
        repo.ensure_station(cfg.station.id, cfg.station.name)
        writer = SampleWriter(repo.engine)
        closers.append(writer.close)
        deck = None
        if use_sim:
            deck = build_sim_deck(cfg, time_scale=scale, scenario=scenario)
            if scenario:
                session_scenario = getattr(deck, "scenario", None) or _load_scenario(scenario)
        hw = build_hardware(cfg, sim=use_sim, sim_deck=deck, time_scale=scale)
        closers.append(hw.close)
        d = cfg.deck
        port = HardwareDeckPort(
            hw,
            max_angle_rad=d.max_angle_rad,
            scale_length_m=d.scale_end_x_m - d.scale_start_x_m,
            tare_high_n=d.pad_tare_high_n,
            tare_low_n=d.pad_tare_low_n,
            clock=hw.clock.now_s,
        )
        closers.append(port.close)
        tdir = Path(ticket_dir) if ticket_dir is not None else Path(cfg.ticket.directory)
        log_store = RepositoryLog(repo, cfg.station.id, str(tdir), software_version=headless._version())
        log_store.recover_open()
        if analyse is None:
            runner = AnalysisProcess(analysis_options)
            closers.append(runner.close)
            runner.start()
            analyse = runner
        insp = Inspection(
            port,
            _inspection_config(headless, cfg),
            sink=LogSampleSink(writer),
            log_store=log_store,
            clock=hw.clock.now_s,
            ticket_writer=log_store.ticket_writer,
            analyse=analyse,
            entries_check=entries_problem,
        )
        insp.open()
        closers.append(insp.close)
        from station.calibration import CalibrationService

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
        log_store.ticket_extras = lambda: headless.ticket_extras(cfg, repo)
        mover = None
        if deck is not None and getattr(deck.world, "vehicle", None) is not None:
            speed = float(getattr(session_scenario, "approach_speed_mps", 1.0))
            mover = SimVehicleMover(
                deck.world.vehicle,
                (d.scale_start_x_m + d.scale_end_x_m) / 2,
                speed,
                scale_m=(d.scale_start_x_m, d.scale_end_x_m),
                strip_x_m=d.strip_x_m,
            )
        return ConsoleSession(
            inspection=insp,
            station_id=cfg.station.id,
            station_name=cfg.station.name,
            vehicle_classes={k: (v.threshold_g, v.source) for k, v in cfg.thresholds.items()},
            repo=repo,
            ticket_dir=tdir,
            data_dir=Path(data_dir) if data_dir is not None else station_data_dir(cfg.station.data_dir),
            sim_deck=deck,
            mover=mover,
            scenario=session_scenario,
            calibration=calibration,
            max_angle_rad=d.max_angle_rad,
            strip_switches=cfg.strip.switches,
            closers=closers,
        )
    except BaseException as exc:
        for fn in reversed(closers):
            try:
                fn()
            except Exception:  # noqa: BLE001
                log.exception("closing after a failed start")
        known = hasattr(exc, "user_message") or isinstance(exc, (ValueError, OSError, RuntimeError))
        if known and not isinstance(exc, SessionError):
            raise SessionError(getattr(exc, "user_message", None) or f"{type(exc).__name__}: {exc}") from None
        raise


def _inspection_config(headless: Any, cfg: Any) -> Any:
    """InspectionConfig from the station config, derived the way `station inspect` does it."""
    fn = getattr(headless, "inspection_config_from", None) or getattr(headless, "inspection_config", None)
    if fn is None:
        raise SessionError("this build's station.cli.inspect has no inspection_config_from(config)")
    return fn(cfg)


def _load_scenario(name: str) -> Any:
    import importlib

    return importlib.import_module("sim.scenarios").load_scenario(name)


def station_data_dir(configured: str) -> Path:
    from station.supervisor import station_data_dir as find

    return find(configured)
