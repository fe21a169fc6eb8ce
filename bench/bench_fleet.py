"""The fleet: many stations uploading their sealed records concurrently into one office database (`make bench`).

Each simulated station is a real station log (SQLite, signed, anchored: LogRepository) holding INSPECTIONS sealed
inspections with raw samples (a front group weighed static, tractor rear and trailer groups tilted up and down
with SAMPLES samples each), analysis results and printed tickets (text + PDF). Every station runs its own
``station.fleet.sync.Syncer`` in its own process (processes capped by PROCS, the rest as threads), all released
at once against one office (PostgreSQL, the tests' throwaway cluster unless BENCH_FLEET_OFFICE names a database).

Measured: inspections committed per second (office_inspections rows / upload wall time), records and MB per s,
upload latency per record (from its batch leaving the station to the office's commit recorded in the outbox;
p50, p99, max), and afterwards: every station's records held exactly once (count, no gap, no quarantine),
byte-identical to ``build_bundle`` on the station (SHA-256 of every payload), and the office's verification of
every chain and signature. Then the cross-station quality report over the whole office (one station's loads
are x1.03: it must be the one flagged).

Knobs (environment): BENCH_FLEET_STATIONS (50), BENCH_FLEET_INSPECTIONS (200 per station), BENCH_FLEET_SAMPLES
(200 raw samples per tilted group; a real tilt at 100 Hz has some 2,000: fewer keep the generation short, the
records' size scales with it), BENCH_FLEET_BATCH (50 records per batch, the Syncer's default), BENCH_FLEET_PROCS
(50), BENCH_FLEET_OFFICE (an empty office database URL; default: a throwaway cluster with fsync off, as the tests
run it: commit durability is not measured), BENCH_FLEET_DIR (keep the generated station logs there and reuse
them: they take far longer to make than to upload).
"""

from __future__ import annotations

import hashlib
import math
import multiprocessing as mp
import os
import shutil
import statistics
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

STATIONS = int(os.environ.get("BENCH_FLEET_STATIONS", "50"))
INSPECTIONS = int(os.environ.get("BENCH_FLEET_INSPECTIONS", "200"))
SAMPLES = int(os.environ.get("BENCH_FLEET_SAMPLES", "200"))
BATCH = int(os.environ.get("BENCH_FLEET_BATCH", "50"))
PROCS = int(os.environ.get("BENCH_FLEET_PROCS", "50"))
OFFICE = os.environ.get("BENCH_FLEET_OFFICE", "")
KEEP_DIR = os.environ.get("BENCH_FLEET_DIR", "")
# the station whose load cells read x1.03: the quality report must flag it alone (it needs three stations)
DRIFTING = 7 if STATIONS > 7 else (STATIONS - 1 if STATIONS >= 3 else -1)
TICKET = "TILT-DECK TICKET\nplate {plate}\nthreshold {thr:.3f} g\n{seal}\n"


def station_id(k: int) -> str:
    return f"ST-{k:02d}"


# --- the station logs ---------------------------------------------------------------------------------------
def _tilt(iid: int, gid: int, n: int, w: float, z_over_t: float, start: int) -> list[Any]:
    """A rigid body tilted to 6 deg and back: n samples (up, hold, down), loads N on the four pads."""
    from station.log.writer import Sample

    out = []
    for k in range(n):
        phase = k / max(n - 1, 1)
        direction = "up" if phase < 0.45 else ("hold" if phase < 0.55 else "down")
        deg = 6.0 * (min(phase, 0.5) * 2 if phase < 0.5 else (1 - phase) * 2)
        th = math.radians(deg)
        h = w * (0.5 * math.cos(th) - z_over_t * math.sin(th))
        lo = w * math.cos(th) - h
        i = start + k
        out.append(Sample(iid, gid, i, 0.01 * i, 1.7e9 + 0.01 * i, deg, h / 2, h / 2, lo / 2, lo / 2, direction))
    return out


