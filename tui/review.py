"""The Log review screen: the inspections in the station log with filters (since date, plate, verdict), the
detail of one (groups, result, tilt plot, events), reprint, export and the seal check.

Every database or printer call runs in a thread worker so a slow disk or printer never freezes the screen;
the results come back as messages (widgets.post_call).
"""

from __future__ import annotations

import json
import math
import textwrap
from collections.abc import Sequence
from datetime import datetime, timedelta
from pathlib import Path
from typing import Any

from textual import work
from textual.app import ComposeResult
from textual.binding import Binding
from textual.containers import Horizontal, VerticalScroll
from textual.screen import Screen
from textual.widgets import DataTable, Input, Static
from textual_plotext import PlotextPlot

from model.verdict import Verdict
from station.errors import UserFacingError

from .result import plot_fits
from .widgets import post_call


class FilterError(ValueError, UserFacingError):
    """A review filter the operator typed that cannot be used; the message says what to type instead."""

    def __init__(self, message: str):
        super().__init__(message)
        self.user_message = message


def parse_since(text: str, now: datetime | None = None) -> datetime | None:
    """'' -> None; 'YYYY-MM-DD' or ISO time; '7d' (days back). FilterError with what to type otherwise."""
    t = text.strip()
    if not t:
        return None
    if t[:-1].isdigit() and t[-1:] in ("d", "D"):
        return (now or datetime.now()) - timedelta(days=int(t[:-1]))
    try:
        return datetime.fromisoformat(t)
    except ValueError:
        raise FilterError(f"date {t!r}: use YYYY-MM-DD or e.g. 7d") from None


def parse_verdict(text: str) -> str | None:
    if not text.strip():
        return None
    try:
        return Verdict.parse(text).value
    except ValueError as exc:
        raise FilterError(str(exc)) from None


def row_of(s: Any) -> tuple[str, ...]:
    """One table row of an InspectionSummary."""
    return (
        str(s.id),
        s.started_at.strftime("%Y-%m-%d %H:%M"),
        (s.plate or s.vehicle_id or "")[:12],
        s.vehicle_class[:10],
        s.outcome or s.state,
        "sealed" if s.seal_hash else "",
    )


def render_detail(d: Any) -> str:
    """Text of one InspectionDetail: who, what, groups (loads kN), outcome and the last events."""
    s = d.summary
    lines = [
        f"#{s.id} {s.vehicle_id} ({s.vehicle_class}) operator {s.operator}",
        f"started {s.started_at:%Y-%m-%d %H:%M:%S}  outcome {s.outcome or s.state}",
    ]
    if s.outcome_reason:
        lines.append(f"reason: {s.outcome_reason}")
    for g in d.groups:
        load = "-"
        if g.zero_high_n is not None and g.zero_low_n is not None:
            load = f"{(g.zero_high_n + g.zero_low_n) / 1000:.1f} kN"
        skip = f" skipped: {g.skipped_reason}" if g.skipped_reason else ""
        axles = f"{len(g.axles)} axle" + ("" if len(g.axles) == 1 else "s")
        lines.append(f"  {g.name:13s} {axles:7s} {load:>10s} {g.sample_count} samples{skip}")
    if d.results:
        a = d.results[-1].analysis
        th = a.get("threshold_g")
        if isinstance(th, (int, float)) and math.isfinite(th):
            lines.append(f"threshold {th:.3f} g, verdict {a.get('verdict', '')}")
    lines.append(f"seal {s.seal_hash[:16]}..." if s.seal_hash else "not sealed")
    lines.append("events:")
    for e in d.events[-8:]:  # wrapped, not cut: the whole message reads at 80 columns
        lines += textwrap.wrap(
            e.message, 76, initial_indent=f"  {e.at:%H:%M:%S} {e.kind[:10]:10s} ", subsequent_indent=" " * 22
        ) or [f"  {e.at:%H:%M:%S} {e.kind[:10]}"]
    return "\n".join(lines)


