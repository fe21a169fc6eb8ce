"""Simulated deck physics: CPU per second of data time, stepped from this thread (no physics thread, no station).

A scenario's vehicle (default test1) drives over the strip onto the scale, one group after the other; each group
is tilted to 6 deg at about 0.25 deg/s through the simulated drive (CiA 402 objects written on its node), held
2 s and brought back to level. The deck is stepped with ``start(run=False)`` + ``advance(0.01)`` (10 steps of
1 ms, then one indicator emission: the physics thread's pass). The station's ends are read between passes (the
CAN frames on a second virtual bus, the serial bytes from the pty) and hashed: the same seed must give the same
bytes on the wire whatever the implementation. Only the CPU of ``advance()`` is counted (``time.thread_time``).

Environment: BENCH_SIM_SCENARIO (test1), BENCH_SIM_GROUPS (comma list, default every group),
BENCH_SIM_RECORD=path.npz: the first run writes the pad loads and wire digests there, later runs compare with it.
"""

from __future__ import annotations

import hashlib
import math
import os
import struct
import time
from pathlib import Path
from typing import Any

import numpy as np

from sim.deck import SimDeckConfig
from sim.scenarios import DEFAULT_SCALE_END_M, DEFAULT_SCALE_START_M, build_sim_deck
from sim.vehicle_motion import ScaleSection

SCENARIO = os.environ.get("BENCH_SIM_SCENARIO", "test1")
GROUPS = tuple(g for g in os.environ.get("BENCH_SIM_GROUPS", "").split(",") if g)
RECORD = os.environ.get("BENCH_SIM_RECORD", "")
PASS_S = 0.01  # data time per pass, as the physics thread's
TILT_DEG, TILT_RATE_DEG_S, HOLD_S = 6.0, 0.25, 2.0


class _Wire:
    """The station's ends of the wires: drains them and hashes what arrived, in order."""

    def __init__(self, deck: Any) -> None:
        self.bus = deck.open_can_bus()
        self.fd = os.open(deck.serial_url, os.O_RDONLY | os.O_NOCTTY | os.O_NONBLOCK)
        self.can_hash = hashlib.sha256()
        self.serial_hash = hashlib.sha256()
        self.can_frames = 0
        self.serial_bytes = 0

    def drain(self) -> None:
        while (msg := self.bus.recv(0.0)) is not None:
            self.can_hash.update(struct.pack("<IB", msg.arbitration_id, len(msg.data)) + bytes(msg.data))
            self.can_frames += 1
        while True:
            try:
                data = os.read(self.fd, 65536)
            except BlockingIOError:
                break
            if not data:
                break
            self.serial_hash.update(data)
            self.serial_bytes += len(data)

    def close(self) -> None:
        self.bus.shutdown()
        os.close(self.fd)


class _Run:
    def __init__(self, deck: Any, wire: _Wire) -> None:
        self.deck = deck
        self.wire = wire
        self.cpu_s = 0.0
        self.wall_s = 0.0

    def step(self) -> None:
        c0, w0 = time.thread_time(), time.perf_counter()
        self.deck.advance(PASS_S)
        self.cpu_s += time.thread_time() - c0
        self.wall_s += time.perf_counter() - w0
        self.wire.drain()

    def run_for(self, dt_s: float) -> None:
        for _ in range(round(dt_s / PASS_S)):
            self.step()

    def until(self, pred: Any, max_s: float, what: str) -> None:
        t_end = self.deck.world.t_s + max_s
        while not pred():
            if self.deck.world.t_s > t_end:
                raise RuntimeError(f"bench_sim: {what} not reached within {max_s} s of data time")
            self.step()


def _write(node: Any, index: int, fmt: str, value: int) -> None:
    node.set_data(index, 0, struct.pack(fmt, value))