def build_station(path: Path, k: int, inspections: int, samples: int) -> None:
    """One station's sealed log at ``path`` (its key and anchor beside it)."""
    from model.recording import AxleGeometry
    from station.log.repository import LogRepository
    from station.log.seal import seal_text
    from station.log.writer import Sample, SampleWriter

    sid = station_id(k)
    scale = 1.03 if k == DRIFTING else 1.0
    path.parent.mkdir(parents=True, exist_ok=True)
    with LogRepository.open(path) as repo:
        repo.ensure_station(sid, f"Bench station {k}", "bench")
        repo.add_calibration(sid, "zero", "all", 0.0, "bench")
        repo.add_calibration(sid, "inclinometer-zero", "inclinometer", 0.0, "bench")
        for j in range(inspections):
            v = (j * 7 + k) % (inspections * 2)  # a vehicle also seen at other stations, on another occasion
            plate = f"BN-{v:04d}"
            w_front, w_rear, w_trailer = 55e3 + 20 * v, 140e3 + 60 * v, 150e3 + 90 * v
            iid = repo.create_inspection(sid, operator="bench", vehicle_id=f"VIN{v}", plate=plate)
            front = repo.add_group(
                iid,
                "front",
                (AxleGeometry(2.03, 0.0, 1, 1.015),),
                zero_high_n=w_front * scale / 2,
                zero_low_n=w_front * scale / 2,
            )
            groups = []
            for name, w in (("tractor_rear", w_rear), ("trailer", w_trailer)):
                gid = repo.add_group(
                    iid,
                    name,
                    (AxleGeometry(2.05, 0.33, 2, 0.86),),
                    zero_high_n=w * scale / 2,
                    zero_low_n=w * scale / 2,
                )
                groups.append((name, gid, w))
            with SampleWriter(repo.engine, batch_size=1000) as wr:
                wr.put(
                    Sample(iid, front, 0, 0.0, 1.7e9, 0.0, w_front / 4, w_front / 4, w_front / 4, w_front / 4, "static")
                )
                seq = 1
                for _name, gid, w in groups:
                    for smp in _tilt(iid, gid, samples, w * scale, 0.55, seq):
                        wr.put(smp)
                    seq += samples
            z = 1.9 + 0.001 * v
            repo.add_result(
                iid,
                {
                    "assessed": True,
                    "verdict": "PASS",
                    "threshold_g": 0.42 - 0.0001 * v,
                    "zs3_model_m": z,
                    "cg": [{"group": n, "apparent_z_m": z + 0.1, "model_z_m": z} for n, _, _ in groups],
                },
                software_version="bench",
                config_hash="bench",
            )
            thr = 0.42 - 0.0001 * v

            def finish(h: str, n: int, plate: str = plate, thr: float = thr) -> tuple[str, bytes]:
                text = TICKET.format(plate=plate, thr=thr, seal=seal_text(h, n))
                return text, b"%PDF-1.4\n" + text.encode() + b"\n%%EOF\n"

            repo.close_and_seal(
                iid, "PASS", ticket_text=TICKET.format(plate=plate, thr=thr, seal=seal_text(None, None)), finish=finish
            )


def _build_one(args: tuple[str, int, int, int]) -> str:
    path, k, n, s = args
    build_station(Path(path), k, n, s)
    return path


def station_logs(base: Path) -> list[Path]:
    """The stations' logs under ``base`` (made when missing; a marker says they are complete)."""
    marker = base / f"complete-{STATIONS}x{INSPECTIONS}x{SAMPLES}"
    paths = [base / station_id(k) / "station-log.sqlite" for k in range(STATIONS)]
    if marker.exists():
        return paths
    for p in paths:
        if p.parent.exists():
            shutil.rmtree(p.parent)
    t0 = time.perf_counter()
    with mp.get_context("spawn").Pool(max(1, os.cpu_count() or 1)) as pool:
        pool.map(_build_one, [(str(p), k, INSPECTIONS, SAMPLES) for k, p in enumerate(paths)])
    marker.touch()
    print(f"generated {STATIONS} station logs x {INSPECTIONS} inspections in {time.perf_counter() - t0:.0f} s")
    return paths


# --- the upload ---------------------------------------------------------------------------------------------
def _station_sync(path: Path, sid: str, office: str, ready: Any, go: Any, out: dict[str, Any]) -> None:
    from station.fleet.sync import Syncer

    batch_out: list[float] = []
    stamps: dict[int, tuple[float, int]] = {}

    class TimedSyncer(Syncer):
        def _mark_sent(self, held: list[Any]) -> None:  # the outbox row: the office's commit is known here
            super()._mark_sent(held)
            t = time.perf_counter()
            for b, _ in held:
                start = stamps.pop(b.seq, None)
                if start is not None:
                    batch_out.append(t - start[0])

    def on_batch(batch: list[Any]) -> None:
        t = time.perf_counter()
        for b in batch:
            stamps[b.seq] = (t, len(b.payload))
            out["bytes"] += len(b.payload)

    out.update(bytes=0, sent=0, already=0, refused=0, errors=[], latencies=batch_out)
    with TimedSyncer(path, office, sid, batch_records=BATCH, on_batch=on_batch) as syncer:
        syncer.pending_count()  # open the log before the clock starts
        ready.put(sid)
        go.wait()
        out["t0"] = time.perf_counter()
        for _ in range(20):  # a failed attempt (e.g. too many connections) is retried, as the console's loop does
            r = syncer.sync_once()
            out["sent"] += r.sent
            out["already"] += r.already_held
            out["refused"] += len(r.refused)
            if r.error:
                out["errors"].append(r.error)
            if r.pending == 0 or r.refused:
                break
        out["t1"] = time.perf_counter()
        out["pending"] = r.pending


