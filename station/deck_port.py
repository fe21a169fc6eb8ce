"""HardwareDeckPort: the DeckPort over the drivers of station.hardware.DeckHardware (real or simulated wires).

Samples: each driver's listener turns its reading into a station.ports sample stamped with the host's
monotonic clock at receipt (the load-cell frames also carry their 16-bit sequence counter, which the Daq
uses as the timebase). Pad tare is removed here, so the station only ever sees net loads.

Commands: ``stop_now()`` sends the quick stop at once from the calling thread (the safety monitor calls it on
the acquisition thread). Every other command goes through one command thread in order, because enabling
the CiA 402 drive waits for its statusword, which arrives on the same CANopen thread that delivers samples.
A quick stop drops the commands still queued. The port also stops the jacks itself at either limit switch.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import queue
import threading
import time
from collections import deque
from collections.abc import Callable, Mapping
from typing import Any

from drivers.canopen_common import timekeeping
from drivers.cia402 import Cia402State, is_fault
from drivers.errors import DeviceFault, DeviceTimeout
from model.recording import AxleGeometry
from model.units import DEG

from .ports import (
    AngleSample,
    DeckLimits,
    DeviceHealth,
    DriveSample,
    DriveState,
    LoadSample,
    PadLoads,
    SampleCallback,
    StripEvent,
)
from .strip_positions import PadGeometry, PadSample, front_position_at

log = logging.getLogger(__name__)

_STATES: dict[Cia402State, DriveState] = {
    Cia402State.OPERATION_ENABLED: DriveState.ENABLED,
    Cia402State.QUICK_STOP_ACTIVE: DriveState.QUICK_STOP,
    Cia402State.FAULT: DriveState.FAULT,
    Cia402State.FAULT_REACTION_ACTIVE: DriveState.FAULT,
    Cia402State.SWITCH_ON_DISABLED: DriveState.DISABLED,
    Cia402State.READY_TO_SWITCH_ON: DriveState.DISABLED,
    Cia402State.SWITCHED_ON: DriveState.DISABLED,
    Cia402State.NOT_READY_TO_SWITCH_ON: DriveState.DISABLED,
    Cia402State.UNKNOWN: DriveState.UNKNOWN,
}
_PADS = ("high_front", "high_rear", "low_front", "low_rear")
REST_MIN_LOAD_N = 2000.0  # a load on the pads this large (tare removed) is a vehicle (the lightest axle: ~10 kN)
REST_JOIN_S = 0.5  # rest samples closer than this (host s) make one interval
PAD_SAMPLES_KEPT = 60_000  # loaded pad samples kept for the axle positions: 10 min at 100 Hz
# A quick stop brakes the jacks with the drive's quick-stop deceleration (0x6085, 0.1 m/s^2 on the simulated
# drive). Enabling the drive before they are at rest (enable operation from QUICK STOP ACTIVE is transition 16;
# a re-enable from SWITCH ON DISABLED is as quick) finishes the stop with the profile deceleration (0.02 m/s^2):
# the deck rose 0.22 deg instead of 0.04 deg after a trip at 0.5 deg/s. So every command after a quick stop that
# could drive the jacks waits for them to be at rest first, this long at most (drive-clock s; the quick stop
# takes 0.2 s from full speed). docs/hardware.md, "Trip reaction".
QUICK_STOP_REST_S = 2.0


def drive_state(state: Cia402State) -> DriveState:
    """The station's reduction of a CiA 402 state."""
    return _STATES[state]


def _no_hold() -> None:
    """The release of a hold on a clock that has none."""


