"""The station side of the upload: the outbox and the Syncer (docs/fleet.md, "The sync protocol").

Every sealed link is a record to upload. A link is pending until the ``uploads`` table (revision 0005) holds
its seq with its hash; that row is written only after the office's transaction for the batch committed, so a
crash or a lost link at any byte leaves the record pending and the next attempt re-sends it, which the office
answers ``already_held`` (idempotent on station id + seq + payload) without storing it twice. A record the office
refuses or quarantines stays pending and is reported; nothing the station holds is ever changed by the office.

The Syncer only reads the log's sealed rows and writes the outbox table, in short transactions of its own: it
never takes the writer lock and never delays an inspection (it runs on its own thread or process).
"""

from __future__ import annotations

import logging
import os
import threading
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from datetime import datetime
from typing import Any

from sqlalchemy import Engine, and_, delete, func, select
from sqlalchemy.dialects.postgresql import insert as pg_insert
from sqlalchemy.dialects.sqlite import insert as sqlite_insert
from sqlalchemy.exc import DBAPIError
from sqlalchemy.orm import Session

from station.log.db import LogError, check_station_database, make_engine, session_factory
from station.log.models import OutboxEntry, Seal, Station, utcnow
from station.office.db import OfficeError, OfficeUnreachable, make_office_engine, safe_url, unreachable
from station.office.ingest import Upload, ingest_batch
from station.office.models import OfficeRecord, OfficeStation

from .bundle import RecordBundle, build_bundle

log = logging.getLogger(__name__)

DEFAULT_INTERVAL_S = 30.0
DEFAULT_BATCH_RECORDS = 50
DEFAULT_BATCH_BYTES = 8 * 1024 * 1024


@dataclass(frozen=True)
class Refusal:
    seq: int
    status: str  # "refused" | "quarantined"
    reason: str


@dataclass
class SyncReport:
    """One ``sync_once``: records the office newly stored, held already, refused (or quarantined), and the
    error that stopped it (None: every pending record was offered)."""

    sent: int = 0
    already_held: int = 0
    refused: list[Refusal] = field(default_factory=list)
    error: str | None = None
    pending: int = 0  # still pending afterwards

    @property
    def ok(self) -> bool:
        return self.error is None and not self.refused

    def to_json(self) -> dict[str, Any]:
        return {
            "ok": self.ok,
            "sent": self.sent,
            "already_held": self.already_held,
            "refused": [{"seq": r.seq, "status": r.status, "reason": r.reason} for r in self.refused],
            "error": self.error,
            "pending": self.pending,
        }


@dataclass(frozen=True)
class SyncStatus:
    """What the console shows: pending records, the last success and the last error, the office (no password)."""

    office: str
    station_id: str | None
    pending: int | None
    last_ok_at: datetime | None
    last_error: str | None
    last_attempt_at: datetime | None
    running: bool = False


