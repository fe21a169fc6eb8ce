"""The inspection's side of the station log: ``InspectionLog`` (what the runner needs of it), ``RepositoryLog``
(it over station.log.repository, events on a thread of their own, the ticket via station.ticket), the Daq's raw
sink ``LogSampleSink`` and ``ticket_data`` (station.ticket.TicketData from a summary). Times s, loads N."""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections.abc import Callable, Mapping
from datetime import UTC, datetime
from typing import TYPE_CHECKING, Any, Protocol

from model.recording import AxleGeometry, OperatorEntries, Recording, TiltSamples
from model.units import DEG
from model.verdict import Verdict

from .daq import StampedSample
from .errors import InputError, StationError
from .inspection_types import GROUP_LABELS, VEHICLE_KEYS

if TYPE_CHECKING:
    from .log.pending import PendingEvent

log = logging.getLogger(__name__)


class InspectionLog(Protocol):
    """What the runner needs from the station log (RepositoryLog adapts station.log.repository)."""

    def begin(self, meta: Mapping[str, Any]) -> int: ...

    def event(self, inspection_id: int, t_s: float, kind: str, text: str) -> None: ...

    def group(self, inspection_id: int, name: str) -> int: ...

    def group_weighed(self, group_id: int, high_n: float, low_n: float, axles: tuple[AxleGeometry, ...]) -> None: ...

    def group_skipped(self, group_id: int, reason: str) -> None: ...

    def close(self, inspection_id: int, recording: Recording | None, summary: Mapping[str, Any]) -> None: ...


class RecordClosers:
    """The threads that close ended records in the log: the flush, the close and the seal wait for the database,
    so they run on a thread of their own per record (an abort that ends when the deck is level runs on the
    acquisition thread); ``wait`` joins them from a thread that may wait (the console's)."""

    def __init__(self) -> None:
        self._threads: list[threading.Thread] = []
        self._lock = threading.Lock()

    def start(self, inspection_id: int, close: Callable[..., None], *args: Any) -> None:
        """Run ``close(inspection_id, *args)`` on a new thread named for the inspection."""
        closer = threading.Thread(
            target=close,
            args=(inspection_id, *args),
            name=f"close-inspection-{inspection_id}",
            daemon=True,
        )
        with self._lock:
            self._threads = [t for t in self._threads if t.is_alive()] + [closer]
        closer.start()

    def wait(self, timeout_s: float) -> bool:
        """Wait (host s, in all) until every record started so far is closed; False if one is still being closed."""
        end = time.monotonic() + timeout_s
        with self._lock:
            closers = list(self._threads)
        for t in closers:
            t.join(max(0.0, end - time.monotonic()))
        return not any(t.is_alive() for t in closers)


