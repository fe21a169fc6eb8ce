"""Log write throughput: the raw-sample writer against an SQLite WAL file (`make bench`).

The station needs 100 rows/s per tilt (one row = angle + four pad loads at 100 Hz); the table shows how far
above that the writer is, per batch size, and what sealing and verifying a long inspection cost.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

from station.log.repository import LogRepository
from station.log.writer import Sample, SampleWriter

NEEDED_ROWS_PER_S = 100.0
ROWS = 60_000  # 10 min of tilting at 100 Hz


def _write(repo: LogRepository, iid: int, gid: int, batch: int) -> float:
    t0 = time.perf_counter()
    with SampleWriter(repo.engine, batch_size=batch, flush_interval_s=0.25) as w:
        for i in range(ROWS):
            w.put(Sample(iid, gid, i, i * 0.01, i * 0.01, 0.0006 * i, 1e4, 1e4, 1e4, 1e4, "up"))
    return time.perf_counter() - t0


def main() -> None:
    print("station log: raw-sample writer throughput (SQLite WAL, synchronous=NORMAL)")
    print(f"{'batch':>7} {'rows':>8} {'seconds':>9} {'rows/s':>10} {'x needed':>9}")
    with tempfile.TemporaryDirectory() as d:
        repo = LogRepository.open(Path(d) / "bench.db")
        try:
            last = (0, 0)
            for batch in (50, 200, 500, 2000):
                iid = repo.create_inspection("BENCH", operator="bench")
                gid = repo.add_group(iid, "trailer")
                dt = _write(repo, iid, gid, batch)
                rate = ROWS / dt
                print(f"{batch:>7} {ROWS:>8} {dt:>9.3f} {rate:>10,.0f} {rate / NEEDED_ROWS_PER_S:>9,.0f}")
                last = (iid, gid)
            repo.close_inspection(last[0], "PASS")
            t0 = time.perf_counter()
            repo.seal(last[0])
            t_seal = time.perf_counter() - t0
            t0 = time.perf_counter()
            ok = repo.verify().ok
            t_verify = time.perf_counter() - t0
            print(
                f"seal one inspection of {ROWS} samples: {t_seal * 1e3:.0f} ms; verify-log: {t_verify * 1e3:.0f} ms"
                f" ({'ok' if ok else 'FAILED'})"
            )
        finally:
            repo.close()


if __name__ == "__main__":
    main()