class Syncer:
    """Upload the station log's sealed records to the office (``sync_once``, or ``run`` on a thread)."""

    def __init__(
        self,
        log_db_url: str | os.PathLike[str],
        office_url: str,
        station_id: str | None = None,
        *,
        batch_records: int = DEFAULT_BATCH_RECORDS,
        batch_bytes: int = DEFAULT_BATCH_BYTES,
        on_batch: Callable[[list[RecordBundle]], None] | None = None,
    ):
        self.office_url = office_url
        self._log_url = log_db_url
        self._station_id = station_id
        self.batch_records = max(1, int(batch_records))
        self.batch_bytes = max(1, int(batch_bytes))
        self._on_batch = on_batch  # tests: called before each batch is sent
        self._office_engine = make_office_engine(office_url)  # raises OfficeError for a bad URL, before any I/O
        self._log_engine: Engine | None = None
        self._lock = threading.Lock()  # one sync at a time per Syncer
        self._state = threading.Lock()
        self._status = SyncStatus(safe_url(office_url), station_id, None, None, None, None)

    @property
    def office_engine(self) -> Engine:
        """The office database's engine (its pool reconnects after a dropped link or a server restart)."""
        return self._office_engine

    # --- the station log --------------------------------------------------------------------------------
    def _log(self) -> Engine:
        if self._log_engine is None:
            engine = make_engine(self._log_url, must_exist=True)
            try:
                check_station_database(engine)
                from station.log.migrate import current, head

                if current(engine) != head():
                    raise LogError(
                        f"the station log {engine.url.render_as_string(hide_password=True)} is at revision "
                        f"{current(engine)}, not {head()}",
                        "start the station (console or `station inspect`) once to upgrade it, then sync",
                    )
            except BaseException:
                engine.dispose()
                raise
            self._log_engine = engine
        return self._log_engine

    def station_id(self) -> str:
        """The station's id: as given, else the log's one station row."""
        if self._station_id is not None:
            return self._station_id
        with session_factory(self._log())() as s:
            ids = list(s.scalars(select(Station.id).order_by(Station.id)))
        if len(ids) != 1:
            raise LogError(
                "the station log holds " + (f"stations {', '.join(ids)}" if ids else "no station row yet"),
                "give the station's id with --station ID",
            )
        self._station_id = ids[0]
        return ids[0]

    def pending_count(self) -> int:
        with session_factory(self._log())() as s:
            return int(s.scalar(self._pending(select(func.count()).select_from(Seal))) or 0)

    @staticmethod
    def _pending(stmt: Any) -> Any:
        """Seals with no outbox row of the same hash."""
        return stmt.outerjoin(OutboxEntry, and_(OutboxEntry.seq == Seal.id, OutboxEntry.hash == Seal.hash)).where(
            OutboxEntry.seq.is_(None)
        )

    def _next_batch(self, after: int) -> list[RecordBundle]:
        sid = self.station_id()
        out: list[RecordBundle] = []
        size = 0
        with session_factory(self._log())() as s:  # one read transaction: a consistent snapshot of the log
            stmt = self._pending(select(Seal)).where(Seal.id > after).order_by(Seal.id).limit(self.batch_records)
            for seal in s.scalars(stmt):
                b = build_bundle(s, seal, sid)
                if out and size + len(b.payload) > self.batch_bytes:
                    break
                out.append(b)
                size += len(b.payload)
                if len(out) >= self.batch_records:
                    break
        return out

    def _mark_sent(self, held: list[tuple[RecordBundle, datetime | None]]) -> None:
        if not held:
            return
        engine = self._log()
        insert: Any = sqlite_insert if engine.dialect.name == "sqlite" else pg_insert
        rows = [
            {"seq": b.seq, "station_id": b.station_id, "hash": b.hash, "sent_at": utcnow(), "office_received_at": r}
            for b, r in held
        ]
        stmt = insert(OutboxEntry).values(rows)
        # an upsert: another syncer of this log (console and `station sync` side by side) may have marked it first
        stmt = stmt.on_conflict_do_update(
            index_elements=[OutboxEntry.seq],
            set_={
                "hash": stmt.excluded.hash,
                "station_id": stmt.excluded.station_id,
                "sent_at": stmt.excluded.sent_at,
                "office_received_at": stmt.excluded.office_received_at,
            },
        )
        with engine.begin() as conn:
            conn.execute(stmt)

    # --- the office -------------------------------------------------------------------------------------
    def _check_registered(self, station_id: str) -> None:
        try:
            with Session(self._office_engine) as s:
                known = s.get(OfficeStation, station_id) is not None
        except DBAPIError as exc:
            raise unreachable(self._office_engine, exc) from None
        if not known:
            raise OfficeError(
                f"station {station_id!r} is not registered at the office {safe_url(self.office_url)}",
                f"register it there: station office register --office URL --station {station_id} "
                "--public-key station-seal.pub",
            )

    def reconcile(self) -> int:
        """Compare the outbox with what the office holds for this station (after the office was restored to an
        earlier point): outbox rows the office does not hold, with that hash, are removed, so those records are
        pending again. Returns how many. Raises OfficeError / LogError."""
        sid = self.station_id()
        self._check_registered(sid)
        try:
            with Session(self._office_engine) as s:
                held = dict(
                    s.execute(select(OfficeRecord.seq, OfficeRecord.hash).where(OfficeRecord.station_id == sid))
                    .tuples()
                    .all()
                )
        except DBAPIError as exc:
            raise unreachable(self._office_engine, exc) from None
        with session_factory(self._log()).begin() as s:
            rows = s.execute(select(OutboxEntry.seq, OutboxEntry.hash)).tuples().all()
            gone = [seq for seq, h in rows if held.get(seq) != h]
            for i in range(0, len(gone), 500):
                s.execute(delete(OutboxEntry).where(OutboxEntry.seq.in_(gone[i : i + 500])))
        if gone:
            log.warning("sync: %d record(s) marked sent are not at the office: pending again", len(gone))
        return len(gone)

    def sync_once(self) -> SyncReport:
        """Offer every pending record to the office, batch by batch; never raises for the office or the log."""
        with self._lock:
            report = SyncReport()
            started = utcnow()
            try:
                sid = self.station_id()
                self._check_registered(sid)
                after = 0  # refused records stay pending: offered once per sync_once
                while True:
                    batch = self._next_batch(after)
                    if not batch:
                        break
                    if self._on_batch is not None:
                        self._on_batch(batch)
                    outcomes = ingest_batch(self._office_engine, sid, [Upload(sid, b.seq, b.payload) for b in batch])
                    by_seq = {b.seq: b for b in batch}
                    held = [(by_seq[o.seq], o.received_at) for o in outcomes if o.held]
                    self._mark_sent(held)  # only now: the office's transaction has committed
                    for o in outcomes:
                        if o.status == "stored":
                            report.sent += 1
                        elif o.status == "already_held":
                            report.already_held += 1
                        else:
                            report.refused.append(Refusal(o.seq, o.status, o.reason))
                    after = max(b.seq for b in batch)
            except OfficeUnreachable as exc:
                report.error = exc.user_message
            except (OfficeError, LogError) as exc:
                report.error = exc.user_message
            except DBAPIError as exc:  # the station log itself (locked, unreadable)
                report.error = f"cannot read or write the station log: {str(exc.orig).splitlines()[0]}"
            except Exception as exc:  # noqa: BLE001 - the background task must outlive any one bad round
                log.exception("sync: unexpected error")
                report.error = f"unexpected error while syncing ({exc.__class__.__name__}: {exc}); see the log"
            try:
                report.pending = self.pending_count()
            except (LogError, DBAPIError):
                report.pending = -1
            if report.refused and report.error is None:
                report.error = f"{len(report.refused)} record(s) refused by the office: " + "; ".join(
                    f"#{r.seq}: {r.reason}" for r in report.refused[:3]
                )
            self._record(report, started)
            if report.error:
                log.warning("sync: %s", report.error)
            elif report.sent:
                log.info("sync to %s: %d record(s) stored", safe_url(self.office_url), report.sent)
            return report

    def _record(self, report: SyncReport, at: datetime) -> None:
        with self._state:
            self._status = replace(
                self._status,
                station_id=self._station_id,
                pending=report.pending if report.pending >= 0 else self._status.pending,
                last_attempt_at=at,
                last_ok_at=at if report.error is None else self._status.last_ok_at,
                last_error=report.error,
            )

    def status(self) -> SyncStatus:
        """The latest state (thread-safe; no I/O)."""
        with self._state:
            return self._status

    def run(
        self,
        stop: threading.Event,
        interval_s: float = DEFAULT_INTERVAL_S,
        on_report: Callable[[SyncReport], None] | None = None,
    ) -> None:
        """Sync until ``stop`` is set: at once, then every ``interval_s`` (s) or sooner while records are pending
        and the office answers; ``on_report`` gets each round's report."""
        with self._state:
            self._status = replace(self._status, running=True)
        try:
            while not stop.is_set():
                report = self.sync_once()
                if on_report is not None:
                    on_report(report)
                more = report.error is None and report.pending > 0 and report.sent > 0
                stop.wait(0.0 if more else interval_s)
        finally:
            with self._state:
                self._status = replace(self._status, running=False)

    def close(self) -> None:
        self._office_engine.dispose()
        if self._log_engine is not None:
            self._log_engine.dispose()
            self._log_engine = None

    def __enter__(self) -> Syncer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
