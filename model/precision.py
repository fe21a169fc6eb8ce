"""Parameter precisions (relative, +-) with their report source: Table 2 and section 3 by default.

The values are the report's "best estimated precision" half-widths. config/precision.toml holds the
defaults a station may edit; `load_precisions()` reads it (a missing key keeps the built-in value).
Keys are Vehicle field names, spring1..spring3, and rule variants such as ``spring2_typical``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from .inputs import UserInputError, read_toml

PRECISION_PATH = Path(__file__).resolve().parents[1] / "config" / "precision.toml"


class PrecisionError(UserInputError):
    """A precision file that cannot be used; the message names the key."""


@dataclass(frozen=True)
class Precision:
    rel: float  # relative half-width, e.g. 0.05 for +-5%
    source: str


_T2 = "Table 2"
DEFAULT_PRECISIONS: dict[str, Precision] = {
    "ZS3": Precision(0.10, f"{_T2}; section 3.1 (tilt deck)"),
    "ZS1": Precision(0.10, f"{_T2}; section 3.9 (typical constant)"),
    "ZS2": Precision(0.10, f"{_T2}; section 3.9 (typical constant)"),
    "S1": Precision(0.05, f"{_T2}; section 3.5"),
    "S2": Precision(0.05, f"{_T2}; section 3.5"),
    "S3": Precision(0.05, f"{_T2}; section 3.5"),
    "S_taped": Precision(0.02, "assumed: spacing taped to +-1 cm on ~1 m"),
    "HR1": Precision(0.05, f"{_T2}; section 3.6"),
    "HR2": Precision(0.05, f"{_T2}; section 3.6"),
    "HR3": Precision(0.05, f"{_T2}; section 3.6"),
    "T1": Precision(0.01, "section 3.4 (switch strip)"),
    "T2": Precision(0.01, f"{_T2}; section 3.4"),
    "T3": Precision(0.01, f"{_T2}; section 3.4"),
    "A1": Precision(0.04, "section 3.4 (switch strip)"),
    "A2": Precision(0.04, f"{_T2}; section 3.4"),
    "A3": Precision(0.04, f"{_T2}; section 3.4"),
    "WAXL1": Precision(0.005, f"{_T2}; section 3.2"),
    "WAXL2": Precision(0.005, f"{_T2}; section 3.2"),
    "WAXL3": Precision(0.005, f"{_T2}; section 3.2"),
    "WS3": Precision(0.01, f"{_T2}; section 3.3"),
    "WS2": Precision(0.10, "section 3.3 (constant; assumed +-10%)"),
    "WU1": Precision(0.10, "section 3.3 (typical axle weight; assumed +-10%)"),
    "WU2": Precision(0.10, "section 3.3 (typical axle weight; assumed +-10%)"),
    "WU3": Precision(0.10, "section 3.3 (typical axle weight; assumed +-10%)"),
    "tyre": Precision(0.01, f"{_T2} (KT21); section 3.7: catalogued tyre"),
    "tyre_unknown": Precision(0.05, "assumed: size not catalogued, scaled from 11R22.5"),
    "R": Precision(0.05, "section 3.9: axle CG height = tyre radius (assumed +-5%)"),
    "spring1": Precision(0.10, f"{_T2}; section 3.8 (linear from capacity)"),
    "spring2": Precision(0.05, f"{_T2}; section 3.8 (stored table by identification)"),
    "spring3": Precision(0.10, f"{_T2}; section 3.8 (stored table by identification)"),
    "spring_typical": Precision(0.15, "assumed: a generic class, not the vehicle's own curve"),
    "spring_operator": Precision(0.05, "section 3.8: curve entered by the operator"),
    "spring_leaf": Precision(0.20, "section 3.8: from leaf dimensions ('precision will suffer very much'; assumed)"),
    "KRS": Precision(0.25, "section 3.9: typical auxiliary roll stiffness (assumed +-25%)"),
    "constant": Precision(0.10, "section 3.9: typical constant from Table B2 (assumed +-10%)"),
}


def load_precisions(path: str | Path | None = None) -> dict[str, Precision]:
    """Defaults overridden by a TOML file of ``[KEY] rel = 0.05, source = "..."`` tables."""
    p = Path(path) if path is not None else PRECISION_PATH
    out = dict(DEFAULT_PRECISIONS)
    if path is None and not p.exists():
        return out
    data = read_toml(p, "precision file", PrecisionError)
    for key, v in data.items():
        if not isinstance(v, dict) or "rel" not in v:
            raise PrecisionError(f"precision file {p}: [{key}] needs rel = <fraction, e.g. 0.05 for 5%>")
        rel = v["rel"]
        if isinstance(rel, bool) or not isinstance(rel, (int, float)) or not 0 <= rel < 1:  # NaN, inf fail too
            raise PrecisionError(f"precision file {p}: [{key}] rel must be a fraction between 0 and 1, got {rel!r}")
        out[key] = Precision(float(rel), str(v.get("source", f"{p.name}")))
    return out
