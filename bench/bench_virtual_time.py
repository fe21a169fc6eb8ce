"""Headless inspections in virtual data time, optionally beside CPU-burning processes (issue 12's soak).

Environment: ``BENCH_VT_SCENARIOS`` (comma list, default ``test1``; ``all`` = every scenario),
``BENCH_VT_REPEAT`` (runs per scenario, default 1), ``BENCH_VT_BURNERS`` (CPU-burning processes beside the
runs, default 0; the acceptance soak uses 2). Prints per run: wall s, data s, achieved speed, verdict, safety
trips and device faults in the log, and a hash of the recording's tilt samples (same scenario and seed: is it
the same recording?).
"""

from __future__ import annotations

import hashlib
import logging
import multiprocessing as mp
import os
import time
from pathlib import Path
from tempfile import TemporaryDirectory
from typing import Any

ROOT = Path(__file__).resolve().parents[1]


def _burn(stop: Any) -> None:
    x = 0
    while not stop.is_set():
        for i in range(100_000):
            x ^= i


def _recording_hash(rec: Any) -> str:
    h = hashlib.sha256()
    for g in rec.groups:
        h.update(g.name.encode())
        if g.tilt is not None:
            t = g.tilt
            for col in (t.t_s, t.theta_deg, t.high_front_n, t.high_rear_n, t.low_front_n, t.low_rear_n):
                h.update(repr([round(float(v), 9) for v in col]).encode())
    return h.hexdigest()[:12]


def one_run(scenario: str) -> dict[str, Any]:
    from station.cli.inspect import SimSession
    from station.config import load_station_config

    cfg = load_station_config(ROOT / "config" / "station.toml")
    with TemporaryDirectory() as tmp:
        t0 = time.monotonic()
        with SimSession(cfg, scenario, db=f"{tmp}/log.db", ticket_dir=f"{tmp}/t", virtual_time=True) as ses:
            d0 = ses.hw.clock.now_s()
            try:
                summary = ses.run(step_timeout_s=1800)
                verdict = str(summary.get("verdict"))
            except Exception as exc:  # noqa: BLE001 - a failed run is a row of the table, not the end of it
                verdict = f"aborted: {getattr(exc, 'user_message', exc)}"
            data_s = ses.hw.clock.now_s() - d0
            events = list(ses.inspection._events)
            trips = sum(1 for e in events if e.kind == "trip")
            faults = sum(1 for e in events if e.kind == "device" and "healthy again" not in e.text)
            rec_hash = _recording_hash(ses.inspection.recording())
        wall = time.monotonic() - t0
    return {
        "scenario": scenario,
        "wall_s": wall,
        "data_s": data_s,
        "verdict": verdict,
        "trips": trips,
        "faults": faults,
        "hash": rec_hash,
    }


def main() -> None:
    logging.basicConfig(level=logging.ERROR)
    from sim.scenarios import scenario_names

    names = os.environ.get("BENCH_VT_SCENARIOS", "test1")
    scenarios = list(scenario_names()) if names == "all" else [n for n in names.split(",") if n]
    repeat = int(os.environ.get("BENCH_VT_REPEAT", "1"))
    burners = int(os.environ.get("BENCH_VT_BURNERS", "0"))
    stop = mp.Event()
    procs = [mp.Process(target=_burn, args=(stop,), daemon=True) for _ in range(burners)]
    for p in procs:
        p.start()
    print(f"headless inspections in virtual time, {burners} CPU burner(s) beside them; target test1 <= 10 s wall")
    print(f"{'scenario':<16} {'wall s':>7} {'data s':>7} {'x':>6} {'trips':>5} {'faults':>6} {'hash':>12}  verdict")
    try:
        for name in scenarios:
            for _ in range(repeat):
                r = one_run(name)
                x = r["data_s"] / r["wall_s"] if r["wall_s"] > 0 else 0.0
                print(
                    f"{name:<16} {r['wall_s']:>7.1f} {r['data_s']:>7.1f} {x:>6.1f} {r['trips']:>5} {r['faults']:>6} "
                    f"{r['hash']:>12}  {r['verdict']}",
                    flush=True,
                )
    finally:
        stop.set()
        for p in procs:
            p.join(2.0)


if __name__ == "__main__":
    main()