class HardwareDeckPort:
    """DeckPort over a DeckHardware. ``clock``: host seconds (monotonic) for the receive stamps.
    ``strip_to_scale_m``: from the strip's centre line to the pads' entry-end cell line (config [deck]
    scale_start_x_m - strip_x_m), m; given, the drive axles' distances behind the front axle come from the pads
    (station.strip_positions) and survive a stop between the crossings."""

    def __init__(
        self,
        hw: Any,
        *,
        max_angle_rad: float,
        scale_length_m: float,
        tare_high_n: float = 0.0,
        tare_low_n: float = 0.0,
        max_rate_rad_s: float = 1.0 * DEG,
        clock: Callable[[], float] = time.monotonic,
        strip_to_scale_m: float | None = None,
    ):
        self.hw = hw
        self.kin = hw.kinematics
        self.limits = DeckLimits(max_angle_rad, max_rate_rad_s, scale_length_m)
        self.clock = clock
        self._tare = (tare_high_n / 2, tare_high_n / 2, tare_low_n / 2, tare_low_n / 2)
        self._callbacks: list[SampleCallback] = []
        self._jack_angle = math.nan
        self._direction = 0  # +1 raising, -1 lowering, 0 still: for the limit-switch stops
        self._groups: tuple[tuple[str, tuple[AxleGeometry, ...]], ...] = ()
        self._axles_from: tuple[int, int] = (-1, -1)  # (contacts, rest intervals) of the cached decode
        # the vehicle at rest on the pads (the indicator's motion flag off, a load on them): host-time intervals
        # [start, end, sum of totals, samples], so the strip decoder does not take a distance across a stop for one
        # travelled at the crossing speed
        self._rest_host: list[list[float]] = []
        self._strip_offset_s: float | None = None  # strip device time - host time, s (latest strip event)
        # loaded pad samples (host time, far-end cells, total), for the axle positions across a stop
        self._pad_geometry = (
            None if strip_to_scale_m is None else PadGeometry(float(strip_to_scale_m), float(scale_length_m))
        )
        self._pad_samples: deque[PadSample] = deque(maxlen=PAD_SAMPLES_KEPT)
        self._pad_placed: dict[float, tuple[float, float]] = {}  # drive axle (t_on_s) -> (behind front m, 95% m)
        self._pending: queue.SimpleQueue[tuple[int, str, float] | None] = queue.SimpleQueue()
        self._calls: queue.SimpleQueue[Callable[[], None]] = queue.SimpleQueue()  # "call" commands, in order
        self._gen = 0  # bumped by stop_now: queued commands of an older generation are dropped
        self._lock = threading.Lock()
        self.command_errors: list[str] = []
        self._safe_stopped = False
        self._stopping = False  # a quick stop sent; the jacks not yet seen at rest after it
        # a virtual clock (sim/clock.py) is held while commands are queued or running, so each is done at the data
        # time it was given (the simulated drive answers at once); not while the command thread waits in data time
        self._outstanding = 0  # commands queued or running
        self._awaiting = False  # the command thread waits for the jacks to come to rest (in data time)
        self._clock_release: Callable[[], None] = _no_hold
        self._worker = threading.Thread(target=self._run, name="deck-commands", daemon=True)
        self._worker.start()
        hw.drive.add_listener(self._on_drive)
        hw.inclinometer.add_listener(self._on_angle)
        hw.strip.add_event_listener(self._on_strip)
        hw.loadcells.add_listener(self._on_loads)

    @property
    def timebase(self) -> Any:
        """The clock every stamp uses (drivers.canopen_common.Clock; a simulated deck's may be virtual)."""
        return self.hw.clock

    # --- samples --------------------------------------------------------------------------
    def subscribe(self, callback: SampleCallback) -> None:
        self._callbacks.append(callback)

    def _emit(self, sample: Any) -> None:
        for cb in self._callbacks:
            cb(sample)

    def _on_drive(self, st: Any) -> None:
        angle = self.kin.angle_from_stroke(st.position_m)
        rate = self.kin.rate_for_jack_velocity(angle, st.velocity_m_s)
        self._jack_angle = angle
        if (self._direction < 0 and st.lower_limit) or (self._direction > 0 and st.upper_limit):
            self._direction = 0
            self.hw.drive.stop()  # one frame: safe on the CANopen thread
            log.info("jacks at the %s limit switch: stopped", "lower" if st.lower_limit else "upper")
        self._emit(
            DriveSample(
                None, self.clock(), drive_state(st.state), angle, rate, bool(st.lower_limit), bool(st.upper_limit)
            )
        )

    def _on_angle(self, r: Any) -> None:
        counter = getattr(getattr(r, "stamp", None), "device_counter", None)  # 16-bit TPDO counter: the step guard
        self._emit(AngleSample(None if counter is None else int(counter), self.clock(), r.angle_rad))

    def _on_strip(self, ev: Any) -> None:
        dev = getattr(ev, "device_t_s", None)
        if isinstance(dev, (int, float)):
            self._strip_offset_s = float(dev) - self.clock()
        self._emit(StripEvent(None, self.clock(), frozenset(ev.closed)))

    def _on_loads(self, p: Any) -> None:
        t = self._tare
        loads = PadLoads(p.high_front_n - t[0], p.high_rear_n - t[1], p.low_front_n - t[2], p.low_rear_n - t[3])
        faults = (
            tuple(f"overload {n}" for n, o in zip(_PADS, p.overload, strict=True) if o)
            + tuple(f"channel fault {n}" for n, f in zip(_PADS, p.fault, strict=True) if f)
            + tuple(f"noisy {n}" for n, z in zip(_PADS, getattr(p, "noisy", ()), strict=False) if z)
        )
        self._emit(LoadSample(int(p.seq), self.clock(), loads, bool(p.motion), faults))  # the guard's sample first
        try:
            self._note_rest(loads, bool(p.motion))
        except Exception:  # noqa: BLE001 - the axle positions' bookkeeping must never cost the acquisition
            log.exception("pad rest bookkeeping failed")

    # --- commands -------------------------------------------------------------------------
    def stop_now(self) -> None:
        with self._lock:
            self._gen += 1
            self._direction = 0
            self._stopping = True
        self.hw.drive.quick_stop()

    def safe_stop(self, reason: str) -> list[str]:
        """The drive does not answer: use every channel left, at once, from the calling thread. Stop the
        station's heartbeat (the drive's consumer watchdog 0x1016 faults it), send NMT stop (its abort-connection
        reaction), and trip the hardware safe-stop output. Returns what was done, in plain words."""
        with self._lock:
            self._gen += 1
            self._direction = 0
            self._safe_stopped = True
        done: list[str] = []
        drive = self.hw.drive
        for what, step in (
            ("station heartbeat stopped (drive consumer watchdog)", drive.stop_master_heartbeat),
            ("NMT stop sent to the drive", drive.nmt_stop),
            (f"safe-stop output {self.hw.safe_stop.name} tripped", lambda: self.hw.safe_stop.trip(reason)),
        ):
            try:
                step()
            except Exception as exc:  # noqa: BLE001 - every channel is tried, whatever the others do
                log.error("safe stop: %s failed: %s", what, exc)
                continue
            if "output" in what and not self.hw.safe_stop.wired:
                what = "no hardware safe-stop output is wired"
            done.append(what)
        return done

    @property
    def safe_stopped(self) -> bool:
        return self._safe_stopped

    def release_safe_stop(self) -> None:
        """After the operator's acknowledgement: release the output, produce the heartbeat again, NMT start the
        drive and reset the fault the safe stop caused (on the command thread: the reset waits for the drive)."""
        self._enqueue("rearm")

    def enable_drive(self) -> None:
        self._enqueue("enable")

    def disable_drive(self) -> None:
        self._enqueue("disable")

    def command_tilt_rate(self, rate_rad_s: float) -> None:
        if abs(rate_rad_s) > self.limits.max_rate_rad_s:
            raise ValueError(f"tilt rate {rate_rad_s / DEG:.3f} deg/s is above the deck's limit")
        self._enqueue("rate", rate_rad_s)

    def hold(self) -> None:
        self._enqueue("hold")

    def lower(self, rate_rad_s: float) -> None:
        self._enqueue("lower", abs(rate_rad_s))

    def _hold_clock(self) -> Callable[[], None]:
        """Hold a virtual clock's data time (sim/clock.py) until the returned release is called."""
        hold = getattr(self.hw.clock, "hold", None)
        return hold() if callable(hold) else _no_hold

    def _enqueue(self, name: str, value: float = 0.0) -> None:
        with self._lock:
            self._outstanding += 1
            self._hold_while_busy()
            self._pending.put((self._gen, name, value))

    def _hold_while_busy(self) -> None:
        """Hold the clock if commands are outstanding and none waits in data time (the caller holds the lock)."""
        if self._outstanding > 0 and not self._awaiting and self._clock_release is _no_hold:
            self._clock_release = self._hold_clock()

    def _renew_hold(self) -> None:
        """A fresh hold for the command about to run, then the old one let go (the caller holds the lock): a hold
        lapses after its own host time, so one held across a burst of commands must not lapse for the last."""
        if self._clock_release is _no_hold:
            return
        old, self._clock_release = self._clock_release, self._hold_clock()
        old()

    def _let_clock_go(self) -> None:
        """Release the clock (the caller holds the lock)."""
        release, self._clock_release = self._clock_release, _no_hold
        release()

    def _run(self) -> None:
        while True:
            item = self._pending.get()
            if item is None:
                return
            gen, name, value = item
            try:
                with self._lock:
                    self._renew_hold()
                    stale = gen != self._gen and name in ("rate", "enable")
                if stale:
                    log.info("command %s dropped: a quick stop came after it", name)
                    continue
                self._execute(name, value)
            except Exception as exc:  # noqa: BLE001 - report and go on; the monitor sees the drive state
                msg = getattr(exc, "user_message", None) or str(exc)
                self.command_errors.append(f"{name}: {msg}")  # the inspection's tick logs it as a fault event
                log.error("deck command %s failed: %s", name, msg)
            finally:
                self._quick_stop_again_if_overtaken(gen, name)
                with self._lock:
                    self._outstanding -= 1
                    if self._outstanding == 0:
                        self._let_clock_go()

    def _execute(self, name: str, value: float) -> None:
        drive = self.hw.drive
        if name == "call":
            self._calls.get_nowait()()
        elif name == "rearm":
            self.hw.safe_stop.release()
            drive.start_master_heartbeat()
            drive.nmt_start()
            with self._lock:
                self._safe_stopped = False
            if is_fault(drive.state):
                drive.fault_reset()
        elif name == "disable":
            self._direction = 0
            drive.disable()
        elif name == "hold":
            self._direction = 0
            self._await_rest(drive)  # a stop() now would finish a quick stop with the profile deceleration
            if drive.state is Cia402State.OPERATION_ENABLED:
                drive.stop()
        elif name == "enable":
            self._await_rest(drive)
            if drive.state is not Cia402State.OPERATION_ENABLED:
                if drive.state is Cia402State.QUICK_STOP_ACTIVE:
                    drive.disable()
                drive.enable()
        elif name in ("rate", "lower"):
            rate = value if name == "rate" else -value
            for attempt in (1, 2):  # a quick stop of another trip can cut into the enable: lowering tries again
                if name != "lower":
                    break
                self._await_rest(drive)  # reverse only once the quick stop has stopped the jacks
                with self._lock:
                    newer_trip = self._stopping  # a quick stop came during the wait: its reaction decides
                if newer_trip:
                    log.info("lowering left to the reaction of the quick stop that came while the jacks stopped")
                    return
                if drive.state is Cia402State.OPERATION_ENABLED:
                    break
                if drive.state is Cia402State.QUICK_STOP_ACTIVE:
                    drive.disable()
                try:
                    drive.enable()
                except Exception:
                    if attempt == 2:
                        raise
                    log.warning("enable for lowering interrupted: trying again")
            with self._lock:
                superseded = name == "lower" and self._stopping
            if superseded:  # a newer trip's reaction is queued behind this command: it decides
                log.info("lowering left to the reaction of the quick stop that came during its enable")
                return
            a = self._jack_angle if math.isfinite(self._jack_angle) else 0.0
            v = self.kin.jack_velocity_for_rate(a, rate)
            v = max(-drive.max_velocity_m_s, min(drive.max_velocity_m_s, v))
            self._direction = 1 if rate > 0 else -1 if rate < 0 else 0
            drive.set_velocity(v)

    def _quick_stop_again_if_overtaken(self, gen: int, name: str) -> None:
        """A quick stop sent (by another thread) while this command ran may be followed by this command's own
        frames (an ENABLE OPERATION leaves QUICK STOP ACTIVE: CiA 402 transition 16): send it again after them."""
        with self._lock:
            overtaken = gen != self._gen and name != "disable"
        if overtaken:
            log.warning("a quick stop came while the %s command ran: sent again after it", name)
            try:
                self.hw.drive.quick_stop()
            except Exception as exc:  # noqa: BLE001 - the reaction queued behind this command still runs
                self.command_errors.append(f"quick stop after {name}: {exc}")

    def _await_rest(self, drive: Any) -> None:
        """After a quick stop: wait until the drive has taken it and the jacks are at rest (its ramp run to the
        end), QUICK_STOP_REST_S of the drive's clock at most. Still moving then: disable the drive (the brake
        holds) and raise DeviceFault."""
        with self._lock:
            if not self._stopping:
                return
            gen = self._gen
            self._awaiting = True  # the jacks brake in data time: a held clock would never see them at rest
            self._let_clock_go()
        try:
            # on a simulated deck's clock this thread then keeps time on it: it looks at each status at its data
            # time, and holds the clock again before it leaves it (the rest of the command at the same data time)
            with timekeeping(self.hw.clock):
                try:
                    drive.wait_at_rest(QUICK_STOP_REST_S)
                finally:
                    self._end_await()
        except DeviceTimeout as exc:
            drive.disable()
            done = self.safe_stop(f"the jacks did not come to rest after a quick stop: {exc.user_message}")
            what = exc.user_message.removeprefix("drive: ")
            raise DeviceFault(
                "drive",
                f"{what}: drive disabled, its brake holds the deck ({'; '.join(done)})",
                "check the drive's quick stop (0x6085, 0x605A) and brake, then acknowledge and lower the deck",
            ) from exc
        finally:
            self._end_await()  # also where entering the clock failed (idempotent)
        with self._lock:
            if gen == self._gen:  # no newer quick stop meanwhile
                self._stopping = False

    def _end_await(self) -> None:
        """The wait for rest is over: the clock is held again while commands are outstanding."""
        with self._lock:
            self._awaiting = False
            self._hold_while_busy()

    def fault_reset(self, timeout_s: float = 5.0) -> None:
        """CiA 402 fault reset of the drive (the console's reset key), in order with the other commands; waits
        for it (host s). Raises the drive's error when the drive stays in FAULT (its cause is still there)."""
        done = threading.Event()
        outcome: list[BaseException | None] = []

        def call() -> None:
            try:
                self.hw.drive.fault_reset()
                outcome.append(None)
            except Exception as exc:  # noqa: BLE001 - handed back to the caller
                outcome.append(exc)
            finally:
                done.set()

        self._calls.put(call)
        self._enqueue("call")
        if not done.wait(timeout_s):
            raise TimeoutError(f"the drive did not answer the fault reset within {timeout_s:.0f} s")
        if outcome and outcome[0] is not None:
            raise outcome[0]

    @property
    def cell_tare_n(self) -> tuple[float, float, float, float]:
        """What the station subtracts from each cell (high front, high rear, low front, low rear), N."""
        return self._tare  # type: ignore[return-value]

    def set_cell_tare(self, tare_n: tuple[float, float, float, float]) -> None:
        """After the indicator was zeroed on the empty deck its readings exclude the pads: subtract ``tare_n``
        (N per cell, normally zeros) from now on instead of the configured pad tare."""
        self._tare = tuple(float(x) for x in tare_n)  # type: ignore[assignment]

    def drive_emcy(self) -> str | None:
        """The drive's last EMCY error as text, None when it sent none."""
        fn = getattr(self.hw.drive, "last_emcy", None)
        return fn() if callable(fn) else None

    # --- readings -------------------------------------------------------------------------
    def _note_rest(self, loads: PadLoads, motion: bool) -> None:
        """Keep the host-time intervals in which a vehicle stood on the pads (no motion, a load on them), and the
        loaded samples."""
        total = loads.high_front_n + loads.high_rear_n + loads.low_front_n + loads.low_rear_n
        if total < REST_MIN_LOAD_N:
            return
        now = self.clock()
        if self._pad_geometry is not None:
            self._pad_samples.append(PadSample(now, loads.high_front_n + loads.low_front_n, total))
        if motion:
            return
        rest = self._rest_host
        if rest and now - rest[-1][1] <= REST_JOIN_S:
            rest[-1][1] = now
            rest[-1][2] += total
            rest[-1][3] += 1
        else:
            rest.append([now, now, total, 1])
            del rest[:-100]

    def _stops_device_s(self) -> tuple[tuple[float, float], ...]:
        """The rest intervals on the strip's device time, s (none known before the first strip event)."""
        off = self._strip_offset_s
        if off is None:
            return ()
        return tuple((r[0] + off, r[1] + off) for r in list(self._rest_host))

    def _positions_from_pads(self, groups: list[Any]) -> list[Any]:
        """The drive group's axles with their distance behind the front axle from the pads (the front group alone
        on them as each crosses the strip), where the pads can tell; the strip's own values elsewhere."""
        geo, off = self._pad_geometry, self._strip_offset_s
        if geo is None or off is None or len(groups) < 2 or groups[1].name != "tractor_rear":
            return groups
        samples, rests, placed = list(self._pad_samples), list(self._rest_host), self._pad_placed
        # the front group's own spread: the pads see its centre, its first axle is half its length ahead
        first = groups[0].axles
        spread = (first[-1].behind_front_m or 0.0) / 2 if len(first) > 1 else 0.0
        axles: list[Any] = []
        measured: list[tuple[float, float]] = []  # the drive axles placed so far, behind the front group's centre
        for a in groups[1].axles:
            t_host = a.t_on_s + a.duration_s / 2 - off
            # the front group's load alone: the weighing nearest the crossing (it may stop before or after it);
            # a weighing of anything else does not match the pads' total at the crossing, and places nothing
            near = min(rests, key=lambda r: min(abs(r[0] - t_host), abs(r[1] - t_host)), default=None)
            got = None
            if near is not None:
                got = front_position_at(samples, t_host, geo, near[2] / near[3], a.speed_mps, measured)
            # once placed, an axle keeps its place: the samples around its crossing leave the ring on a long stop
            if got is not None:
                placed[a.t_on_s] = got
            got = placed.get(a.t_on_s)
            if got is None:
                axles.append(a)
                continue
            measured.append(got)
            axles.append(
                dataclasses.replace(
                    a, behind_front_m=got[0] + spread, behind_front_precision_m=got[1], position_note=""
                )
            )
        return [groups[0], dataclasses.replace(groups[1], axles=tuple(axles)), *groups[2:]]

    def decoded_groups(self) -> tuple[tuple[str, tuple[AxleGeometry, ...]], ...]:
        """Axle groups decoded from the strip's contacts (cached until a new contact arrives). Each axle carries
        its distance behind the first axle (the tractor wheelbase's source) unless the vehicle stood still or
        changed speed between their crossings (logged)."""
        n = (len(self.hw.strip.contacts), len(self._rest_host))  # a new stop may place axles the strip could not
        if n != self._axles_from:
            try:
                groups = list(self.hw.strip.decode(stops_s=self._stops_device_s()))
            except Exception as exc:  # noqa: BLE001 - a decode error keeps the last good groups
                log.warning("strip decode: %s", getattr(exc, "user_message", exc))
            else:
                try:
                    groups = self._positions_from_pads(groups)
                except Exception:  # noqa: BLE001 - a bug here must not cost the strip's own groups
                    log.exception("axle positions from the pads failed: the strip's own values are used")
                notes = {a.position_note for g in groups for a in g.axles if getattr(a, "position_note", "")}
                for note in sorted(notes):
                    log.info("strip: %s", note)
                self._groups = tuple(
                    (g.name, tuple(AxleGeometry(**a.as_geometry_dict()) for a in g.axles)) for g in groups
                )
            self._axles_from = n
        return self._groups

    def reset_strip(self) -> None:
        self.hw.strip.reset_contacts()
        self._rest_host = []
        self._pad_samples.clear()
        self._pad_placed.clear()
        self._groups = ()
        self._axles_from = (-1, -1)

    def health(self) -> Mapping[str, DeviceHealth]:
        out: dict[str, DeviceHealth] = {}
        for name in ("drive", "inclinometer", "strip"):
            h = getattr(self.hw, name).health()
            out[name] = DeviceHealth(
                name, bool(h.healthy), h.heartbeat_age_s, sum(h.errors.values()), h.last_error or ""
            )
        lc = self.hw.loadcells.health()
        msg = "; ".join(str(getattr(e, "user_message", e)) for e in lc.errors)
        if not msg:  # what the error count is made of (the console explains its e<N>)
            msg = ", ".join(
                f"{k.replace('_', ' ')} {v}" for k, v in (lc.counters or {}).items() if v and k not in _NOT_ERRORS
            )
        out["loadcells"] = DeviceHealth(
            "loadcells", bool(lc.ok), lc.last_frame_age_s, _loadcell_error_count(lc.counters), msg
        )
        return out

    def close(self) -> None:
        self._pending.put(None)
        self._worker.join(2.0)


