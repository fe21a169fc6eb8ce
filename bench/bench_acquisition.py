"""Acquisition soak: 10 minutes of simulated data time through the real drivers (`make bench`).

4 x 100 Hz loads (one serial frame per 10 ms), 100 Hz inclinometer, 50 Hz drive TPDOs (TPDO1 + TPDO2) and strip
events (a pattern of switches opening and closing), all from the in-process SimDeck at a high time scale. Counts
lost and reordered samples on the station side (must be 0) and the CPU share of one core used by the station's
receiving threads (CAN notifier, load-cell reader, watchdogs), from /proc thread CPU times over wall time.
"""

from __future__ import annotations

import math
import os
import threading
import time
from collections.abc import Iterable
from typing import Any

from drivers.serial_frames import SEQ_MODULO
from station.config import load_station_config
from station.hardware import build_hardware, build_sim_deck

DATA_TIME_S = float(os.environ.get("BENCH_ACQ_DATA_S", "600"))
TIME_SCALE = 40.0


class _SwitchPattern:
    """A stand-in 'vehicle' for the strip: tyre-sized groups of switches closing and opening every 0.25 s."""

    x_front_m = 0.0

    def __init__(self) -> None:
        self.t_s = 0.0

    def step(self, dt_s: float) -> None:
        self.t_s += dt_s

    def creep(self, speed_m_s: float) -> None:
        pass

    def closed_switches(self, placement: Any) -> Iterable[int]:
        k = int(self.t_s / 0.25)
        if k % 2:
            return ()
        start = (k * 37) % 200
        return range(start, start + 25)


def _thread_cpu_s(native_ids: Iterable[int]) -> float:
    tick = os.sysconf("SC_CLK_TCK")
    total = 0.0
    for tid in native_ids:
        try:
            with open(f"/proc/self/task/{tid}/stat") as f:
                fields = f.read().rsplit(")", 1)[1].split()
            total += (int(fields[11]) + int(fields[12])) / tick
        except (OSError, IndexError, ValueError):
            continue
    return total


def _station_threads(hw: Any) -> list[int]:
    sim_ids = set()
    sim = hw.sim
    if sim is not None and sim.network is not None and sim.network.notifier is not None:
        sim_ids = {t.native_id for t in sim.network.notifier._readers if isinstance(t, threading.Thread)}
    out = []
    for t in threading.enumerate():
        if t.native_id is None or t.native_id in sim_ids or t.name == "simdeck-physics":
            continue
        if t is threading.main_thread():
            continue
        out.append(t.native_id)
    return out


def main() -> None:
    config = load_station_config()
    deck = build_sim_deck(config, time_scale=TIME_SCALE)
    deck.world.vehicle = _SwitchPattern()
    deck.strip_placement = object()
    hw = build_hardware(config, sim=True, sim_deck=deck)
    counts = {"drive": 0, "inclinometer": 0, "loadcells": 0, "strip_events": 0}
    gaps = {"drive": 0, "inclinometer": 0, "loadcells": 0}  # samples missing by the device counter
    back = {"drive": 0, "inclinometer": 0, "loadcells": 0}  # counter went backwards or repeated
    last: dict[str, int] = {}
    modulo = {"drive": 1 << 16, "inclinometer": 1 << 16, "loadcells": SEQ_MODULO}

    def seen(name: str, counter: int) -> None:
        counts[name] += 1
        if name in last:
            d = (counter - last[name]) % modulo[name]
            if d == 0 or d > modulo[name] // 2:
                back[name] += 1
            else:
                gaps[name] += d - 1
        last[name] = counter

    hw.drive.add_listener(lambda s: seen("drive", s.stamp.device_counter))
    hw.inclinometer.add_listener(lambda r: seen("inclinometer", r.stamp.device_counter))
    hw.loadcells.add_listener(lambda p: seen("loadcells", p.seq))
    hw.strip.add_event_listener(lambda e: counts.__setitem__("strip_events", counts["strip_events"] + 1))
    try:
        threads = _station_threads(hw)
        cpu0, wall0, t0 = _thread_cpu_s(threads), time.monotonic(), deck.world.t_s
        c0 = dict(counts)
        deck.wait_data_time(DATA_TIME_S, timeout_wall_s=DATA_TIME_S)
        cpu1, wall1, t1 = _thread_cpu_s(threads), time.monotonic(), deck.world.t_s
        got = {k: counts[k] - c0[k] for k in counts}
        span = t1 - t0
        lc = hw.loadcells.health().counters
        dh, ih, sh = hw.drive.health().errors, hw.inclinometer.health().errors, hw.strip.health().errors
        rows = [
            ("drive TPDO1+2", 50.0, got["drive"], gaps["drive"], back["drive"]),
            ("inclinometer", 100.0, got["inclinometer"], gaps["inclinometer"], back["inclinometer"]),
            ("load cells x4", 100.0, got["loadcells"], gaps["loadcells"], back["loadcells"]),
            ("strip events", math.nan, got["strip_events"], sum(v for k, v in sh.items() if "lost" in k), 0),
        ]
        print(
            f"acquisition soak: {span:.0f} s of data time in {wall1 - wall0:.1f} s wall (x{span / (wall1 - wall0):.1f})"
        )
        print(f"{'stream':<16}{'rate Hz':>8}{'expected':>10}{'received':>10}{'lost':>7}{'reordered':>11}")
        for name, rate, n, lost, reord in rows:
            exp = "-" if math.isnan(rate) else f"{rate * span:.0f}"
            rate_s = "-" if math.isnan(rate) else f"{rate:.0f}"
            print(f"{name:<16}{rate_s:>8}{exp:>10}{n:>10}{lost:>7}{reord:>11}")
        print(
            f"driver counters: drive lost {dh.get('lost_samples', 0)} reordered {dh.get('reordered_samples', 0)}; "
            f"inclinometer lost {ih.get('lost_samples', 0)} reordered {ih.get('reordered_samples', 0)}; "
            f"load cells lost {lc.get('lost_frames', 0)} reordered {lc.get('reordered_frames', 0)}; strip {sh}"
        )
        print(f"station receive threads: {len(threads)}; CPU {cpu1 - cpu0:.2f} s over {wall1 - wall0:.1f} s wall = "
              f"{100 * (cpu1 - cpu0) / (wall1 - wall0):.1f} % of one core")  # fmt: skip
        print(f"crc errors {lc.get('crc_errors', 0)}, heartbeat losses "
              f"{dh.get('heartbeat_lost', 0) + ih.get('heartbeat_lost', 0) + sh.get('heartbeat_lost', 0)}")  # fmt: skip
    finally:
        hw.close()


if __name__ == "__main__":
    main()
