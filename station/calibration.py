"""Calibration of the deck's sensors, for the supervisor (the console's Calibration screen).

- load-cell zero on the empty, level, still deck (the indicator's ZERO: its readings then exclude the pads);
- span of one cell with a certified reference weight on its pad (the indicator's SPAN), after a zero;
- inclinometer zero on a level deck (jacks at the lower limit switch), checked against the jack angle before
  (a mounting error is refused, not zeroed away) and after.

Each is recorded in the station log (``LogRepository.add_calibration``: kind, channel, value SI, who, when) with a
station event saying what was checked. ``status()`` gives the last calibration date (the older of the latest
load-cell zero and inclinometer zero) and whether it is overdue after ``[calibration] interval_days``; with
``overdue = "refuse"`` an overdue station refuses to start an inspection (``start_refusal``, an Inspection start
check). Loads are N at this interface (the console shows kg), angles rad.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta
from typing import Any

from model.units import DEG, G0

from .errors import InputError

log = logging.getLogger(__name__)

PADS = ("high_front", "high_rear", "low_front", "low_rear")
REQUIRED_KINDS = ("zero", "inclinometer-zero")  # a station is calibrated when both are within the interval
EMPTY_DECK_FRAC = 0.02  # of full scale per cell: more than this on a cell and the deck is not empty
SPAN_MIN_FRAC = 0.01  # of full scale: the reference weight must read at least this
LEVEL_JACK_RAD = 0.05 * DEG  # the jacks say level within this
MOUNT_CHECK_RAD = 0.5 * DEG  # inclinometer and jack angle may differ this much before a zero (else: mounting)
AFTER_CHECK_RAD = 0.05 * DEG  # after the zero they must agree within this
WAIT_S = 10.0  # host s for the devices to answer and fresh samples to arrive


class CalibrationError(InputError):
    """A calibration refused or failed: the message says why and what to do."""


@dataclass(frozen=True)
class CalibrationStatus:
    """The station's calibration state. Times UTC."""

    latest: dict[str, datetime | None]  # kind -> latest record
    last_calibrated: datetime | None  # the older of the required kinds' latest (None: never calibrated)
    interval_days: float
    policy: str  # "warn" | "refuse"
    now: datetime

    @property
    def overdue(self) -> bool:
        lc = self.last_calibrated
        return lc is None or self.now - lc > timedelta(days=self.interval_days)

    def text(self) -> str:
        """One line for the operator and the ticket."""
        lc = self.last_calibrated
        when = "never" if lc is None else lc.strftime("%Y-%m-%d")
        if not self.overdue:
            return f"last calibration {when}"
        missing = [k for k in REQUIRED_KINDS if self.latest.get(k) is None]
        what = f" ({', '.join(missing)} never done)" if missing else ""
        return f"CALIBRATION OVERDUE: last {when}{what}, interval {self.interval_days:g} days"


def _parse(ts: str) -> datetime:
    t = datetime.fromisoformat(ts)
    return t if t.tzinfo is not None else t.replace(tzinfo=UTC)


def calibration_status(
    repo: Any, station_id: str, interval_days: float, policy: str, now: datetime | None = None
) -> CalibrationStatus:
    """The status from the log's calibration records (``repo.calibrations(station_id)``)."""
    latest: dict[str, datetime | None] = {k: None for k in ("zero", "span", "inclinometer-zero")}
    for c in repo.calibrations(station_id) if repo is not None else []:
        t = _parse(str(c["recorded_at"]))
        k = str(c["kind"])
        prev = latest.get(k)
        if prev is None or t > prev:
            latest[k] = t
    req = [latest.get(k) for k in REQUIRED_KINDS]
    last = None if any(t is None for t in req) else min(t for t in req if t is not None)
    return CalibrationStatus(latest, last, interval_days, policy, now or datetime.now(UTC))


