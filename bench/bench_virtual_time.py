"""Headless inspections in virtual data time, optionally beside CPU-burning processes (issue 12's soak).

Environment: ``BENCH_VT_SCENARIOS`` (comma list, default ``test1``; ``all`` = every scenario),
``BENCH_VT_REPEAT`` (runs per scenario, default 1), ``BENCH_VT_BURNERS`` (CPU-burning processes beside the
runs, default 0; the acceptance soak uses 2). Prints per run: wall s, data s, achieved speed, verdict (and
whether it is the scenario's expected one), safety trips and device faults in the log, and a hash of the whole
recording (same scenario and seed: is it the same recording?), and every warning of the simulated clock (a
lapsed hold, a thread given up: where a run could depend on the host); then a summary per scenario.
"""

from __future__ import annotations

import hashlib
import json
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
    """A hash of everything the recording holds but the host's own marks (its id, wall-clock start, version)."""
    d = json.loads(rec.dumps())
    for key in ("id", "started_at"):
        d.get("inspection", {}).pop(key, None)
    d.get("station", {}).pop("software_version", None)
    return hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()[:12]


class _ClockWarnings(logging.Handler):
    """The simulated clock's warnings (a hold that lapsed, a thread or consumer no longer waited for): each one
    is a moment the run's outcome could depend on the host."""

    def __init__(self) -> None:
        super().__init__(logging.WARNING)
        self.texts: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.texts.append(record.getMessage())


def one_run(scenario: str) -> dict[str, Any]:
    from station.cli.inspect import SimSession
    from station.config import load_station_config

    clock_log = logging.getLogger("sim.clock")
    warned = _ClockWarnings()
    clock_log.setLevel(logging.WARNING)
    clock_log.addHandler(warned)

    cfg = load_station_config(ROOT / "config" / "station.toml")
    with TemporaryDirectory() as tmp:
        t0 = time.monotonic()
        with SimSession(
            cfg, scenario, db=f"{tmp}/log.db", ticket_dir=f"{tmp}/t", virtual_time=True, on_clock=True
        ) as ses:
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
            expected = str(getattr(ses.scenario, "expected_verdict", None) or "")
        wall = time.monotonic() - t0
    clock_log.removeHandler(warned)
    return {
        "scenario": scenario,
        "wall_s": wall,
        "data_s": data_s,
        "verdict": verdict,
        "trips": trips,
        "faults": faults,
        "hash": rec_hash,
        "expected": expected,
        "clock_warnings": warned.texts,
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
    runs: dict[str, list[dict[str, Any]]] = {}
    try:
        for name in scenarios:
            for _ in range(repeat):
                r = one_run(name)
                runs.setdefault(name, []).append(r)
                x = r["data_s"] / r["wall_s"] if r["wall_s"] > 0 else 0.0
                ok = "" if not r["expected"] or r["verdict"] == r["expected"] else f" (expected {r['expected']})"
                print(
                    f"{name:<16} {r['wall_s']:>7.1f} {r['data_s']:>7.1f} {x:>6.1f} {r['trips']:>5} {r['faults']:>6} "
                    f"{r['hash']:>12}  {r['verdict']}{ok}",
                    flush=True,
                )
                for text in r["clock_warnings"]:
                    print(f"    clock: {text}", flush=True)
        print(f"\n{'scenario':<16} {'runs':>4} {'hashes':>6} {'unexpected':>10} {'faults':>6} {'wall s median':>13}")
        for name, rs in runs.items():
            walls = sorted(r["wall_s"] for r in rs)
            wrong = sum(1 for r in rs if r["expected"] and r["verdict"] != r["expected"])
            print(
                f"{name:<16} {len(rs):>4} {len({r['hash'] for r in rs}):>6} {wrong:>10} "
                f"{sum(r['faults'] for r in rs):>6} {walls[len(walls) // 2]:>13.1f}"
            )
    finally:
        stop.set()
        for p in procs:
            p.join(2.0)


if __name__ == "__main__":
    main()
