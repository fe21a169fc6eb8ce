"""Small console widgets, drawn with plain ASCII so they read on a Linux text console.

Each widget is a ``Static`` fed by a pure ``render_*`` function of the station's InspectionView (angles rad,
loads N); the functions are tested on their own. Loads are shown in kg, angles in degrees (the operator's
units); the names of the inputs keep their SI units.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from typing import Any

from rich.text import Text
from textual.app import RenderResult
from textual.message import Message
from textual.widget import Widget

from model.units import DEG, G0

GROUP_SHORT = {"front": "front", "tractor_rear": "tractor", "trailer": "trailer"}
ACTION_LABELS = {
    "weigh": "Weigh",
    "tilt": "Tilt",
    "lower": "Lower",
    "next_group": "Next",
    "repeat_tilt": "Again",
    "skip_group": "Skip",
    "abort": "Abort",
    "acknowledge_fault": "Ack",
    "confirm_lowering": "Lower-OK",
    "reset_drive_fault": "Reset",
}


_KIND_TAG = {"operator": "op", "transition": "step", "info": "info", "trip": "TRIP"}


def kg(load_n: float | None, width: int = 6) -> str:
    """A load in N as kg text (``width`` characters, thousands separated), '-' when unknown."""
    if load_n is None or not math.isfinite(load_n):
        return "-".rjust(width)
    k = round(load_n / G0)
    return f"{k if k != 0 else 0:,}".rjust(width)  # no "-0" for noise around zero


def gauge(value: float, full: float, width: int) -> str:
    """An ASCII bar '[####....]' of ``width`` characters for value/full (clamped to 0..1)."""
    inner = max(1, width - 2)
    frac = 0.0 if not (math.isfinite(value) and full > 0) else min(1.0, max(0.0, value / full))
    n = round(frac * inner)
    return "[" + "#" * n + "." * (inner - n) + "]"


def render_angle(view: Any, max_angle_rad: float, width: int = 24) -> str:
    """Tilt angle in degrees with a gauge to the deck's limit, and the jack-derived angle."""
    a = view.angle_rad
    txt = f"{a / DEG:5.2f} deg" if math.isfinite(a) else "  -  deg"
    j = view.jack_angle_rad
    jack = f"{j / DEG:5.2f}" if math.isfinite(j) else "  -  "
    return f"TILT {txt}\n{gauge(abs(a), max_angle_rad, width)}\njack {jack} deg\nlimit {max_angle_rad / DEG:.1f} deg"


def render_loads(view: Any) -> str:
    """The four load cells (pad x fore/aft cell), the pad sums and the total, then each axle group's weighed
    load: all in kg. The cells are named fore/aft, not front/rear, so they are not read as axle groups."""
    ld = view.loads
    lines = [
        "cells kg  fore    aft    pad",
        f"high pad{kg(ld.high_front_n, 7)}{kg(ld.high_rear_n, 7)}{kg(ld.high_n, 7)}",
        f"low pad {kg(ld.low_front_n, 7)}{kg(ld.low_rear_n, 7)}{kg(ld.low_n, 7)}",
    ]
    share = ld.high_share
    # the high-side share means nothing on an empty scale (noise over noise): shown from 100 kg on the cells
    known = math.isfinite(share) and math.isfinite(ld.total_n) and abs(ld.total_n) >= 1000.0
    lines.append(f"on scale{kg(ld.total_n, 7)} kg" + (f"  high {share:4.2f}" if known else ""))
    for g in view.groups:
        lines.append(f"{GROUP_SHORT.get(g.name, g.name):8s}{kg(g.load_n, 7)} kg {g.status[:9]}")
    return "\n".join(lines)