def main() -> None:
    cfg = SimDeckConfig(serial="pty", seed=7)
    deck = build_sim_deck(SCENARIO, cfg)
    loads: list[tuple[float, float, float, float]] = []
    model = deck.world.pad_load_model

    def recorded(world: Any) -> tuple[float, float, float, float]:
        out = model(world)
        loads.append(out)
        return out

    deck.world.pad_load_model = recorded
    deck.start(run=False)
    wire = _Wire(deck)
    attach = getattr(deck, "attach_serial_reader", None)
    if attach is not None:  # the deck's line stays silent until the station's reader is attached
        attach(lambda: wire.serial_bytes)
    run = _Run(deck, wire)
    try:
        motion, drive, kin = deck.world.vehicle, deck.drive, deck.kinematics
        run.step()  # the strip boots on its first scan
        for node in (drive.node, deck.inclinometer.node, deck.strip.node):
            node.nmt._state = 5  # what the station's NMT start does
        _write(drive.node, 0x6060, "<b", 3)  # profile velocity mode
        for cw in (0x06, 0x07, 0x0F):  # shutdown, switch on, enable operation
            _write(drive.node, 0x6040, "<H", cw)
        s0, s1 = kin.stroke_from_angle(0.0), kin.stroke_from_angle(math.radians(TILT_DEG))
        v_um_s = round((s1 - s0) / (TILT_DEG / TILT_RATE_DEG_S) * 1e6)
        scale = ScaleSection(DEFAULT_SCALE_START_M, DEFAULT_SCALE_END_M)
        run.run_for(1.0)
        for group in GROUPS or motion.layout.groups:
            motion.drive_to(motion.front_position_for_group(group, scale), 1.5)
            run.until(lambda: motion.arrived and motion.standstill, 60.0, f"{group} on the scale")
            run.run_for(1.0)
            _write(drive.node, 0x60FF, "<i", v_um_s)
            run.until(lambda: deck.world.deck_angle_rad >= math.radians(TILT_DEG), 60.0, f"{TILT_DEG} deg")
            _write(drive.node, 0x60FF, "<i", 0)
            run.run_for(HOLD_S)
            _write(drive.node, 0x60FF, "<i", -v_um_s)
            run.until(lambda: deck.jack.lower_switch and deck.jack.at_rest, 60.0, "level")
            _write(drive.node, 0x60FF, "<i", 0)
            run.run_for(1.0)
        data_s = deck.world.t_s
    finally:
        wire.close()
        deck.stop()
    print(
        f"{SCENARIO} ({', '.join(GROUPS or motion.layout.groups)}): {data_s:.1f} s of data time, {deck.steps} steps, "
        f"{len(loads)} load emissions, {wire.can_frames} CAN frames, {wire.serial_bytes} serial bytes"
    )
    print(f"physics CPU: {run.cpu_s:.2f} s = {1e3 * run.cpu_s / data_s:.1f} ms per s of data time")
    print(f"steps/s: {deck.steps / run.wall_s:.0f} (wall of advance()), x{data_s / run.cpu_s:.1f} of real time")
    print(f"wire: CAN sha256 {wire.can_hash.hexdigest()[:16]}, serial sha256 {wire.serial_hash.hexdigest()[:16]}")
    if RECORD:
        _compare_or_save(Path(RECORD), np.array(loads), wire)


def _compare_or_save(path: Path, loads: np.ndarray, wire: _Wire) -> None:
    digests = np.array([wire.can_hash.hexdigest(), wire.serial_hash.hexdigest()])
    if not path.exists():
        np.savez(path, loads=loads, digests=digests)
        print(f"recorded to {path}")
        return
    ref = np.load(path)
    if ref["loads"].shape != loads.shape:
        print(f"against {path}: {loads.shape[0]} emissions, the record has {ref['loads'].shape[0]}")
        return
    rel = float(np.max(np.abs(loads - ref["loads"]) / np.maximum(np.abs(ref["loads"]), 1.0)))
    same = [a == b for a, b in zip(digests, ref["digests"], strict=True)]
    print(f"against {path}: max relative load difference {rel:.2e}; CAN bytes same: {same[0]}, serial: {same[1]}")


if __name__ == "__main__":
    main()
