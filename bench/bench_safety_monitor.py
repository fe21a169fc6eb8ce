"""Per-sample cost of the safety monitor (`make bench`): SafetyMonitor.on_sample over one 6 deg tilt of 10,000
load samples (a long tilt at 100 Hz), host microseconds per sample for the first and the last thousand. The share
trend is a running least-squares line, so the cost stays flat as the tilt grows (a refit per sample grew with it)."""

from __future__ import annotations

import math
import time
from dataclasses import replace
from typing import Any

from model.units import DEG
from station.daq import DeckState, StampedSample
from station.ports import DriveState, LoadSample, PadLoads
from station.safety import SafetyConfig, SafetyMonitor

N = 10_000


class _Port:
    """A deck port that takes every command and does nothing (no trip is expected)."""

    def __getattr__(self, name: str) -> Any:
        return lambda *a, **k: None


def main() -> None:
    mon = SafetyMonitor(_Port(), SafetyConfig(max_angle_rad=7.0 * DEG), clock=lambda: 0.0)  # type: ignore[arg-type]
    mon.arm_tilt(100e3, 0.5)
    base = DeckState(drive_state=DriveState.ENABLED)
    states = []
    for k in range(N):
        a, t = 6.0 * DEG * k / N, k * 0.01
        high = 100e3 * (0.5 * math.cos(a) - 0.9 * math.sin(a))
        low = 100e3 * math.cos(a) - high
        ld = PadLoads(high / 2, high / 2, low / 2, low / 2)
        st = replace(base, t_s=t, angle_rad=a, jack_angle_rad=a, angle_t_s=t, drive_t_s=t, loads=ld)
        states.append((StampedSample(t, "loads", LoadSample(k, t, ld)), st))
    times = []
    for sample, st in states:
        t0 = time.perf_counter()
        mon.on_sample(sample, st)
        times.append(time.perf_counter() - t0)
    assert mon.latched is None, mon.latched
    first, last = sum(times[:1000]) / 1000, sum(times[-1000:]) / 1000
    print(
        f"safety monitor on_sample, {N} load samples of one tilt: first 1000 {first * 1e6:.1f} us/sample, "
        f"last 1000 {last * 1e6:.1f} us/sample, total {sum(times):.3f} s"
    )


if __name__ == "__main__":
    main()
