"""What the console drives: a ``ConsoleSession`` (the station's Inspection, its log, and on the simulated deck
the training controls). The console only calls these methods; it never opens a bus or a port itself.

``build_session(config_path, sim=..., db=..., scenario=..., time_scale=...)`` opens the station for a live console
through station.session.open_station (the one composition root), with the analysis in a process of its own.
"""

from __future__ import annotations

import logging
import threading
import traceback
from collections.abc import Callable, Mapping
from concurrent.futures import Future, ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from contextlib import ExitStack
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

from model.recording import OperatorEntries
from model.verdict import Verdict
from station.errors import UserFacingError, user_message_of

if TYPE_CHECKING:
    from station.session import TrainingControls

log = logging.getLogger(__name__)


class SessionError(Exception, UserFacingError):
    """The console cannot start: ``user_message`` says what is wrong and what to do."""

    def __init__(self, message: str):
        super().__init__(message)
        self.user_message = message


class AnalysisProcessError(Exception):
    """The analysis raised in its process. Given a ``user_message`` (the analysis' own, or why it could not run)
    the error made is an ``AnalysisUserError``, which the operator reads; without one it is a bug of the analysis
    (not a UserFacingError: the inspection logs it with ``detail``, the worker's traceback)."""

    def __new__(cls, message: str, user_message: str | None = None, detail: str = "") -> AnalysisProcessError:
        if cls is AnalysisProcessError and user_message is not None:
            cls = AnalysisUserError
        return super().__new__(cls, message)

    def __init__(self, message: str, user_message: str | None = None, detail: str = ""):
        super().__init__(message)
        if user_message is not None:
            self.user_message = user_message
        self.detail = detail

    def __reduce__(self) -> tuple[Any, ...]:
        return type(self), (str(self), getattr(self, "user_message", None), self.detail)


class AnalysisUserError(AnalysisProcessError, UserFacingError):
    """An AnalysisProcessError with a ``user_message``: what the operator reads (the measurements are kept)."""

    def __init__(self, message: str, user_message: str, detail: str = ""):
        super().__init__(message, user_message, detail)


