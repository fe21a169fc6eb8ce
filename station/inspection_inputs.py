"""The operator's inputs to an inspection, checked before they reach the sequencer: the vehicle's identification
(``StartRequest``, carried by Event.START as its payload, as a skipped group's reason is by Event.SKIP_GROUP), and
the entries' checks: their ranges (``entries_out_of_range``) and the pre-check against the weighed groups
(``entries_problem``, ``EntriesRejected``) that sends an entry the analysis cannot use back to the operator."""

from __future__ import annotations

import logging
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from model.entry_ranges import ENTRY_RANGES
from model.inputs import control_characters
from model.recording import OperatorEntries

from .errors import InputError
from .inspection_types import VEHICLE_KEYS

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class StartRequest:
    """Who inspects which vehicle: the id (plate, permit or any id), the class (it sets the threshold), the
    operator, and the details beside the id (VEHICLE_KEYS: tractor plate, trailer plate, unit numbers). Stripped
    and free of control characters (``checked``)."""

    vehicle_id: str
    vehicle_class: str
    operator: str
    vehicle: Mapping[str, str] = field(default_factory=dict)

    @classmethod
    def checked(
        cls, vehicle_id: str, vehicle_class: str, operator: str, vehicle: Mapping[str, str] | None = None
    ) -> StartRequest:
        """The request from what the operator typed; InputError (what to type instead) for an empty field or a
        control character. Details not in VEHICLE_KEYS, and empty ones, are left out."""
        details = {k: str(v).strip() for k, v in (vehicle or {}).items() if k in VEHICLE_KEYS and str(v).strip()}
        for k, v in details.items():
            if control_characters(v):
                raise InputError(f"{k.replace('_', ' ')} holds control characters", "type letters and digits only")
        for name, v in (("vehicle id", vehicle_id), ("vehicle class", vehicle_class), ("operator", operator)):
            if not isinstance(v, str) or not v.strip():
                raise InputError(f"{name} is empty", f"enter the {name} before starting")
            bad = control_characters(v)
            if bad:  # an escape sequence or a printer command would reach the ticket and the log
                raise InputError(
                    f"{name} holds control character(s) {', '.join(sorted(set(bad)))}", "type letters and digits only"
                )
        return cls(vehicle_id.strip(), vehicle_class.strip(), operator.strip(), details)


def entries_out_of_range(entries: OperatorEntries) -> str | None:
    """The first entry outside its range (model.entry_ranges: the console's and the scenarios'), in plain words,
    or None when every entry given is in range."""
    for name, rng in ENTRY_RANGES.items():
        value = getattr(entries, name)
        for k, v in value.items() if isinstance(value, Mapping) else [("", value)]:
            if v is not None and v not in rng:
                return f"{rng.what}{f' of {k}' if k else ''} must be {rng.text}, got {v!r}"
    return None


# An analysis that ends NOT ASSESSED with one of these reasons stopped at the operator's entries: they go back to
# the operator (model.analysis words its estimation failures so).
ENTRY_PROBLEM_PREFIXES = ("the vehicle description is incomplete",)

# The entry field (console field id) an estimation parameter comes from (model.estimate.EstimationError.parameter).
ENTRY_FIELDS = {
    "tyres": "tyre_front",
    "spring1": "front_capacity",
    "spring2": "rating_tractor_rear",
    "spring3": "rating_trailer",
    "S2": "spacing_tractor_rear",
    "S3": "spacing_trailer",
    "suspensions": "susp_tractor_rear",
    "WS2": "tractor_size",
}


class EntriesRejected(InputError):  # noqa: N818 - an InputError, named for what happened
    """An operator entry the analysis cannot use; ``field``: the entry it concerns (console field id) or None.
    The inspection stays at (or returns to) the entries with every measurement kept."""

    def __init__(self, message: str, field_id: str | None):
        super().__init__(message, "correct the entry and submit again: the measurements are kept")
        self.field = field_id


def entries_problem(groups: Any, entries: OperatorEntries) -> EntriesRejected | None:
    """The first problem model.estimate finds in ``entries`` for the weighed ``groups`` (None: none). The trailer
    CG height is not known yet: a nominal one stands in, and only what comes from the entries is reported."""
    from model.estimate import EstimationError, estimate_vehicle

    try:
        estimate_vehicle(groups, entries, ZS3_m=NOMINAL_ZS3_M)
    except EstimationError as exc:
        if exc.parameter in (None, "ZS3") or exc.user_message.startswith("the estimated vehicle is inconsistent"):
            return None  # about the vehicle as a whole (or the stand-in height): the analysis judges it
        if exc.parameter.startswith(("WAXL", "WU")) or "group was weighed" in exc.user_message:
            return None  # the measurement, not the entries
        fid = ENTRY_FIELDS.get(exc.parameter)
        if exc.parameter == "tyres":
            for g in ("front", "tractor_rear", "trailer"):
                if exc.user_message.startswith(g.replace("_", " ")):
                    fid = f"tyre_{g}"
        if fid and fid.startswith("rating_") and "rating" not in exc.user_message:
            fid = "susp_" + fid[len("rating_") :]
        return EntriesRejected(exc.user_message, fid)
    except Exception:  # noqa: BLE001 - the pre-check never blocks: the analysis gives the final word
        log.exception("entries pre-check failed")
    return None


NOMINAL_ZS3_M = 1.8  # a loaded semitrailer's sprung-mass CG height, m: only for the entries pre-check