# --- the log's sinks ------------------------------------------------------------------------------
class LogSampleSink:
    """The Daq's raw sink over station.log.writer.SampleWriter: every load sample of a group on the scale,
    with the latest deck angle, queued as it arrives. ``context`` = (inspection id, group id, direction) is
    set by the Inspection; outside a group nothing is written."""

    def __init__(self, writer: Any, host_clock: Callable[[], float] = time.time):
        self.writer = writer
        self.context: tuple[int, int, str] | None = None
        self.host_clock = host_clock
        self._angle_rad = 0.0
        self._seq = 0
        # what was put to the log for the current inspection, group id -> rows, so the station analyses the very
        # samples the log holds (t_s, theta_deg, four loads, direction)
        self._logged: dict[int, list[tuple[float, float, float, float, float, float, str]]] = {}
        self._logged_inspection: int | None = None
        self._logged_lock = threading.Lock()

    def not_ready(self) -> str | None:
        """Why the log could not take a tilt's samples now (a failed writer, no write access, no room), or None."""
        from .log_guard import log_not_ready

        if self.writer.error is not None:
            return f"the raw-sample log failed: {self.writer.error}"
        engine = getattr(self.writer, "engine", None)
        return None if engine is None else log_not_ready(engine)

    def flush(self) -> None:
        """Block until every sample put so far is committed (LogError if the writer failed)."""
        self.writer.flush()

    def reopen(self) -> str | None:
        """Reopen a failed writer once its database is writable again (room for a tilt, the write lock free);
        why not (plain words), or None when it takes samples again."""
        from .log_guard import log_not_writable

        engine = getattr(self.writer, "engine", None)
        why = None if engine is None else log_not_writable(engine)
        if why is not None:
            return why
        try:
            self.writer.reopen()
        except StationError as exc:
            return exc.user_message
        return None

    def write(self, sample: StampedSample) -> None:
        from .log.writer import Sample
        from .ports import AngleSample, LoadSample

        raw = sample.raw
        if isinstance(raw, AngleSample):
            self._angle_rad = raw.angle_rad
            return
        ctx = self.context
        if ctx is None or not isinstance(raw, LoadSample):
            return
        ld = raw.loads
        self._seq += 1
        row = Sample(
            ctx[0],
            ctx[1],
            self._seq,
            sample.t_s,
            self.host_clock(),
            self._angle_rad / DEG,
            ld.high_front_n,
            ld.high_rear_n,
            ld.low_front_n,
            ld.low_rear_n,
            ctx[2],
        )
        self.writer.put(row)
        with self._logged_lock:
            if self._logged_inspection != ctx[0]:
                self._logged, self._logged_inspection = {}, ctx[0]
            self._logged.setdefault(ctx[1], []).append(
                (row.t_s, row.theta_deg, row.high_front_n, row.high_rear_n, row.low_front_n, row.low_rear_n, ctx[2])
            )

    def logged_tilt(self, group_id: int, t0_s: float, t1_s: float) -> TiltSamples:
        """The tilt samples of a group put to the log between t0_s and t1_s (device time, inclusive), selected as
        the log's export selects them (station.log.repository: direction up, hold or down)."""
        with self._logged_lock:
            rows = [
                r for r in self._logged.get(group_id, ()) if t0_s <= r[0] <= t1_s and r[6] in ("up", "hold", "down")
            ]
        return TiltSamples.from_rows(rows)