def render_drive(view: Any) -> str:
    """Drive state, limit switches and each device's health (heartbeat age in ms, error count)."""
    lim = ("LOWER" if view.lower_limit else "lower") + " " + ("UPPER" if view.upper_limit else "upper")
    lines = [f"DRIVE {view.drive_state}", f"limits {lim}"]
    for h in view.health:
        mark = "ok " if h.ok else "BAD"
        lines.append(f"{mark} {h.name[:7]:7s} {age_text(h.heartbeat_age_s):>5s} e{count_text(h.errors)}")
    if view.lost_samples:
        lines.append(f"LOST {view.lost_samples} samples")
    return "\n".join(lines)


def age_text(age_s: float | None) -> str:
    """A heartbeat age in at most 5 characters: '40ms', '2.5s', '99s+', '-' when never seen."""
    if age_s is None or not math.isfinite(age_s):
        return "-"
    if age_s < 1.0:
        return f"{age_s * 1000:.0f}ms"
    return f"{age_s:.1f}s" if age_s < 10 else (f"{age_s:.0f}s" if age_s < 100 else "99s+")


def count_text(n: int) -> str:
    """An error count in at most 4 characters (the drive panel is 22 wide): 7, 999, 12k, 1M+."""
    if n < 1000:
        return str(n)
    return f"{n // 1000}k" if n < 1_000_000 else "1M+"