_NOT_ERRORS = frozenset({"frames_ok", "replies"})


def _loadcell_error_count(counters: Mapping[str, int] | None) -> int:
    """Errors among the indicator's running counters (good frames and command replies are not errors)."""
    return sum(v for k, v in (counters or {}).items() if k not in _NOT_ERRORS)


class SimVehicleMover:
    """VehicleMover over the simulation's vehicle (sim.vehicle_motion.VehicleMotion, duck-typed).

    Given the pads (``scale_m`` = start, end along the deck, m) and the strip (``strip_x_m``, its centre, m), the
    driver stops where a careful driver would: the group alone and whole on the pads, no other axle touching
    them, no tyre on the strip, no group with some axles across the strip and others not, and as much run-up
    as it takes to reach ``speed_mps`` before the next axle crosses the strip. The strip decoder spaces axles by
    time and speed, so a stop or a start between two axles of one group would split the group (see
    drivers.strip_decoder.decode_groups). Without them (or when no such place exists) the group is centred.
    """

    def __init__(
        self,
        vehicle: Any,
        scale_centre_m: float,
        speed_mps: float = 1.0,
        *,
        scale_m: tuple[float, float] | None = None,
        strip_x_m: float | None = None,
        strip_width_m: float = 0.02,
    ):
        self.vehicle = vehicle
        self._scale = _Centre(scale_centre_m)
        self.speed_mps = speed_mps
        self.scale_m = scale_m
        self.strip_x_m = strip_x_m
        self.strip_width_m = strip_width_m

    def groups(self) -> tuple[str, ...]:
        return tuple(self.vehicle.layout.groups)

    def stop_position_m(self, name: str) -> float:
        """Front-axle position (m) at which to stop with group ``name`` on the pads."""
        centred = float(self.vehicle.front_position_for_group(name, self._scale))
        if self.scale_m is None or self.strip_x_m is None:
            return centred
        layout = self.vehicle.layout
        behind = [a.behind_front_m for a in layout.axles]
        mine = set(layout.group_axles(name))
        groups = [layout.group_axles(g) for g in layout.groups]
        start, end = self.scale_m
        half = layout.contact_patch_length_m / 2
        clear = half + self.strip_width_m / 2 + _STOP_MARGIN_M  # a patch this far from the strip centre is off it

        def fits(x: float) -> bool:
            for k, b in enumerate(behind):
                ax = x - b
                if k in mine:
                    if not start + half + _STOP_MARGIN_M <= ax <= end - half - _STOP_MARGIN_M:
                        return False
                elif start - half - _STOP_MARGIN_M < ax < end + half + _STOP_MARGIN_M:
                    return False
                if abs(ax - self.strip_x_m) < clear:
                    return False
            return all(len({x - behind[k] > self.strip_x_m for k in g}) == 1 for g in groups)

        # the decoder spaces axles by time and speed: the axles still to cross should find the vehicle at its
        # steady speed, so the stop leaves them the run-up to reach it (or as much of it as there is room for)
        accel = float(getattr(self.vehicle, "max_accel_mps2", 0.0)) or math.inf
        runup = self.speed_mps**2 / (2 * accel) + _STOP_MARGIN_M

        def room(x: float) -> float:
            ahead = [self.strip_x_m - (x - b + half) for b in behind if x - b < self.strip_x_m]
            return min(min(ahead, default=runup), runup)

        span = end - start + max(behind) + 2.0
        steps = int(span / _STOP_STEP_M)
        best: tuple[float, float] | None = None
        for d in sorted((i * _STOP_STEP_M for i in range(-steps, steps + 1)), key=abs):
            x = centred + d
            if fits(x) and (best is None or room(x) > best[1] + 1e-9):
                best = (x, room(x))
        return centred if best is None else best[0]

    def drive_to_group(self, index: int) -> None:
        self.vehicle.drive_to(self.stop_position_m(self.groups()[index]), self.speed_mps)

    def arrived(self) -> bool:
        """The last drive_to_group() is done and the vehicle stands still."""
        return bool(self.vehicle.arrived and self.vehicle.standstill)

    def drive_off(self) -> None:
        self.vehicle.drive(self.speed_mps)


_STOP_MARGIN_M = 0.05  # clearance the careful driver keeps from the pad edges and the strip, m
_STOP_STEP_M = 0.01


class _Centre:
    def __init__(self, centre_m: float):
        self.centre_m = centre_m
