"""Axle positions from the pads while the strip sees an axle cross: the tractor wheelbase across a stop.

The strip lies before the pads. When a drive axle's centre crosses the strip, the front axle stands (or rolls) on the
pads alone, and the pads' longitudinal split says where: a load whose centre is ``x`` past the entry-end cell line
puts ``x / cell_spacing`` of itself on the far-end cells (a simply supported beam). The front axle is then
``strip_to_cells_m + x`` ahead of the crossing axle: that is the axle's distance behind the front axle, whatever the
vehicle did in between (a stop to weigh the front axle included). Its 95% half-width: the cell lines' and the
strip's surveyed positions, and the time between the load sample and the crossing at the vehicle's speed.

Pure: samples in, positions out. Times in s on one clock (the port's), loads in N, lengths in m.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Sequence
from dataclasses import dataclass

SURVEY_PREC_M = 0.02  # the strip's and the cell lines' positions along the deck, as surveyed (95%)
MAX_SAMPLE_GAP_S = 0.05  # a load sample this close to the crossing on either side, or no position
ALONE_TOL_REL = 0.05  # the pads' total within this of the front group's weighed load: it is alone on them
WEIGHED_PREC_REL = 0.01  # the front group's load as weighed at rest (95%)
WHOLE_ON_PAD_M = 0.2  # an axle this far past the pads' entry-end line stands on them whole (half a contact patch)


@dataclass(frozen=True)
class PadGeometry:
    """Where the pads' cells are from the strip: ``strip_to_cells_m`` from the strip's centre line to the entry-end
    cell line, ``cell_spacing_m`` between the entry-end and far-end cell lines, m."""

    strip_to_cells_m: float
    cell_spacing_m: float


@dataclass(frozen=True)
class PadSample:
    """One load sample: time (s), far-end cells' load and the total of the four cells (N, tare removed)."""

    t_s: float
    far_n: float
    total_n: float


def front_position_at(
    samples: Sequence[PadSample],
    t_s: float,
    geometry: PadGeometry,
    alone_total_n: float,
    speed_mps: float,
    behind: Sequence[tuple[float, float]] = (),
) -> tuple[float, float] | None:
    """Distance (m) from the strip's centre line to the front group's load centre at time ``t_s`` and its 95%
    half-width (m), or None when no sample is within MAX_SAMPLE_GAP_S on both sides or the pads carry neither the
    front group alone (``alone_total_n``, N, as weighed) nor it and one axle of ``behind`` (distances behind the
    front group and their half-widths, m, of the axles that crossed before) standing whole on the pads: that axle's
    load is the excess over the front group's, its moment is taken out. ``samples`` sorted by time."""
    times = [s.t_s for s in samples]
    k = bisect.bisect_left(times, t_s)
    if k == 0 or k >= len(samples) or not alone_total_n > 0:
        return None
    a, b = samples[k - 1], samples[k]
    if t_s - a.t_s > MAX_SAMPLE_GAP_S or b.t_s - t_s > MAX_SAMPLE_GAP_S or b.t_s <= a.t_s:
        return None
    w = (t_s - a.t_s) / (b.t_s - a.t_s)
    far = a.far_n + w * (b.far_n - a.far_n)
    total = a.total_n + w * (b.total_n - a.total_n)
    x_c = geometry.strip_to_cells_m + far / total * geometry.cell_spacing_m  # the load centre, past the strip
    # the crossing is known to within the sample interval: the vehicle moves speed x dt in it
    prec = math.hypot(math.sqrt(2) * SURVEY_PREC_M, abs(speed_mps) * (b.t_s - a.t_s))
    excess = total - alone_total_n
    if abs(excess) <= ALONE_TOL_REL * alone_total_n:
        return x_c, prec
    if excess < ALONE_TOL_REL * alone_total_n:
        return None
    # total x_c = W_front x_f + W_excess (x_f - d): the front group's position if axle d is the excess
    fits = [
        (x_c + excess * d / total, d, p)
        for d, p in behind
        if x_c + excess * d / total - d > geometry.strip_to_cells_m + WHOLE_ON_PAD_M
    ]
    if len(fits) != 1:
        return None
    x_f, d, p = fits[0]
    return x_f, math.hypot(prec, excess / total * p, WEIGHED_PREC_REL * alone_total_n / total * d)