class ReviewScreen(Screen[None]):
    """Log review. The table lists newest first; Enter on a row shows its detail."""

    BINDINGS = [
        Binding("ctrl+f", "search", "apply the filters", show=False),
        Binding("ctrl+r", "reprint", "reprint the selected ticket", show=False),
        Binding("ctrl+o", "export", "export the selected (JSON)", show=False),
        Binding("ctrl+g", "seal_check", "check the seals", show=False),
    ]
    HELP_TITLE = "Log review"
    AUTO_FOCUS = "#review-table"

    def help_keys(self) -> list[tuple[str, str]]:
        return [
            ("tab", "move between the filters and the table"),
            ("enter", "in a filter: search; on a row: show its detail"),
            ("ctrl+f", "search with the filters"),
            ("ctrl+r", "reprint the selected inspection's ticket"),
            ("ctrl+o", "export the selected inspection (recording JSON)"),
            ("ctrl+g", "seal check of the whole log"),
        ]

    def __init__(self, repo: Any, ticket_dir: Path | None) -> None:
        super().__init__(name="review")
        self.repo = repo
        self.ticket_dir = ticket_dir
        self.selected: int | None = None
        self.rows: list[Any] = []

    def compose(self) -> ComposeResult:
        yield Static("Log review  (ctrl+r reprint, ctrl+o export, ctrl+g seals)", classes="status")
        with Horizontal(id="review-filters"):
            yield Input(placeholder="since YYYY-MM-DD|7d", id="f-since")
            yield Input(placeholder="plate (tractor/trailer)", id="f-plate")
            yield Input(placeholder="verdict", id="f-verdict")
        table: DataTable[str] = DataTable(id="review-table", cursor_type="row", zebra_stripes=False)
        yield table
        with VerticalScroll(id="review-detail"):
            yield Static("", id="review-detail-text")
            yield PlotextPlot(id="review-plot")
        yield Static("", id="review-message", classes="reasons")

    def on_mount(self) -> None:
        table = self.query_one("#review-table", DataTable)
        table.add_columns("id", "started", "vehicle", "class", "outcome", "seal")
        self.query_one("#review-plot", PlotextPlot).display = False
        self.action_search()

    def set_message(self, text: str) -> None:
        self.query_one("#review-message", Static).update(text[:160])

    def on_input_submitted(self, event: Input.Submitted) -> None:
        self.action_search()

    def action_search(self) -> None:
        if self.repo is None:
            self.set_message("no station log open (start the console with --db PATH)")
            return
        try:
            since = parse_since(self.query_one("#f-since", Input).value)
            verdict = parse_verdict(self.query_one("#f-verdict", Input).value)
        except FilterError as exc:
            self.set_message(f"! {exc.user_message}")
            return
        plate = self.query_one("#f-plate", Input).value.strip() or None
        self.set_message("searching...")
        self._search(since, plate, verdict)

    @work(thread=True, exclusive=True, group="review-search")
    def _search(self, since: datetime | None, plate: str | None, verdict: str | None) -> None:
        try:
            rows = self.repo.list_inspections(since=since, plate=plate, verdict=verdict, limit=500)
        except Exception as exc:  # noqa: BLE001 - shown to the operator
            post_call(self.app, self.set_message, f"! {getattr(exc, 'user_message', exc)}")
            return
        post_call(self.app, self._fill, rows)

    def _fill(self, rows: Sequence[Any]) -> None:
        self.rows = list(rows)
        table = self.query_one("#review-table", DataTable)
        table.clear()
        for s in self.rows:
            table.add_row(*row_of(s), key=str(s.id))
        self.set_message(f"{len(self.rows)} inspection{'s' if len(self.rows) != 1 else ''}")
        if self.rows:
            self._select(self.rows[0].id)

    def on_data_table_row_highlighted(self, event: DataTable.RowHighlighted) -> None:
        if event.row_key is not None and event.row_key.value is not None:
            self.selected = int(event.row_key.value)

    def on_data_table_row_selected(self, event: DataTable.RowSelected) -> None:
        if event.row_key.value is not None:
            self._select(int(event.row_key.value))

    def _select(self, inspection_id: int) -> None:
        self.selected = inspection_id
        self._load_detail(inspection_id)

    @work(thread=True, exclusive=True, group="review-detail")
    def _load_detail(self, inspection_id: int) -> None:
        try:
            d = self.repo.get_inspection(inspection_id)
        except Exception as exc:  # noqa: BLE001
            post_call(self.app, self.set_message, f"! {getattr(exc, 'user_message', exc)}")
            return
        post_call(self.app, self._show_detail, d)

    def _show_detail(self, d: Any) -> None:
        self.query_one("#review-detail-text", Static).update(render_detail(d))
        plot = self.query_one("#review-plot", PlotextPlot)
        analysis = d.results[-1].analysis if d.results else None
        has_fits = bool(analysis and analysis.get("tilt_fits"))
        plot.display = has_fits
        if analysis and has_fits:
            plot_fits(plot, analysis)

    def action_reprint(self) -> None:
        if self.selected is None:
            self.set_message("select an inspection first")
            return
        self.set_message(f"reprinting #{self.selected}...")
        self._reprint(self.selected)

    @work(thread=True, group="review-print")
    def _reprint(self, inspection_id: int) -> None:
        from station import ticket as tk

        try:
            backend = tk.FileBackend(self.ticket_dir or Path("tickets"))
            out = tk.reprint(self.repo, inspection_id, backend)
            msg = f"#{inspection_id} reprinted: {out.message}" if out.ok else f"! reprint failed: {out.message}"
        except Exception as exc:  # noqa: BLE001
            msg = f"! {getattr(exc, 'user_message', exc)}"
        post_call(self.app, self.set_message, msg)

    def action_export(self) -> None:
        if self.selected is None:
            self.set_message("select an inspection first")
            return
        self._export(self.selected)

    @work(thread=True, group="review-export")
    def _export(self, inspection_id: int) -> None:
        try:
            rec = self.repo.export_recording(inspection_id)
            folder = self.ticket_dir or Path(".")
            folder.mkdir(parents=True, exist_ok=True)
            path = folder / f"inspection-{inspection_id}.json"
            path.write_text(json.dumps(rec.to_json_dict(), indent=1), encoding="utf-8")
            msg = f"#{inspection_id} exported to {path}"
        except Exception as exc:  # noqa: BLE001
            msg = f"! export failed: {getattr(exc, 'user_message', exc)}"
        post_call(self.app, self.set_message, msg)

    def action_seal_check(self) -> None:
        self.set_message("checking the seals...")
        self._seal_check()

    @work(thread=True, group="review-seal")
    def _seal_check(self) -> None:
        try:
            report = self.repo.verify()
            problems = list(report.problems)
            msg = (
                f"seal check: {report.seals_checked} sealed records intact"
                if not problems
                else f"! seal check FAILED ({len(problems)}): " + "; ".join(str(p) for p in problems[:3])
            )
        except Exception as exc:  # noqa: BLE001
            msg = f"! seal check failed: {getattr(exc, 'user_message', exc)}"
        post_call(self.app, self.set_message, msg)