def _worker(jobs: list[tuple[str, str]], office: str, ready: Any, go: Any, results: Any) -> None:
    threads = []
    outs: list[dict[str, Any]] = []
    for path, sid in jobs:
        o: dict[str, Any] = {"station": sid}
        outs.append(o)
        threads.append(threading.Thread(target=_station_sync, args=(Path(path), sid, office, ready, go, o)))
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    results.put(outs)


def _check_station(path: Path, sid: str, office: str) -> dict[str, Any]:
    """Every sealed link of the station held once at the office, byte-identical to build_bundle."""
    from sqlalchemy import select
    from sqlalchemy.orm import Session

    from station.fleet.bundle import build_bundle
    from station.log.db import make_engine, session_factory
    from station.log.models import Seal
    from station.office.db import make_office_engine
    from station.office.models import OfficeRecord

    oe = make_office_engine(office)
    le = make_engine(str(path), must_exist=True)
    try:
        with Session(oe) as s:
            held = {
                seq: sha
                for seq, sha in s.execute(
                    select(OfficeRecord.seq, OfficeRecord.payload_sha256).where(OfficeRecord.station_id == sid)
                )
            }
        with session_factory(le)() as s:
            seals = list(s.scalars(select(Seal).order_by(Seal.id)))
            mismatched = sum(
                1
                for seal in seals
                if held.get(seal.id) != hashlib.sha256(build_bundle(s, seal, sid).payload).hexdigest()
            )
        return {
            "seals": len(seals),
            "held": len(held),
            "lost": len({seal.id for seal in seals} - set(held)),
            "extra": len(set(held) - {seal.id for seal in seals}),
            "mismatched": mismatched,
        }
    finally:
        oe.dispose()
        le.dispose()


def _check_worker(jobs: list[tuple[str, str]], office: str, results: Any) -> None:
    results.put([(sid, _check_station(Path(p), sid, office)) for p, sid in jobs])


def _pct(xs: list[float], p: float) -> float:
    if not xs:
        return math.nan
    ys = sorted(xs)
    return ys[min(len(ys) - 1, max(0, math.ceil(p / 100 * len(ys)) - 1))]


def _spread(jobs: list[tuple[str, str]], n: int) -> list[list[tuple[str, str]]]:
    return [jobs[i::n] for i in range(n) if jobs[i::n]]


def run(office: str, paths: list[Path]) -> dict[str, Any]:
    from sqlalchemy import func, select, text
    from sqlalchemy.orm import Session

    from station.log.signing import read_public
    from station.office import migrate
    from station.office.db import make_office_engine
    from station.office.ingest import register_station
    from station.office.models import OfficeInspection, OfficeQuarantine, OfficeRecord
    from station.office.quality import load_from_office, quality_report
    from station.office.verify import verify_office

    engine = make_office_engine(office)
    migrate.upgrade(engine)
    jobs = [(str(p), station_id(k)) for k, p in enumerate(paths)]
    for log_path, sid in jobs:
        register_station(engine, sid, read_public(Path(log_path).parent / "station-seal.pub"), registered_by="bench")
    ctx = mp.get_context("spawn")
    go = ctx.Event()
    results = ctx.Queue()
    ready = ctx.Queue()
    procs = [ctx.Process(target=_worker, args=(chunk, office, ready, go, results)) for chunk in _spread(jobs, PROCS)]
    for p in procs:
        p.start()
    for _ in jobs:  # every station has imported and opened its log: then all start at once
        ready.get()
    go.set()
    outs: list[dict[str, Any]] = []
    for _ in procs:
        outs += results.get()
    for p in procs:
        p.join()
    t0 = min(o["t0"] for o in outs)
    t1 = max(o["t1"] for o in outs)
    wall = t1 - t0
    with Session(engine) as s:
        n_insp = int(s.scalar(select(func.count()).select_from(OfficeInspection)) or 0)
        n_rec = int(s.scalar(select(func.count()).select_from(OfficeRecord)) or 0)
        n_quar = int(s.scalar(select(func.count()).select_from(OfficeQuarantine)) or 0)
        dup = int(
            s.scalar(
                text(
                    "SELECT count(*) FROM (SELECT station_id, hash FROM office_records "
                    "GROUP BY station_id, hash HAVING count(*) > 1) d"
                )
            )
            or 0
        )
    t_check = time.perf_counter()
    results2 = ctx.Queue()
    checkers = [ctx.Process(target=_check_worker, args=(c, office, results2)) for c in _spread(jobs, 2)]
    for p in checkers:
        p.start()
    checks: dict[str, dict[str, Any]] = {}
    for _ in checkers:
        checks.update(dict(results2.get()))
    for p in checkers:
        p.join()
    t_check = time.perf_counter() - t_check
    t_verify = time.perf_counter()
    verified = verify_office(engine)
    t_verify = time.perf_counter() - t_verify
    t_q = time.perf_counter()
    insp, cals, notes = load_from_office(office)
    report = quality_report(insp, cals, notes=notes)
    t_q = time.perf_counter() - t_q
    engine.dispose()
    lat = [x for o in outs for x in o["latencies"]]
    return {
        "wall": wall,
        "inspections": n_insp,
        "records": n_rec,
        "bytes": sum(o["bytes"] for o in outs),
        "sent": sum(o["sent"] for o in outs),
        "already": sum(o["already"] for o in outs),
        "refused": sum(o["refused"] for o in outs),
        "errors": [e for o in outs for e in o["errors"]],
        "pending": sum(o["pending"] for o in outs),
        "quarantined": n_quar,
        "duplicated": dup,
        "lat": lat,
        "seals": sum(c["seals"] for c in checks.values()),
        "lost": sum(c["lost"] for c in checks.values()),
        "extra": sum(c["extra"] for c in checks.values()),
        "mismatched": sum(c["mismatched"] for c in checks.values()),
        "t_check": t_check,
        "verify_ok": all(v.ok and not v.missing for v in verified),
        "t_verify": t_verify,
        "quality_flagged": report.flagged,
        "quality_occasions": report.occasions,
        "t_quality": t_q,
    }


