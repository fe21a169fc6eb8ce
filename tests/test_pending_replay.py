"""Events kept while the log could not take them are written once (issue 14, the log items): a crash in the
middle of their replay (the station killed after some are in, the fallback file still whole) writes none twice
at the next start, and loses none."""

from __future__ import annotations

import sqlite3
import subprocess
import sys
import textwrap
from datetime import UTC, datetime
from pathlib import Path

from station.inspection import RepositoryLog
from station.log.pending import PendingEvent, fallback_path
from station.log.repository import LogRepository

ROOT = Path(__file__).resolve().parents[1]

_CRASHING_REPLAY = textwrap.dedent(
    """
    import os, sys
    from station.inspection import RepositoryLog
    from station.log.repository import LogRepository

    repo = LogRepository.open(sys.argv[1])
    real, n = repo.add_event, [0]

    def add_event(*a, **k):
        out = real(*a, **k)  # committed: then the station dies (power cut, SIGKILL)
        n[0] += 1
        if n[0] == int(sys.argv[2]):
            os._exit(9)
        return out

    repo.add_event = add_event
    RepositoryLog(repo, "ST-1").recover_open()
    """
)


def _messages(db: Path) -> list[tuple[int | None, str, str]]:
    con = sqlite3.connect(db, timeout=30)
    try:
        return list(con.execute("select inspection_id, kind, message from events order by id"))
    finally:
        con.close()


def test_a_crash_in_the_middle_of_the_replay_writes_no_kept_event_twice(tmp_path: Path) -> None:
    db = tmp_path / "log.db"
    repo = LogRepository.open(db)
    repo.ensure_station("ST-1", "test station")
    iid = int(
        repo.create_inspection(
            "ST-1", operator="op", vehicle_id="V1", plate=None, vehicle_class="general", station_snapshot=None
        )
    )
    repo.close()
    kept = [
        PendingEvent(
            iid,
            10.0 + i,
            "trip" if i == 1 else "info",
            f"kept event {i}",
            datetime(2026, 12, 17, 22, 0, i, 100 + i, UTC),
        )
        for i in range(4)
    ]
    kept.append(PendingEvent(None, None, "log", "kept station event", datetime(2026, 12, 17, 22, 0, 9, 7, UTC)))
    path = fallback_path(str(db))
    assert path is not None
    path.write_text("".join(e.to_json() + "\n" for e in kept), encoding="utf-8")  # what the last run left

    # the next start replays them and is killed right after the second is committed
    done = subprocess.run([sys.executable, "-c", _CRASHING_REPLAY, str(db), "2"], cwd=ROOT, check=False)
    assert done.returncode == 9
    assert path.exists()  # cut short: the file still holds all five
    assert sum("kept" in m for _, _, m in _messages(db)) == 2

    # the start after: the replay goes on from where the log stands
    repo = LogRepository.open(db)
    store = RepositoryLog(repo, "ST-1")
    try:
        assert len(store.pending) == 5
        assert store.recover_open() == [iid]
        assert len(store.pending) == 0 and not path.exists()
    finally:
        store.stop()
    rows = _messages(db)
    for ev in kept:
        mine = [r for r in rows if ev.text in r[2]]
        assert len(mine) == 1, (ev, mine)  # once: never twice, never lost
        assert "logged late" in mine[0][2] and mine[0][1] == ev.kind
        assert mine[0][0] == ev.inspection_id  # into its inspection, still open at the replay
    report = repo.verify()
    assert report.ok, [p.what for p in report.problems]
    repo.close()


def test_the_same_text_at_another_time_is_a_new_event(tmp_path: Path) -> None:
    """The log refuses only the very event it holds (same kind, wall time and text): a repeated message is kept."""
    repo = LogRepository.open(tmp_path / "log.db")
    repo.ensure_station("ST-1", "test station")
    store = RepositoryLog(repo, "ST-1")
    try:
        a = PendingEvent(None, None, "device", "loadcells: not healthy", datetime(2026, 12, 17, 22, 0, 0, 1, UTC))
        b = PendingEvent(None, None, "device", "loadcells: not healthy", datetime(2026, 12, 17, 22, 0, 0, 2, UTC))
        for ev in (a, a, b):
            store.pending.keep(ev, "test")
        assert store.write_pending() is None
    finally:
        store.stop()
    assert sum("loadcells: not healthy" in m for _, _, m in _messages(tmp_path / "log.db")) == 2
    repo.close()