def _analyse_in_worker(recording: Any, options: Any) -> tuple[str, Any, Any]:
    """In the analysis process: ``("ok", result, None)`` or ``("error", message, (user_message, traceback))``.

    Errors travel as text: an exception class with its own ``__init__`` need not survive pickling."""
    from model.analysis import analyse

    try:
        return "ok", analyse(recording, options=options), None
    except Exception as exc:  # noqa: BLE001 - sent back to the station, which ends "not assessed"
        return "error", f"{type(exc).__name__}: {exc}", (user_message_of(exc), traceback.format_exc())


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
            message, detail = extra
            if message is None:
                log.error("analysis failed in its process: %s\n%s", value, detail)
            raise AnalysisProcessError(value, message, detail)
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

    ``vehicle_classes``: class name -> (threshold in g, its source); ``data_dir``: where the PIN file lives;
    ``training``: the station's TrainingControls (built from ``sim_deck``, ``mover`` and ``scenario`` when a
    session is put together by hand, as the tests do).
    """

    inspection: InspectionLike
    station_id: str = "station"
    station_name: str = ""
    vehicle_classes: Mapping[str, tuple[float, str]] = field(default_factory=lambda: {"general": (0.35, "")})
    repo: Any = None  # station.log.repository.LogRepository
    ticket_dir: Path | None = None
    printer: Any = None  # the station's ticket printer ([ticket] backend); None: files in ticket_dir
    data_dir: Path = Path(".")
    sim_deck: Any = None  # the simulated deck (its clock and truth, for tests and benches)
    mover: Any = None  # station.deck_port.SimVehicleMover
    scenario: Any = None  # the training scenario (its data sheet and truth)
    calibration: Any = None  # station.calibration.CalibrationService
    max_angle_rad: float = 7.5 * 0.017453292519943295  # the deck's angle limit (gauge full scale), rad
    strip_switches: int = 256
    closers: list[Callable[[], None]] = field(default_factory=list)
    training: TrainingControls | None = None
    sync: Any = None  # the station's background upload (station.fleet.background.BackgroundSync), None: no office

    def __post_init__(self) -> None:
        if self.training is None and self.sim_deck is not None:
            from station.session import TrainingControls

            self.training = TrainingControls(self.sim_deck, self.mover, self.scenario)

    @property
    def is_sim(self) -> bool:
        return self.sim_deck is not None

    def sync_status(self) -> Any:
        """The upload's state (station.fleet.sync.SyncStatus: pending, last ok, last error), None without an office;
        no I/O, safe at the refresh rate."""
        if self.sync is None:
            return None
        try:
            return self.sync.status()
        except Exception:  # noqa: BLE001 - the upload's state is never worth a console error
            log.exception("the upload's state is unavailable")
            return None

    def result_dict(self) -> dict[str, Any] | None:
        """The analysis result as AnalysisResult.to_dict() (None before the analysis ran)."""
        view = self.inspection.snapshot()
        r = getattr(view, "result", None)
        if r is None:
            r = getattr(self.inspection, "result", None)
        if r is None:
            verdict = getattr(view, "verdict", None)
            if verdict == Verdict.NOT_ASSESSED:
                reasons = getattr(self.inspection, "not_assessed", None) or []
                return {
                    "assessed": False,
                    "verdict": Verdict.NOT_ASSESSED.value,
                    "reason": "; ".join(reasons) or "no verdict",
                }
            return None
        if isinstance(r, Mapping):
            return dict(r)
        to_dict = getattr(r, "to_dict", None)
        return dict(to_dict()) if callable(to_dict) else None

    # --- training (simulated deck only): the station's TrainingControls -----------------------------------------
    def drive_to_group(self, index: int) -> str:
        """Drive the simulated vehicle until group ``index`` (0 = front) is on the scale; returns what it did."""
        return self.training.drive_to_group(index) if self.training else "no simulated vehicle on this deck"

    def drive_forward(self, speed_mps: float = 0.5) -> str:
        return self.training.drive_forward(speed_mps) if self.training else "no simulated vehicle on this deck"

    def stop_vehicle(self) -> str:
        return self.training.stop_vehicle() if self.training else "no simulated vehicle on this deck"

    def inject_fault(self, kind: str, target: str | None = None) -> str:
        if self.training is None:
            return "faults can only be injected on the simulated deck"
        return self.training.inject_fault(kind, target)

    def clear_faults(self) -> str:
        return self.training.clear_faults() if self.training else "no simulated deck"

    def active_faults(self) -> list[str] | None:
        """``kind@target`` of the faults active now (None: no simulated deck)."""
        return self.training.active_faults() if self.training else None

    def truth(self) -> dict[str, Any] | None:
        """The scenario's true values (training comparison), or None."""
        return self.training.truth() if self.training else None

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
    virtual_time: bool | None = None,
    office: str | None = None,
) -> ConsoleSession:
    """Build the station for the console through station.session.open_station (devices open, acquisition
    running). Raises SessionError.

    The analysis runs in its own process (``AnalysisProcess``, with ``analysis_options``: a
    model.analysis.AnalysisOptions, None for the defaults) unless ``analyse`` is given (tests). ``virtual_time``:
    the simulated deck's clock (see station.session.open_station; None: its default). ``office``: the office
    database to upload to in the background (default: the config's ``[fleet] office_url``)."""
    from station.config import load_station_config
    from station.session import open_station
    from station.supervisor import station_data_dir

    try:
        cfg = load_station_config(config_path)
    except ValueError as exc:
        raise SessionError(user_message_of(exc) or str(exc)) from None
    stack = ExitStack()
    try:
        if analyse is None:
            runner = AnalysisProcess(analysis_options)
            stack.callback(runner.close)
            runner.start()
            analyse = runner
        st = stack.enter_context(
            open_station(
                cfg,
                sim=sim,
                db=db,
                scenario=scenario,
                time_scale=time_scale,
                virtual_time=virtual_time,
                ticket_dir=ticket_dir,
                analyse=analyse,
                office=office,
            )
        )
        return ConsoleSession(
            inspection=st.inspection,
            station_id=cfg.station.id,
            station_name=cfg.station.name,
            vehicle_classes={k: (v.threshold_g, v.source) for k, v in cfg.thresholds.items()},
            repo=st.repo,
            ticket_dir=st.ticket_dir,
            printer=st.store.printer,
            data_dir=Path(data_dir) if data_dir is not None else station_data_dir(cfg.station.data_dir),
            sim_deck=st.deck,
            mover=st.mover,
            scenario=st.scenario,
            calibration=st.calibration,
            max_angle_rad=cfg.deck.max_angle_rad,
            strip_switches=cfg.strip.switches,
            closers=[stack.close],
            training=st.training,
            sync=st.sync,
        )
    except BaseException as exc:
        stack.close()
        known = isinstance(exc, (UserFacingError, ValueError, OSError, RuntimeError))
        if known and not isinstance(exc, SessionError):
            raise SessionError(user_message_of(exc) or f"{type(exc).__name__}: {exc}") from None
        raise
