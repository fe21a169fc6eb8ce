"""The plausible ranges of the operator's entries, one table for every place that reads them.

The console's vehicle screen, the training scenarios, the station's entry check, the recordings' reader and
the estimation all check an entry against the same ``EntryRange`` here: a value refused in one is refused in
all. Bounds are inclusive, SI (m) or kg as the operator enters them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .inputs import ErrorFactory, UserInputError, number


@dataclass(frozen=True)
class EntryRange:
    """``lo``..``hi`` (inclusive) in ``unit``; ``what``: the entry in the operator's words."""

    lo: float
    hi: float
    unit: str
    what: str

    def __contains__(self, x: object) -> bool:
        return (
            isinstance(x, (int, float))
            and not isinstance(x, bool)
            and math.isfinite(x)
            and self.lo <= x <= self.hi
        )

    @property
    def text(self) -> str:
        """The range as the console shows it: "0.3..2 m"."""
        return f"{self.lo:g}..{self.hi:g} {self.unit}"

    def check(self, x: object, where: str, error: ErrorFactory = UserInputError) -> float:
        """``x`` as a float inside the range; raises ``error`` naming ``where`` and the range otherwise."""
        return number(x, where, error, lo=self.lo, hi=self.hi, unit=self.unit)


SPRING_SPACING_M = EntryRange(0.3, 2.0, "m", "spring spacing, taped centre to centre")
AXLE_RATING_KG = EntryRange(1000.0, 20000.0, "kg", "axle rating from the axle plate, per axle")
FRONT_AXLE_CAPACITY_KG = EntryRange(1000.0, 15000.0, "kg", "front suspension rating")
# the fifth wheel sits from a little behind to well ahead of the tandem centre; tractor wheelbases of 2.5-7 m
FIFTH_WHEEL_AHEAD_M = EntryRange(-0.5, 1.5, "m", "kingpin ahead of the tractor rear group's centre")
TRACTOR_WHEELBASE_M = EntryRange(2.5, 7.5, "m", "tractor wheelbase")
# an unknown leaf suspension, measured on the vehicle (model.suspensions.leaf_spring_rate)
LEAF_LENGTH_M = EntryRange(0.3, 2.5, "m", "leaf spring span between eye centres")
LEAF_WIDTH_M = EntryRange(0.03, 0.15, "m", "leaf width")
LEAF_THICKNESS_M = EntryRange(0.004, 0.05, "m", "leaf thickness")
LEAF_COUNT = EntryRange(1, 30, "leaves", "number of leaves")
LEAF_RANGES: dict[str, EntryRange] = {
    "length_m": LEAF_LENGTH_M,
    "width_m": LEAF_WIDTH_M,
    "thickness_m": LEAF_THICKNESS_M,
    "leaves": LEAF_COUNT,
    "full_length_leaves": EntryRange(0, 30, "leaves", "number of full-length leaves"),
}
# OperatorEntries field -> the range of each of its values
ENTRY_RANGES: dict[str, EntryRange] = {
    "spring_spacing_m": SPRING_SPACING_M,
    "axle_rating_kg": AXLE_RATING_KG,
    "front_axle_capacity_kg": FRONT_AXLE_CAPACITY_KG,
    "fifth_wheel_ahead_m": FIFTH_WHEEL_AHEAD_M,
    "tractor_wheelbase_m": TRACTOR_WHEELBASE_M,
}