class RepositoryLog:
    """InspectionLog over station.log.repository.LogRepository, plus the ticket via station.ticket."""

    event_lock_retry_s = 30.0  # host s an event waits for a database another process holds locked
    printer: Any = None  # the ticket's printer backend ([ticket] backend, station.session); None: files in ticket_dir
    config_hash = ""  # station.config.config_hash of the config in use (station.session), sealed with each result

    def __init__(self, repo: Any, station_id: str, ticket_dir: str | None = None, software_version: str = ""):
        self.repo = repo
        self.station_id = station_id
        self.ticket_dir = ticket_dir
        self.software_version = software_version
        # location, time zone, calibration: what the ticket carries beyond the inspection (tui.session sets it)
        self.ticket_extras: Callable[[], Mapping[str, Any]] | None = None
        # events are written by a thread of their own: a transition on the acquisition thread never waits for
        # the database; one the log cannot take is kept (memory and a fallback file) and written late
        from .log.pending import PendingEvents, fallback_path

        url = getattr(getattr(repo, "engine", None), "url", None)
        sqlite = url is not None and url.get_backend_name() == "sqlite"
        self.pending = PendingEvents(fallback_path(url.database) if url is not None and sqlite else None)
        self._events: queue.Queue[PendingEvent | None] = queue.Queue()
        self._worker = threading.Thread(target=self._write_events, name="event-log", daemon=True)
        self._worker.start()

    def _write_events(self) -> None:
        while True:
            item = self._events.get()
            try:
                if item is None:
                    return
                still = self.write_pending() if len(self.pending) else None
                if still is not None:  # the log still fails: this one waits behind the kept ones
                    self.pending.keep(item, still)
                    continue
                try:
                    self._event_now_retrying(item)
                except Exception as exc:
                    if not _log_write_error(exc):
                        raise
                    self.pending.keep(item, str(getattr(exc, "orig", None) or exc).splitlines()[0])
            except Exception:  # noqa: BLE001 - an event that cannot be logged must not stop the others
                log.exception("event not logged")
            finally:
                self._events.task_done()

    def write_pending(self) -> str | None:
        """Write the events kept while the log could not take them, in order, with their original times (into
        their inspection while it is open, at station level once it is sealed); why not, or None when done."""
        return self.pending.write(lambda ev: self._event_now(ev, late=True), _log_write_error)

    def flush(self) -> None:
        """Wait until every queued event is written."""
        self._events.join()

    def stop(self) -> None:
        self._events.put(None)
        self._worker.join(5.0)
        if len(self.pending) and self.write_pending() is not None:
            on_file = self.pending.path is not None and not self.pending.file_failed  # no file for a non-SQLite log
            where = f"in {self.pending.path}" if on_file else "in memory only: lost"
            log.error("%d event(s) the log could not take are %s", len(self.pending), where)

    def recover_open(self) -> list[int]:
        """Close inspections left open by a crash as ABORTED and seal them, with a record of what was measured
        (their raw samples stay); returns their ids. Events a previous run kept in the fallback file go in first."""
        from . import ticket as tk

        why = self.write_pending() if len(self.pending) else None
        if why is not None:
            log.error("events kept from a previous run still cannot be logged: %s", why)
        ids = list(self.repo.open_inspections())
        for i in ids:
            self.repo.add_event(i, "recovery", "station restarted with this inspection open", severity="warning")
            tk.close_with_record(self.repo, i, Verdict.ABORTED, "the station stopped during the inspection (restart)")
        return ids

    def close_left_open(self, keep: int | None) -> list[int]:
        """After the log recovered: close as ABORTED (sealed, with a record) the inspections that ended while it
        could not be written and so stayed open, all but ``keep`` (the one still under way); their ids."""
        from . import ticket as tk

        ids = [i for i in self.repo.open_inspections() if i != keep]
        for i in ids:
            reason = "it ended while the log could not be written (no verdict)"
            tk.close_with_record(self.repo, i, Verdict.ABORTED, reason)
        return ids

    def begin(self, meta: Mapping[str, Any]) -> int:
        iid = int(
            self.repo.create_inspection(
                self.station_id,
                operator=meta["operator"],
                vehicle_id=meta["vehicle_id"],
                plate=meta.get("plate") or None,
                vehicle_class=meta["vehicle_class"],
                station_snapshot=meta.get("station"),
            )
        )
        vehicle = {k: meta[k] for k in VEHICLE_KEYS if meta.get(k)}
        if vehicle:  # the trailer plate and unit numbers (searched by `review list --plate` too)
            self.repo.set_entries(iid, OperatorEntries(), vehicle=vehicle)
        return iid

    def event(self, inspection_id: int, t_s: float, kind: str, text: str) -> None:
        from .log.pending import PendingEvent

        self._events.put(PendingEvent(inspection_id, t_s, kind, text, datetime.now(UTC)))

    def _event_now_retrying(self, ev: PendingEvent) -> None:
        """A database another process holds locked is retried for a bounded time (``event_lock_retry_s``: the
        events have a thread of their own, they may wait longer than the samples)."""
        from .log.writer import LOCK_RETRY_PAUSE_S, is_locked

        give_up = time.monotonic() + self.event_lock_retry_s
        while True:
            try:
                self._event_now(ev)
                return
            except Exception as exc:  # noqa: BLE001 - only a lock is worth waiting for
                if not is_locked(str(exc)) or time.monotonic() >= give_up:
                    raise
                time.sleep(LOCK_RETRY_PAUSE_S)

    def _event_now(self, ev: PendingEvent, late: bool = False) -> None:
        sev = "warning" if ev.kind == "trip" else "info"
        text = ev.text + (f" [logged late: the log could not take it at {ev.at:%H:%M:%S} UTC]" if late else "")
        has_event = getattr(self.repo, "has_event", None)
        if (
            late
            and has_event is not None
            and has_event(ev.inspection_id, ev.kind, ev.at, (text, f"inspection {ev.inspection_id}: {text}"))
        ):
            return  # a replay cut short (a crash) wrote it already: a kept event goes in once
        try:
            self.repo.add_event(ev.inspection_id, ev.kind, text, t_s=ev.t_s, at=ev.at, severity=sev)
        except StationError:  # sealed already: the event stays at station level
            if ev.inspection_id is None:
                raise
            self.repo.add_event(
                None,
                ev.kind,
                f"inspection {ev.inspection_id}: {text}",
                t_s=ev.t_s,
                at=ev.at,
                severity=sev,
                station_id=self.station_id,
            )

    def group(self, inspection_id: int, name: str) -> int:
        return int(self.repo.add_group(inspection_id, name))

    def group_weighed(self, group_id: int, high_n: float, low_n: float, axles: tuple[AxleGeometry, ...]) -> None:
        self.repo.set_group_zero(group_id, high_n, low_n)
        self.repo.set_group_geometry(group_id, axles)

    def group_skipped(self, group_id: int, reason: str) -> None:
        self.repo.skip_group(group_id, reason)

    def tilt_attempts(self, group_id: int, attempts: list[dict[str, Any]]) -> None:
        self.repo.set_tilt_attempts(group_id, attempts)

    def close(self, inspection_id: int, recording: Recording | None, summary: Mapping[str, Any]) -> None:
        self.flush()
        detail = self.repo.get_inspection(inspection_id)
        if detail.summary.closed_at is not None and detail.summary.seal_hash is not None:
            return  # the ticket closed and sealed it
        from . import ticket as tk

        # every outcome is sealed, with a ticket (not printed) recording what was measured
        if summary.get("outcome") == "aborted":
            tk.close_with_record(self.repo, inspection_id, Verdict.ABORTED, summary.get("reason") or "aborted")
        else:
            reason = "; ".join(summary.get("not_assessed") or []) or "no verdict"
            tk.close_with_record(self.repo, inspection_id, Verdict.NOT_ASSESSED, reason)

    def ticket_writer(self, recording: Recording, result: Any, summary: Mapping[str, Any]) -> str | None:
        """Store entries, strip events and result; close, seal and print the ticket to ``ticket_dir``."""
        from . import ticket as tk

        iid = summary["inspection_id"]
        self.flush()  # every event before the seal
        self.repo.set_entries(iid, recording.entries)
        self.repo.set_strip_events(iid, list(recording.strip_events))
        plain = summary.get("analysis") or {}
        if result is not None:
            self.repo.add_result(
                iid,
                plain if isinstance(plain, Mapping) else {"result": plain},
                software_version=self.software_version,
                config_hash=self.config_hash or str(summary.get("config_hash", "")),
            )
        data = ticket_data(recording, summary, self.ticket_extras() if self.ticket_extras is not None else None)
        backend = self.printer or (tk.FileBackend(self.ticket_dir) if self.ticket_dir else None)
        issued = tk.issue_ticket(self.repo, iid, data, backend)
        if issued.printing is None:
            return None
        outcome = issued.printing.result(timeout=30)
        if not outcome.ok:
            raise InputError(f"ticket not printed: {outcome.message}")
        return next((p for p in outcome.paths if p.endswith(".txt")), outcome.paths[0] if outcome.paths else None)


