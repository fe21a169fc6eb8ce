"""Standstill of the vehicle on the scale, judged on the last window of load rows (station.daq.Daq.load_window:
t_s, then the four pad loads in N). A pure function beside the inspection that acts on it: the strict test
takes standstill, the looser one (times ``loose_factor``) loses it (station.safety.MotionDebounce debounces)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .safety import SafetyConfig, is_standstill

MIN_WINDOW_SAMPLES = 20  # load rows a standstill test needs in its window
FULL_WINDOW_FRACTION = 0.9  # a window counts as full once its rows span this share of the standstill window


@dataclass(frozen=True)
class Stillness:
    """One window's verdict. ``totals_n``: the scale total of each row (N); ``span_s``: the rows' time span (s);
    ``here``: the window's mean total (N) and front share where the window is full, else None."""

    still: bool  # the strict test passes over a full window and the indicator reports no motion
    moving: bool  # the looser test fails, or the indicator reports motion
    span_s: float
    here: tuple[float, float] | None
    totals_n: np.ndarray


def window_stillness(rows: np.ndarray, load_motion: bool, sc: SafetyConfig, loose_factor: float) -> Stillness:
    """Judge the load ``rows`` of the standstill window: the scale total, the front-cell share (the load's place
    along the pads) and the high-side share (a load shifting sideways keeps the other two) must all hold still."""
    totals = rows[:, 1:5].sum(axis=1) if len(rows) else np.zeros(0)
    fronts = (rows[:, 1] + rows[:, 3]) / np.where(totals > 0, totals, np.nan) if len(rows) else np.zeros(0)
    span = float(rows[-1, 0] - rows[0, 0]) if len(rows) > 1 else 0.0
    full = span >= FULL_WINDOW_FRACTION * sc.standstill_window_s
    k = loose_factor
    # the high-side share too: a load that shifts sideways keeps the total and the front share
    highs = (rows[:, 1] + rows[:, 2]) / np.where(totals > 0, totals, np.nan) if len(rows) else np.zeros(0)
    n = MIN_WINDOW_SAMPLES
    still = is_standstill(totals, sc.standstill_max_std_n, n, fronts, sc.standstill_max_share_std)
    still = full and not load_motion and still
    still = still and is_standstill(totals, sc.standstill_max_std_n, n, highs, sc.standstill_max_share_std)
    # hysteresis: standstill is taken on the strict test, and lost on the looser one (motion_std_factor) only
    # once it has failed for standstill_release_s of data time
    moving = (
        load_motion
        or not is_standstill(totals, sc.standstill_max_std_n * k, n, fronts, sc.standstill_max_share_std * k)
        or not is_standstill(totals, sc.standstill_max_std_n * k, n, highs, sc.standstill_max_share_std * k)
    )
    here = (float(np.mean(totals)), float(np.mean(fronts))) if full else None
    return Stillness(still, moving, span, here, totals)
