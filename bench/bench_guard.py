"""Guard reaction and a whole simulated inspection (`make bench`).

1. Guard reaction: the simulated deck tilts until the angle guard trips; measured from the host receive time of
   the inclinometer sample that tripped it to the quick-stop frame (controlword 0x02) seen on the CAN bus by a
   second bus handle. p50 / p99 / max over repeated trips; target p99 <= 50 ms.
2. A full automatic inspection of the test1 scenario at x20: wall time, data time, lost samples, verdict.
"""

from __future__ import annotations

import logging
import statistics
import struct
import threading
import time
from pathlib import Path
from tempfile import TemporaryDirectory

import can

from model.units import DEG
from station.config import load_station_config
from station.daq import StampedSample
from station.deck_port import HardwareDeckPort
from station.hardware import build_hardware
from station.inspection import Inspection, InspectionConfig
from station.ports import AngleSample
from station.safety import SafetyConfig, TripCause
from station.sequencer import State

ROOT = Path(__file__).resolve().parents[1]
TRIPS = 30
TRIP_ANGLE_RAD = 0.3 * DEG
TARGET_P99_S = 0.050


class _StopWatch(can.Listener):
    """Host time of every quick-stop RPDO on the bus."""

    def __init__(self, cob_id: int):
        self.cob_id = cob_id
        self.times: list[float] = []
        self.event = threading.Event()

    def on_message_received(self, msg: can.Message) -> None:
        if msg.arbitration_id == self.cob_id and len(msg.data) >= 2:
            (cw,) = struct.unpack_from("<H", msg.data)
            if cw == 0x02:
                self.times.append(time.monotonic())
                self.event.set()


def guard_reaction() -> list[float]:
    cfg = load_station_config(ROOT / "config" / "station.toml")
    hw = build_hardware(cfg, sim=True, time_scale=1.0)
    watcher_bus = can.Bus(interface="virtual", channel=hw.sim.can_channel)
    watch = _StopWatch(0x200 + cfg.drive.node_id)
    notifier = can.Notifier(watcher_bus, [watch])
    # host clock for the stamps: the reaction is a host-time quantity
    port = HardwareDeckPort(hw, max_angle_rad=7.5 * DEG, scale_length_m=8.0, clock=time.monotonic)
    safety = SafetyConfig(max_angle_rad=TRIP_ANGLE_RAD, heartbeat_devices=())
    insp = Inspection(port, InspectionConfig(tilt_angle_rad=0.25 * DEG, safety=safety), clock=time.monotonic)
    trip_sample: list[float] = []

    def mark(sample: StampedSample, state: object) -> None:  # runs right after the monitor, same thread
        if isinstance(sample.raw, AngleSample) and insp.monitor.latched is not None and not trip_sample:
            trip_sample.append(sample.raw.host_t_s)

    insp.daq.add_listener(mark, first=False)
    insp.open(watchdog_hz=0)
    delays: list[float] = []
    try:
        deadline = time.monotonic() + 10
        while not insp.started_up and time.monotonic() < deadline:
            time.sleep(0.01)
        for _ in range(TRIPS):
            trip_sample.clear()
            watch.event.clear()
            port.enable_drive()
            port.command_tilt_rate(1.0 * DEG)
            if not watch.event.wait(10):
                raise RuntimeError("no quick stop seen")
            time.sleep(0.05)
            trip = insp.monitor.latched
            if trip is None or trip.cause is not TripCause.ANGLE_LIMIT or not trip_sample:
                raise RuntimeError(f"unexpected trip {trip}")
            delays.append(watch.times[-1] - trip_sample[0])
            # lower (the trip's own reaction) and wait for level before the next round
            # (home is the lower limit switch: the inclinometer reads its mounting offset there, not zero)
            end = time.monotonic() + 20
            while "level_stop" not in insp._tilt_t and time.monotonic() < end:
                time.sleep(0.01)
            if "level_stop" not in insp._tilt_t:
                raise RuntimeError("the deck did not lower after the trip")
            time.sleep(0.1)
            insp.acknowledge_fault()
            if insp.state is State.RECOVERY:
                insp.confirm_lowering()
                time.sleep(0.5)
    finally:
        insp.close()
        port.close()
        notifier.stop()
        watcher_bus.shutdown()
        hw.close()
    return delays


def full_inspection(time_scale: float = 20.0) -> dict[str, float | int | str]:
    from station.cli.inspect import SimSession

    cfg = load_station_config(ROOT / "config" / "station.toml")
    with TemporaryDirectory() as tmp:
        t0 = time.monotonic()
        with SimSession(cfg, "test1", db=f"{tmp}/log.db", ticket_dir=f"{tmp}/t", time_scale=time_scale) as ses:
            d0 = ses.hw.clock.now_s()
            summary = ses.run(step_timeout_s=600)
            data_s = ses.hw.clock.now_s() - d0
            lost = ses.inspection.daq.lost_samples
        wall = time.monotonic() - t0
    return {"wall_s": wall, "data_s": data_s, "lost": lost, "verdict": summary["verdict"]}


def main() -> None:
    logging.basicConfig(level=logging.ERROR)
    d = sorted(guard_reaction())
    p50 = statistics.median(d)
    p99 = d[min(len(d) - 1, int(round(0.99 * (len(d) - 1))))]
    ok = "OK" if p99 <= TARGET_P99_S else "ABOVE TARGET"
    print("guard reaction: inclinometer sample received -> quick stop on the bus")
    print(f"{'trips':>8} {'p50 ms':>8} {'p99 ms':>8} {'max ms':>8}  target p99 <= {TARGET_P99_S * 1e3:.0f} ms")
    print(f"{len(d):>8} {p50 * 1e3:>8.2f} {p99 * 1e3:>8.2f} {d[-1] * 1e3:>8.2f}  {ok}", flush=True)
    r = full_inspection()
    print("\nfull simulated inspection (test1, x20 requested)")
    print(f"{'wall s':>8} {'data s':>8} {'achieved x':>10} {'lost':>6}  verdict")
    achieved = float(r["data_s"]) / float(r["wall_s"])
    print(f"{r['wall_s']:>8.1f} {r['data_s']:>8.1f} {achieved:>10.1f} {r['lost']:>6}  {r['verdict']}")


if __name__ == "__main__":
    main()
