"""Console benchmark: the screen refresh rate achieved while the simulated deck streams at full rate (load cells
100 Hz, angle and drive at their CAN rates, strip events as the vehicle crosses), and the acquisition's lost
samples with the console open (must be 0). The console runs headless (App.run_test) at 80x24 on the Deck screen.
"""

from __future__ import annotations

import asyncio
import logging
import tempfile
import time
from pathlib import Path

DURATION_S = 8.0  # wall seconds per row
REFRESH_HZ = 15.0


async def _run(time_scale: float, tmp: Path) -> tuple[float, int, int, float]:
    from tui.app import StationConsole
    from tui.session import build_session

    s = build_session(
        None,
        sim=True,
        db=str(tmp / f"bench-{time_scale:g}.sqlite"),
        scenario="test1",
        time_scale=time_scale,
        ticket_dir=tmp / "tickets",
        data_dir=tmp,
    )
    try:
        app = StationConsole(s, refresh_hz=REFRESH_HZ)
        async with app.run_test(size=(80, 24)) as pilot:
            await pilot.pause(0.5)
            s.drive_forward(0.3)  # the vehicle crosses the strip onto the scale: every stream is busy
            lost0 = s.inspection.snapshot().lost_samples
            n0, t0 = app.refreshes, time.perf_counter()
            data0 = s.sim_deck.world.t_s
            await pilot.pause(DURATION_S)
            dt = time.perf_counter() - t0
            rate = (app.refreshes - n0) / dt
            view = s.inspection.snapshot()
            data_rate = (s.sim_deck.world.t_s - data0) / dt
            return rate, view.lost_samples - lost0, view.lost_samples, data_rate
    finally:
        s.close()


def main() -> None:
    logging.disable(logging.WARNING)  # the drivers' warnings would flood the table
    print(
        f"console: refresh rate (target {REFRESH_HZ:.0f} Hz, required 10-20) and lost samples, {DURATION_S:.0f} s each"
    )
    print(f"{'time scale':>10} {'refresh Hz':>11} {'lost (run)':>11} {'lost (total)':>13} {'data s/wall s':>14}")
    try:
        with tempfile.TemporaryDirectory() as d:
            for scale in (1.0, 5.0, 20.0):
                rate, lost, total, data_rate = asyncio.run(_run(scale, Path(d)))
                print(f"{scale:>10.0f} {rate:>11.1f} {lost:>11d} {total:>13d} {data_rate:>14.1f}")
    finally:
        logging.disable(logging.NOTSET)


if __name__ == "__main__":
    main()