def main() -> None:
    print(
        f"fleet upload: {STATIONS} stations x {INSPECTIONS} inspections ({SAMPLES} raw samples per tilted group), "
        f"batches of {BATCH}, {min(PROCS, STATIONS)} processes"
    )
    tmp = None
    base = Path(KEEP_DIR) if KEEP_DIR else Path(tmp := tempfile.mkdtemp(prefix="bench-fleet-"))
    cluster = None
    try:
        paths = station_logs(base / "stations")
        office = OFFICE
        if not office:
            from tests.pg_cluster import PgCluster

            cluster = PgCluster(max_connections=max(120, 3 * STATIONS + 20))
            cluster.start()
            office = cluster.create_database("bench_fleet")
        r = run(office, paths)
    finally:
        if cluster is not None:
            cluster.destroy()
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
    lat = r["lat"]
    mb = r["bytes"] / 1e6
    print(
        f"{'stations':>9} {'inspections':>12} {'records':>8} {'MB':>8} {'wall s':>8} {'insp/s':>8} {'rec/s':>8}"
        f" {'MB/s':>6} {'p50 ms':>8} {'p99 ms':>8} {'max ms':>8}"
    )
    print(
        f"{STATIONS:>9} {r['inspections']:>12} {r['records']:>8} {mb:>8.1f} {r['wall']:>8.1f}"
        f" {r['inspections'] / r['wall']:>8.1f} {r['records'] / r['wall']:>8.1f} {mb / r['wall']:>6.2f}"
        f" {1e3 * statistics.median(lat) if lat else math.nan:>8.0f} {1e3 * _pct(lat, 99):>8.0f}"
        f" {1e3 * max(lat, default=math.nan):>8.0f}"
    )
    print(
        f"sealed at the stations {r['seals']}, held at the office {r['records']}: lost {r['lost']}, "
        f"duplicated {r['duplicated'] + r['extra']}, not byte-identical {r['mismatched']}, quarantined "
        f"{r['quarantined']}, refused {r['refused']}, still pending {r['pending']}; already held on retry "
        f"{r['already']}; sync errors {len(r['errors'])}" + (f" (first: {r['errors'][0]})" if r["errors"] else "")
    )
    print(
        f"byte check of every record {r['t_check']:.1f} s; office verify (chains, signatures) "
        f"{'ok' if r['verify_ok'] else 'FAILED'} in {r['t_verify']:.1f} s; quality report over "
        f"{r['inspections']} inspections ({r['quality_occasions']} shared vehicles) in {r['t_quality']:.1f} s, "
        f"flagged {', '.join(r['quality_flagged']) or 'none'}"
        + (f" (expected {station_id(DRIFTING)})" if DRIFTING >= 0 else "")
    )


if __name__ == "__main__":
    main()