def render_strip(closed: Iterable[int], switches: int, width: int) -> str:
    """The strip as ``width`` cells across the deck: '#' where a tyre closes any switch of the cell."""
    width = max(8, width)
    per = max(1, math.ceil(switches / width))
    cells = ["."] * math.ceil(switches / per)
    for i in closed:
        if 0 <= i < switches:
            cells[i // per] = "#"
    return "|" + "".join(cells) + "|"


def render_axles(axles: Sequence[Any], limit: int = 4) -> str:
    """Decoded axles: tyres, track and dual spacing (m), spacing to the previous axle (m)."""
    if not axles:
        return "no axles decoded yet"
    out = []
    shown = list(axles)[-limit:]
    first = len(axles) - len(shown)
    for k, a in enumerate(shown, start=first + 1):
        dual = f" dual {a.dual_spacing_m:.3f}" if getattr(a, "dual_spacing_m", None) else ""
        gap = f" gap {a.spacing_to_previous_m:.2f}" if getattr(a, "spacing_to_previous_m", None) else ""
        out.append(f"axle {k}: {a.tyres_per_side}/side track {a.track_m:.3f} m{dual}{gap}")
    return "\n".join(out)


def render_actions(view: Any) -> Text:
    """The e-stop key first (always there), then the step actions of this step with their keys: enabled ones in
    reverse video, ones waiting for something dimmed (their reasons are on the line above). Actions that do not
    belong to the step ("not possible while ...") are left out, so the recovery (F10) and drive reset (F11)
    keys fit at 80 columns when they apply."""
    from .keys import ACTION_KEYS, ESTOP_KEY

    t = Text()
    t.append(f"{ESTOP_KEY.upper()} E-STOP", style="bold white on red")
    by_name = {a.name: a for a in view.actions}
    for name, key in ACTION_KEYS.items():
        a = by_name.get(name)
        if a is None or (not a.enabled and (not a.reason or a.reason.startswith("not possible while"))):
            continue
        t.append(" ")
        t.append(f"{key.upper()} {ACTION_LABELS.get(name, name)}", style="bold reverse" if a.enabled else "dim")
    return t


def disabled_reasons(view: Any) -> list[str]:
    """'Action: reason' for the disabled step actions that matter now (skips 'not possible while ...')."""
    out = []
    for a in view.actions:
        if not a.enabled and a.reason and not a.reason.startswith("not possible while"):
            out.append(f"{ACTION_LABELS.get(a.name, a.name)}: {a.reason}")
    return out


def render_events(events: Sequence[Any], n: int, width: int = 80) -> str:
    """The last ``n`` events, one line each (cut at ``width``: a wrapped line would push the newest out)."""
    # the text says what happened; the kind is only a tag: operator and transition lines already say so
    lines = [f"{e.t_s:8.1f} {_KIND_TAG.get(e.kind, e.kind[:4]):4s} {e.text}" for e in list(events)[-n:]]
    lines = [ln if len(ln) <= width else ln[: width - 1] + "~" for ln in lines]
    return "\n".join(lines) or "(no events yet)"


def threshold_bar(interval_g: Sequence[float], threshold_g: float, limit_g: float, width: int = 60) -> str:
    """Threshold (*) with its interval (=) against the limit (|) on a 0.2..0.8 g axis, ASCII, two lines."""
    lo_axis, hi_axis = 0.2, 0.8
    vals = [v for v in (*interval_g, threshold_g, limit_g) if math.isfinite(v)]
    if vals:
        lo_axis = min(lo_axis, math.floor(min(vals) * 10) / 10)
        hi_axis = max(hi_axis, math.ceil(max(vals) * 10) / 10)
    cells = [" "] * width

    def pos(g: float) -> int:
        return min(width - 1, max(0, round((g - lo_axis) / (hi_axis - lo_axis) * (width - 1))))

    lo, hi = interval_g[0], interval_g[1]
    if math.isfinite(lo) and math.isfinite(hi):
        for i in range(pos(lo), pos(hi) + 1):
            cells[i] = "="
    if math.isfinite(threshold_g):
        cells[pos(threshold_g)] = "*"
    if math.isfinite(limit_g):
        cells[pos(limit_g)] = "|"
    axis = f"{lo_axis:.1f} g".ljust(width - 6) + f"{hi_axis:.1f} g"
    return "[" + "".join(cells) + "]\n " + axis


BIG_FONT: dict[str, tuple[str, ...]] = {
    "P": ("### ", "#  #", "### ", "#   ", "#   "),
    "A": (" ## ", "#  #", "####", "#  #", "#  #"),
    "S": (" ###", "#   ", " ## ", "   #", "### "),
    "F": ("####", "#   ", "### ", "#   ", "#   "),
    "I": ("###", " # ", " # ", " # ", "###"),
    "L": ("#   ", "#   ", "#   ", "#   ", "####"),
    "R": ("### ", "#  #", "### ", "# # ", "#  #"),
    "E": ("####", "#   ", "### ", "#   ", "####"),
}


def big_verdict(verdict: str) -> str:
    """PASS, FAIL or REFER in five-row ASCII letters; anything else (NOT ASSESSED) in plain capitals."""
    word = verdict.upper()
    if word not in ("PASS", "FAIL", "REFER"):
        return word.replace("_", " ")
    return "\n".join("  ".join(BIG_FONT[c][row] for c in word).rstrip() for row in range(5))


class Panel(Widget):
    """A text panel (bordered by CSS) with a title. ``show(text)`` repaints it only when the text changed and
    never asks for a new layout (the sizes are fixed by the stylesheet), which keeps a 15 Hz refresh cheap."""

    def __init__(self, title: str = "", *, id: str | None = None, classes: str | None = None) -> None:
        super().__init__(id=id, classes=classes)
        self.border_title = title or None
        self._content: str | Text = ""
        self._last: object = None

    def render(self) -> RenderResult:
        return self._content

    def show(self, content: str | Text) -> None:
        key = content.plain if isinstance(content, Text) else content
        if key != self._last:
            self._last = key
            self._content = content
            self.refresh()

    @property
    def text(self) -> str:
        """The plain text shown now."""
        c = self._content
        return c.plain if isinstance(c, Text) else c


class RunLater(Message):
    """A call for the UI thread, posted from a worker thread (post_message is thread-safe and, unlike
    call_from_thread, never waits: a worker finishing while the app shuts down cannot deadlock it)."""

    def __init__(self, fn: Any, *args: Any) -> None:
        super().__init__()
        self.fn = fn
        self.args = args


def post_call(app: Any, fn: Any, *args: Any) -> None:
    """Run ``fn(*args)`` on the app's thread soon; dropped quietly once the app has closed."""
    app.post_message(RunLater(fn, *args))