class CalibrationService:
    """The calibrations of one deck. ``hw``: station.hardware.DeckHardware; ``port``: its HardwareDeckPort;
    ``inspection``: the station's Inspection (its state and latest samples); ``repo``: the station log."""

    def __init__(
        self,
        hw: Any,
        port: Any,
        inspection: Any,
        repo: Any,
        station_id: str,
        *,
        interval_days: float = 30.0,
        policy: str = "warn",
        full_scale_n: float = 100_000.0,
        level_tol_rad: float = 0.15 * DEG,
        wait_s: float = WAIT_S,
        clock: Callable[[], float] = time.monotonic,
    ):
        self.hw = hw
        self.port = port
        self.inspection = inspection
        self.repo = repo
        self.station_id = station_id
        self.interval_days = interval_days
        self.policy = policy
        self.full_scale_n = full_scale_n
        self.level_tol_rad = level_tol_rad
        self.wait_s = wait_s
        self.clock = clock

    # --- status ---------------------------------------------------------------------------------------
    def status(self, now: datetime | None = None) -> CalibrationStatus:
        return calibration_status(self.repo, self.station_id, self.interval_days, self.policy, now)

    def start_refusal(self) -> str | None:
        """For Inspection's start checks: the reason an overdue station may not inspect (policy "refuse")."""
        st = self.status()
        if st.overdue and self.policy == "refuse":
            return f"{st.text()}: a supervisor calibrates first (Calibration screen)"
        return None

    # --- preconditions --------------------------------------------------------------------------------
    def _idle_level_still(self, what: str) -> Any:
        view = self.inspection.snapshot()
        if view.state not in ("idle", "done", "aborted"):
            raise CalibrationError(f"{what}: an inspection is under way ({view.state})", "finish or abort it first")
        if view.fault:
            raise CalibrationError(f"{what}: a safety fault is latched", "acknowledge it on the Deck screen first")
        if view.drive_state == "enabled":
            raise CalibrationError(f"{what}: the jack drive is enabled", "wait until the deck stands still")
        if not (view.lower_limit or (math.isfinite(view.angle_rad) and abs(view.angle_rad) <= self.level_tol_rad)):
            raise CalibrationError(f"{what}: the deck is not level", "lower it to the lower limit switch first")
        return view

    def _cells(self) -> tuple[float, float, float, float]:
        ld = self.inspection.snapshot().loads
        return (ld.high_front_n, ld.high_rear_n, ld.low_front_n, ld.low_rear_n)

    def _wait_fresh(self, stream_t: Callable[[], float]) -> None:
        """Wait (host time, polling) until the station has a sample newer than now."""
        t0 = stream_t()
        end = self.clock() + self.wait_s
        while stream_t() <= t0:
            if self.clock() > end:
                raise CalibrationError("no fresh samples after the calibration", "check the device's cable")
            time.sleep(0.02)

    def _latest_t(self) -> float:
        return float(self.inspection.daq.latest().t_s)

    def _record(self, kind: str, channel: str, value: float, who: str, note: str) -> None:
        if self.repo is None:
            return
        self.repo.add_calibration(self.station_id, kind, channel, value, who)
        try:
            self.repo.add_event(None, "calibration", f"{kind} {channel} by {who}: {note}", station_id=self.station_id)
        except Exception:  # noqa: BLE001 - the calibration record itself is written
            log.exception("calibration event not logged")

    @staticmethod
    def _who(who: str) -> str:
        if not who or not who.strip():
            raise CalibrationError("calibration: the supervisor's name is missing", "enter it before unlocking")
        return who.strip()

    # --- the calibrations ----------------------------------------------------------------------------
    def zero_loadcells(self, who: str) -> dict[str, float]:
        """Zero the four cells on the empty deck; returns the load each read before (N, pads included)."""
        who = self._who(who)
        self._idle_level_still("load-cell zero")
        tare = tuple(self.port.cell_tare_n)
        before = tuple(c + t for c, t in zip(self._cells(), tare, strict=True))  # what the indicator reported
        limit = EMPTY_DECK_FRAC * self.full_scale_n
        net = self._cells()
        heavy = [f"{p} {n / G0:.0f} kg" for p, n in zip(PADS, net, strict=True) if abs(n) > limit]
        if heavy:
            raise CalibrationError(
                f"load-cell zero: the deck is not empty ({', '.join(heavy)} above the pads' own weight)",
                "clear the deck (no vehicle, no tools), then zero",
            )
        self.hw.loadcells.zero(timeout_s=self.wait_s)
        self.port.set_cell_tare((0.0, 0.0, 0.0, 0.0))  # the indicator now excludes the pads
        self._wait_fresh(self._latest_t)
        self._wait_fresh(self._latest_t)
        after = self._cells()
        if any(abs(n) > limit for n in after):
            raise CalibrationError(
                "load-cell zero: the cells do not read zero after the zero "
                f"({', '.join(f'{n / G0:.0f} kg' for n in after)})",
                "check that nothing moved on the deck and zero again",
            )
        for pad, n in zip(PADS, before, strict=True):
            self._record(
                "zero", pad, n, who, f"removed {n / G0:.0f} kg (pad weight); now {after[PADS.index(pad)] / G0:+.1f} kg"
            )
        return dict(zip(PADS, before, strict=True))

    def span_loadcell(self, pad: str, known_n: float, who: str) -> float:
        """Span one cell with the reference weight ``known_n`` (N) on its pad; returns the correction factor."""
        who = self._who(who)
        if pad not in PADS:
            raise CalibrationError(f"span: unknown pad {pad!r}", f"use one of {', '.join(PADS)}")
        if not (math.isfinite(known_n) and 0 < known_n <= self.full_scale_n):
            raise CalibrationError(
                f"span: reference weight {known_n / G0:.0f} kg is not within 0..{self.full_scale_n / G0:.0f} kg",
                "enter the certified weight in kg",
            )
        self._idle_level_still("span")
        if any(abs(t) > 0 for t in self.port.cell_tare_n):
            raise CalibrationError(
                "span: the load cells are not zeroed in this session (the indicator still counts the pads)",
                "clear the deck and zero the load cells first (ctrl+o), then put the weight on the pad",
            )
        reading = self._cells()[PADS.index(pad)]
        if reading < SPAN_MIN_FRAC * self.full_scale_n:
            raise CalibrationError(
                f"span: {pad} reads {reading / G0:.0f} kg: the reference weight is not on that pad",
                f"put the {known_n / G0:.0f} kg weight over the {pad.replace('_', ' ')} cell",
            )
        self.hw.loadcells.span(pad, known_n, timeout_s=self.wait_s)
        factor = known_n / reading
        self._wait_fresh(self._latest_t)
        self._wait_fresh(self._latest_t)
        after = self._cells()[PADS.index(pad)]
        self._record(
            "span",
            pad,
            factor,
            who,
            f"reference {known_n / G0:.1f} kg read {reading / G0:.1f} kg, now {after / G0:.1f} kg",
        )
        return factor

    def zero_inclinometer(self, who: str) -> float:
        """Zero the inclinometer on the level deck; returns its new offset (rad)."""
        who = self._who(who)
        view = self._idle_level_still("inclinometer zero")
        jack = view.jack_angle_rad
        if not view.lower_limit or not (math.isfinite(jack) and abs(jack) <= LEVEL_JACK_RAD):
            raise CalibrationError(
                "inclinometer zero: the jacks do not say level "
                f"(lower limit {'on' if view.lower_limit else 'off'}, jack angle {jack / DEG:.3f} deg)",
                "lower the deck onto the lower limit switch first",
            )
        a = view.angle_rad
        if not math.isfinite(a) or abs(a - jack) > MOUNT_CHECK_RAD:
            raise CalibrationError(
                f"inclinometer zero: it reads {a / DEG:.3f} deg with the jacks at {jack / DEG:.3f} deg",
                "more than 0.5 deg apart: check the inclinometer's mounting, do not zero it away",
            )
        offset = float(self.hw.inclinometer.zero())
        self._wait_fresh(self._latest_t)
        self._wait_fresh(self._latest_t)
        after = self.inspection.snapshot()
        diff = after.angle_rad - after.jack_angle_rad
        if not math.isfinite(diff) or abs(diff) > AFTER_CHECK_RAD:
            raise CalibrationError(
                f"inclinometer zero: after the zero it reads {after.angle_rad / DEG:.3f} deg, the jacks "
                f"{after.jack_angle_rad / DEG:.3f} deg",
                "check the mounting and zero again",
            )
        self._record(
            "inclinometer-zero",
            "inclinometer",
            offset,
            who,
            f"was {a / DEG:+.3f} deg, jack {jack / DEG:+.3f} deg; now {after.angle_rad / DEG:+.3f} deg (agrees)",
        )
        return offset
