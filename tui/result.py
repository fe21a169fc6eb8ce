"""The Result screen: the threshold with its 95% interval against the limit, the verdict in large type, the CG
heights per group with the tilt plot (points and fitted line, up and down passes), the tornado list, what would
pass, and the actions (print ticket, save, new inspection).

It renders an AnalysisResult.to_dict() (keys documented in the console's brief); ``render_result_text`` is the
pure text part (tested on its own). Thresholds in g, heights in m.
"""

from __future__ import annotations

import math
import textwrap
from collections.abc import Mapping
from typing import Any

from textual.app import ComposeResult
from textual.binding import Binding
from textual.containers import VerticalScroll
from textual.screen import Screen
from textual.widgets import Static
from textual_plotext import PlotextPlot

from .widgets import big_verdict, threshold_bar

PARAM_UNITS_SHOWN = 6  # tornado rows shown at 80x24


def _g(x: Any) -> float:
    return float(x) if isinstance(x, (int, float)) and not isinstance(x, bool) else math.nan


def render_summary(r: Mapping[str, Any]) -> str:
    """Verdict lines: the large verdict, threshold with interval and the limit with its source."""
    verdict = str(r.get("verdict", "NOT_ASSESSED"))
    lines = [big_verdict(verdict)]
    if not r.get("assessed", False):
        lines.append(f"NOT ASSESSED: {r.get('reason') or 'no reason given'}")
        return "\n".join(lines)
    iv = r.get("interval_g") or [math.nan, math.nan]
    lines.append(
        f"threshold {_g(r.get('threshold_g')):.3f} g  95% [{_g(iv[0]):.3f}, {_g(iv[1]):.3f}] g"
        f"  limit {_g(r.get('limit_g')):.2f} g ({r.get('vehicle_class', '')})"
    )
    lines.append(verdict_words(r))
    lines.append(textwrap.fill(f"limit source: {r.get('limit_source', '')}", width=78, subsequent_indent="  "))
    return "\n".join(lines)


def verdict_words(r: Mapping[str, Any]) -> str:
    """The verdict in words: which bound of the 95% interval against the limit decided it."""
    iv = r.get("interval_g") or [math.nan, math.nan]
    lo, hi, lim = _g(iv[0]), _g(iv[1]), _g(r.get("limit_g"))
    v = str(r.get("verdict", "")).upper()
    if v == "PASS":
        return f"lower 95% bound {lo:.3f} g reaches the limit {lim:.2f} g: PASS"
    if v == "FAIL" and math.isfinite(hi):
        return f"upper 95% bound {hi:.3f} g is below the limit {lim:.2f} g: FAIL"
    if v == "FAIL":
        return f"FAIL on the deck's own measurement (limit {lim:.2f} g): {r.get('reason') or ''}"[:160]
    if v == "REFER":
        return f"the 95% interval {lo:.3f}..{hi:.3f} g holds the limit {lim:.2f} g: REFER to a tilt-table test"
    return f"verdict {v}"


def render_bar(r: Mapping[str, Any], width: int = 70) -> str:
    if not r.get("assessed", False):
        return ""
    iv = r.get("interval_g") or [math.nan, math.nan]
    bar = threshold_bar([_g(iv[0]), _g(iv[1])], _g(r.get("threshold_g")), _g(r.get("limit_g")), width)
    return bar + "\n * threshold  = 95% interval  | limit"


CG_LEGEND = (
    "apparent: the CG height the tilt shows if the group were rigid\n"
    "+-se: its standard error (1 sigma)\n"
    "model: the height the roll model needs to match the tilt (springs, tyres)\n"
    "rigid body NO: the load transfer was not straight in tan(angle): the body\n"
    "  rolled on its springs, so the apparent height misleads; the model counts"
)


def render_cg(r: Mapping[str, Any]) -> str:
    """CG height per tilted group: apparent (+- 1 se) and model-consistent, m; a legend says what they mean."""
    rows = ["CG height m     apparent    +-se   model   rigid body"]
    for c in r.get("cg") or []:
        model = c.get("model_z_m")
        rows.append(
            f"{str(c.get('group', ''))[:14]:14s} {_g(c.get('apparent_z_m')):8.3f} {_g(c.get('apparent_se_m')):7.3f}"
            f" {'   -   ' if model is None else f'{_g(model):7.3f}'}   {'ok' if c.get('rigid_body_ok') else 'NO'}"
        )
        why = str(c.get("rigid_body_reason") or "")
        if not c.get("rigid_body_ok") and why:
            rows.append(textwrap.fill(why, width=78, initial_indent="  NO because: ", subsequent_indent="    "))
    rows.append(CG_LEGEND)
    return "\n".join(rows)


def render_tornado(r: Mapping[str, Any], n: int = PARAM_UNITS_SHOWN) -> str:
    """What limits the certainty: parameter, precision, effect on the threshold (g), largest first."""
    items = sorted(r.get("tornado") or [], key=lambda t: -abs(_g(t.get("effect_g"))))
    rows = ["What limits the certainty   +-prec   effect g"]
    for t in items[:n]:
        desc = f"{t.get('parameter', '')} {t.get('description', '')}"[:26]
        rows.append(f"{desc:26s} {_g(t.get('precision_rel')) * 100:6.1f}% {_g(t.get('effect_g')):+8.3f}")
    return "\n".join(rows)