def _log_write_error(exc: BaseException) -> bool:
    """The database refused a write (locked beyond the bound, full, read only, an I/O error): an event it refuses
    is kept and written once the log takes writes again."""
    import sqlite3

    from sqlalchemy.exc import DBAPIError

    return isinstance(exc, (DBAPIError, sqlite3.Error, OSError))


def _local_time(zone: str) -> datetime:
    """Now in the station's zone (IANA name; '' or unknown: the host's zone), aware."""
    now = datetime.now(UTC)
    if zone:
        try:
            from zoneinfo import ZoneInfo

            return now.astimezone(ZoneInfo(zone))
        except Exception:  # noqa: BLE001 - a bad zone name prints the host's local time, still with its zone
            log.warning("unknown time zone %r: the ticket uses the host's zone", zone)
    return now.astimezone()


def _per_group(values: Mapping[str, Any], fmt: Callable[[str, Any], str] = lambda g, v: f"{v}") -> str | None:
    short = {"front": "front", "tractor_rear": "tractor rear", "trailer": "trailer"}
    parts = [f"{short.get(g, g)} {fmt(g, v)}" for g, v in values.items() if v not in (None, "")]
    return ", ".join(parts) or None


def ticket_data(recording: Recording, summary: Mapping[str, Any], extras: Mapping[str, Any] | None = None) -> Any:
    """station.ticket.TicketData from the summary (analysis fields looked up by name, never invented);
    ``extras``: location, timezone, last_calibration (tui.session.ticket_extras)."""
    from . import ticket as tk

    ex = dict(extras or {})
    ins = recording.inspection
    e = recording.entries
    susp: dict[str, str] = dict(e.suspensions)
    for g in e.leaf_springs:
        susp.setdefault(g, "leaf springs (dimensions entered)")
    for g, r in e.axle_rating_kg.items():
        if g in susp:
            susp[g] = f"{susp[g]} @ {r:.0f} kg/axle"
    units = _per_group({k: ins.get(k) for k in ("tractor_unit", "trailer_unit")}, lambda g, v: str(v))

    a = summary.get("analysis") or {}
    a = a if isinstance(a, Mapping) else {}
    try:
        verdict = Verdict.parse(summary.get("verdict"))
    except ValueError:  # no verdict in the summary: the ticket says NOT ASSESSED
        verdict = Verdict.NOT_ASSESSED
    if not verdict.decided:
        verdict = Verdict.NOT_ASSESSED
    groups = tuple(
        tk.TicketGroup(
            name=GROUP_LABELS.get(g["name"], g["name"]),
            axles=len(g["axles"]),
            high_n=g["high_n"],
            low_n=g["low_n"],
            track_m=g["axles"][0]["track_m"] if g["axles"] else None,
            note=g["skipped_reason"],
        )
        for g in summary["groups"]
    )
    interval = a.get("interval_g") or a.get("threshold_interval_g") or (None, None)
    cg = tuple(
        tk.TicketCg(
            GROUP_LABELS.get(c.get("group", ""), str(c.get("group"))), c.get("apparent_z_m"), c.get("model_z_m")
        )
        for c in a.get("cg") or ()
    )
    wp = a.get("would_pass") or {}
    return tk.TicketData(
        station_id=str(recording.station.get("id", "")),
        station_name=str(recording.station.get("name", "")),
        time=_local_time(str(ex.get("timezone") or "")) if extras is not None else datetime.now(UTC),
        operator=str(recording.inspection.get("operator", "")),
        vehicle_id=str(recording.inspection.get("vehicle_id", "")),
        vehicle_class=str(recording.inspection.get("vehicle_class", "general")),
        verdict=verdict,
        reason="; ".join(summary.get("not_assessed") or summary.get("verdict_notes") or [])
        or (None if verdict is not Verdict.NOT_ASSESSED else "no verdict"),
        groups=groups,
        threshold_g=a.get("threshold_g"),
        threshold_lo_g=a.get("threshold_lo_g", interval[0]),
        threshold_hi_g=a.get("threshold_hi_g", interval[1]),
        limit_g=a.get("limit_g"),
        limit_source=a.get("limit_source"),
        cg=cg,
        would_pass_cg_m=wp.get("zs3_max_m"),
        would_pass_lower_by_m=wp.get("lower_load_by_m"),
        plate=ins.get("plate") or None,
        trailer_plate=ins.get("trailer_plate") or None,
        units=units.replace("_unit", "") if units else None,
        location=str(ex.get("location") or "") or None,
        tyres=_per_group(dict(e.tyres)),
        suspensions=_per_group(susp),
        software_version=str(recording.station.get("software_version") or "") or None,
        last_calibration=ex.get("last_calibration"),
    )