def render_would_pass(r: Mapping[str, Any]) -> str:
    wp = r.get("would_pass")
    if not wp:
        return "would pass: -"
    return (
        f"would pass with CG height <= {_g(wp.get('zs3_max_m')):.2f} m"
        f" (lower the load by {_g(wp.get('lower_load_by_m')):.2f} m)"
    )


def render_result_text(r: Mapping[str, Any]) -> str:
    """Every text part of the result screen, in screen order."""
    parts = [render_summary(r), render_bar(r), render_cg(r), render_tornado(r), render_would_pass(r)]
    return "\n\n".join(p for p in parts if p)


def plot_fits(plot: PlotextPlot, r: Mapping[str, Any], group: str | None = None) -> None:
    """Points and fitted line of the up and down passes of one group (the first with fits by default)."""
    plt = plot.plt
    plt.clear_data()
    plt.clear_figure()
    fits = [f for f in r.get("tilt_fits") or [] if group is None or f.get("group") == group]
    if not fits:
        plt.title("no tilt fits")
        plot.refresh()
        return
    f = fits[0]
    plt.title(f"tilt fit {f.get('group', '')}: y vs tan(theta)")
    for p in f.get("passes") or []:
        xs = [float(x) for x in p.get("x") or []]
        ys = [float(y) for y in p.get("y") or []]
        marker = "+" if p.get("direction") == "up" else "x"
        if xs:
            plt.scatter(xs, ys, marker=marker, label=f"{p.get('direction')} points")
            lo, hi = min(xs), max(xs)
            a, b = _g(p.get("slope")), _g(p.get("intercept"))
            plt.plot([lo, hi], [a * lo + b, a * hi + b], marker="-", label=f"{p.get('direction')} fit")
    plot.refresh()


class ResultScreen(Screen[None]):
    """The result of the last analysis (``set_result(dict)``; the app feeds it from the session)."""

    BINDINGS = [
        Binding("p", "app.print_ticket", "print ticket", show=False),
        Binding("s", "app.save_record", "save the recording (JSON)", show=False),
        Binding("n", "app.new_inspection", "new inspection", show=False),
        Binding("a", "app.same_vehicle", "same vehicle again", show=False),
        Binding("tab", "next_plot", "next group's plot", show=False),
    ]
    HELP_TITLE = "Result"

    def help_keys(self) -> list[tuple[str, str]]:
        return [
            ("p", "print the ticket again"),
            ("s", "save the recording as JSON (for station replay)"),
            ("n", "new inspection: the Vehicle screen, blank"),
            ("a", "same vehicle again: the Vehicle screen with its entries copied"),
            ("tab", "show the next group's tilt plot"),
            ("up/down", "scroll"),
        ]

    def __init__(self, result: Mapping[str, Any] | None = None) -> None:
        super().__init__(name="result")
        self.result: Mapping[str, Any] | None = result
        self._plot_index = 0
        self._message = ""

    def compose(self) -> ComposeResult:
        yield Static("Result  (p print, s save, n new, a same vehicle again, F1 help)", classes="status")
        with VerticalScroll(id="result-body"):
            yield Static("", id="result-summary")
            yield Static("", id="result-bar")
            yield Static("", id="result-cg")
            yield PlotextPlot(id="result-plot")
            yield Static("", id="result-tornado")
            yield Static("", id="result-would")
        yield Static("", id="result-message", classes="reasons")

    def on_mount(self) -> None:
        self._draw()
        self.query_one("#result-message", Static).update(self._message)

    def set_result(self, result: Mapping[str, Any] | None) -> None:
        if result is self.result:
            return
        self.result = result
        self._plot_index = 0
        if self.is_mounted:
            self._draw()

    def set_message(self, text: str) -> None:
        self._message = text
        for w in self.query("#result-message").results(Static):  # none before compose: on_mount shows it
            w.update(text)

    def _draw(self) -> None:
        plots = list(self.query("#result-plot").results(PlotextPlot))
        if not plots:  # mounted but not composed yet: on_mount draws
            return
        r = self.result
        plot = plots[0]
        if r is None:
            self.query_one("#result-summary", Static).update("No result yet: finish an inspection first.")
            for wid in ("#result-bar", "#result-cg", "#result-tornado", "#result-would"):
                self.query_one(wid, Static).update("")
            plot.display = False
            return
        self.query_one("#result-summary", Static).update(render_summary(r))
        self.query_one("#result-bar", Static).update(render_bar(r))
        self.query_one("#result-cg", Static).update(render_cg(r))
        self.query_one("#result-tornado", Static).update(render_tornado(r))
        self.query_one("#result-would", Static).update(render_would_pass(r))
        groups = [f.get("group") for f in r.get("tilt_fits") or []]
        plot.display = bool(groups)
        if groups:
            plot_fits(plot, r, groups[self._plot_index % len(groups)])

    def action_next_plot(self) -> None:
        self._plot_index += 1
        self._draw()
