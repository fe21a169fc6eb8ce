"""Console screens over a scripted inspection (frozen views): keys -> actions, validation beside the fields,
result rendering, help, calibration PIN, and the log review over a real SQLite log."""

from __future__ import annotations

import math
import re
import time
from dataclasses import replace
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import pytest

from model.recording import OperatorEntries
from model.verdict import Verdict
from station.log.repository import LogRepository
from tests.test_tui_fakes import RESULT, actions, fake_session, ready_view
from tui.app import StationConsole
from tui.calibration import PinError, PinStore
from tui.result import render_result_text
from tui.review import FilterError, parse_since, parse_verdict
from tui.vehicle import check_entries
from tui.widgets import big_verdict, gauge, render_strip, threshold_bar

SIZE = (80, 24)


async def settle(pilot: Any, pred: Any = None, timeout_s: float = 5.0) -> None:
    """Pause until ``pred()`` (and the app's action thread is idle), with a deadline."""
    end = time.monotonic() + timeout_s
    while (pred is not None and not pred()) or pilot.app.busy:
        assert time.monotonic() < end, "timed out"
        await pilot.pause(0.01)
    await pilot.pause()


def on_screen(app: Any, name: str) -> bool:
    """The app shows screen ``name`` and it is composed (its fields can be queried)."""
    return bool(app.screen.name == name and app.screen.is_mounted)


# --- pure renderers ---------------------------------------------------------------------------
def test_gauge_and_strip_are_ascii_and_scale() -> None:
    assert gauge(3.0, 6.0, 12) == "[#####.....]"
    assert gauge(9.0, 6.0, 6) == "[####]"  # clamped
    strip = render_strip({0, 1, 130, 255}, 256, 64)
    assert strip == "|" + "#" + "." * 31 + "#" + "." * 30 + "#" + "|"
    assert all(ord(c) < 128 for c in strip)


def test_threshold_bar_places_interval_threshold_and_limit() -> None:
    bar = threshold_bar([0.30, 0.40], 0.35, 0.45, width=61).splitlines()[0]
    cells = bar[1:-1]
    # 0.2..0.8 g over 61 cells: 0.01 g per cell
    assert cells.index("*") == 15 and cells.index("|") == 25
    assert cells[10:21] == "=====*=====" and cells[21:25] == "    "


def test_big_verdict_and_not_assessed() -> None:
    assert len(big_verdict("FAIL").splitlines()) == 5
    assert big_verdict("NOT_ASSESSED") == "NOT ASSESSED"


def test_result_text_lists_cg_tornado_largest_first_and_what_would_pass() -> None:
    text = render_result_text(RESULT)
    assert "0.331 g" in text and "[0.312, 0.350]" in text and "limit 0.35 g" in text
    assert text.index("ZS3") < text.index("KT21") < text.index("T3 ")
    assert "1.620" in text and "1.710" in text and "NO" in text
    assert "<= 1.74 m" in text and "0.14 m" in text
    na = render_result_text({"assessed": False, "verdict": "NOT_ASSESSED", "reason": "trailer not tilted"})
    assert "NOT ASSESSED: trailer not tilted" in na


def test_review_filters_say_what_to_type() -> None:
    assert parse_since("") is None
    assert parse_since("2026-01-02") == datetime(2026, 1, 2)
    assert parse_since("7d", now=datetime(2026, 1, 9)) == datetime(2026, 1, 2)
    with pytest.raises(FilterError, match="YYYY-MM-DD"):
        parse_since("last tuesday")
    assert parse_verdict("not assessed") == "NOT_ASSESSED"
    with pytest.raises(FilterError, match="PASS"):
        parse_verdict("maybe")


def test_entries_check_refuses_bad_and_missing_fields() -> None:
    from model.tyres import lookup_tyre

    ids = {"tractor_rear": ["steel-multileaf"], "trailer": ["steel-multileaf"]}
    good = {
        "tyre_front": "11R22.5",
        "tyre_tractor_rear": "295/75R22.5",
        "tyre_trailer": "11R22.5",
        "susp_tractor_rear": "steel-multileaf",
        "susp_trailer": "unknown",
        "leaf_trailer": "1.2, 0.076, 0.016, 8",
        "spacing_tractor_rear": "1.016",
        "rating_tractor_rear": "9071.85",
        "front_capacity": "5443",
    }
    entries, errors, _ = check_entries(good, lookup_tyre, ids)
    assert errors == {}
    assert entries is not None and entries.front_axle_capacity_kg == 5443.0
    assert entries.spring_spacing_m == {"tractor_rear": 1.016}
    assert entries.leaf_springs["trailer"]["leaves"] == 8
    bad = {**good, "tyre_trailer": "11X22", "spacing_tractor_rear": "3", "front_capacity": ""}
    entries, errors, _ = check_entries(bad, lookup_tyre, ids)
    assert entries is None
    assert set(errors) == {"tyre_trailer", "spacing_tractor_rear", "front_capacity"}
    assert "11X22" in errors["tyre_trailer"] and "0.3..2 m" in errors["spacing_tractor_rear"]


def test_pin_is_stored_salted_and_checked(tmp_path: Path) -> None:
    a, b = PinStore(tmp_path / "a"), PinStore(tmp_path / "b")
    a.set_pin("4711")
    b.set_pin("4711")
    assert a.check("4711") and not a.check("4712")
    assert "4711" not in a.path.read_text()
    assert a.path.read_text() != b.path.read_text()  # salted
    assert (a.path.stat().st_mode & 0o777) == 0o600
    with pytest.raises(PinError, match="4 to 12 digits"):
        a.set_pin("12")


# --- the app over a scripted inspection ---------------------------------------------------------
async def test_deck_screen_shows_the_live_values() -> None:
    view = ready_view(strip_closed=frozenset({10, 11, 200}), lost_samples=3)
    view = replace(view, actions=actions({"weigh": None, "tilt": "the deck is not level", "abort": None}))
    app = StationConsole(fake_session(view), live=False)
    async with app.run_test(size=SIZE) as pilot:
        await settle(pilot)
        deck = app.screen
        text = {w.id: w.text for w in deck.query("Panel")}  # type: ignore[attr-defined]
        assert "TILT  0.02 deg" in text["deck-angle"]
        # kg, the operator's unit (20100 N on the high fore cell, 39900 N high pad, 80700 N on the scale)
        loads = text["deck-loads"]
        assert "2,050" in loads and "4,069" in loads and "8,229 kg" in loads and "kN" not in loads
        assert "fore" in loads and "aft" in loads and "front " not in loads.splitlines()[0]  # cells, not axle groups
        assert "LOST 3 samples" in text["deck-drive"] and "e2" in text["deck-drive"]
        assert text["deck-strip"].startswith("|..#") and "track 1.865 m dual 0.351" in text["deck-strip"]
        assert text["deck-instruction"] == "Tractor rear group at standstill: weigh or tilt"
        assert text["deck-reasons"] == "disabled: Tilt: the deck is not level"
        assert text["deck-actions"].startswith("F12 E-STOP") and "F3 Tilt" in text["deck-actions"]


async def test_function_keys_call_the_step_actions_and_abort_asks_why() -> None:
    s = fake_session()
    insp: Any = s.inspection
    app = StationConsole(s, live=False)
    async with app.run_test(size=SIZE) as pilot:
        await pilot.press("f2", "f3", "f4", "f5", "f6", "f9")
        await settle(pilot)
        assert [c[0] for c in insp.calls] == [
            "weigh",
            "tilt",
            "lower",
            "next_group",
            "repeat_tilt",
            "acknowledge_fault",
        ]
        await pilot.press("f8")
        await settle(pilot, lambda: app.screen.__class__.__name__ == "ReasonScreen")
        await pilot.press("enter")  # empty: refused, the prompt stays
        await pilot.pause()
        assert app.screen.__class__.__name__ == "ReasonScreen"
        await pilot.press(*"driver left", "enter")
        await settle(pilot, lambda: insp.calls[-1][0] == "abort")
        assert insp.calls[-1] == ("abort", "driver left")
        await pilot.press("f7", "escape")  # a skip cancelled: nothing sent
        await settle(pilot)
        assert insp.calls[-1][0] == "abort"
        await pilot.press("f12")
        await settle(pilot, lambda: insp.calls[-1][0] == "estop")
        assert insp.calls[-1] == ("estop", "console key")


async def test_a_refused_action_shows_the_station_message() -> None:
    s = fake_session()
    s.inspection.fail["tilt"] = "cannot tilt: the vehicle is not at standstill"  # type: ignore[attr-defined]
    app = StationConsole(s, live=False)
    async with app.run_test(size=SIZE) as pilot:
        await pilot.press("f3")
        await settle(pilot, lambda: "standstill" in app.message)
        app.refresh_view()
        await pilot.pause()
        assert "! tilt: cannot tilt: the vehicle is not at standstill" in app.screen.query_one("#deck-reasons").text  # type: ignore[attr-defined]


async def test_e_stop_works_from_a_text_field() -> None:
    s = fake_session(replace(ready_view(), state="idle"))
    app = StationConsole(s, live=False)
    async with app.run_test(size=SIZE) as pilot:
        await pilot.press("v")
        await settle(pilot, lambda: on_screen(app, "vehicle"))
        await pilot.press("x", "f12")
        await settle(pilot, lambda: bool(s.inspection.calls))  # type: ignore[attr-defined]
        assert s.inspection.calls == [("estop", "console key")]  # type: ignore[attr-defined]


async def test_identification_refuses_a_missing_operator_beside_the_field() -> None:
    s = fake_session(replace(ready_view(), state="idle"))
    app = StationConsole(s, live=False)
    async with app.run_test(size=SIZE) as pilot:
        await pilot.press("v")
        await settle(pilot, lambda: on_screen(app, "vehicle"))
        await pilot.press(*"XYZ 987", "ctrl+s")
        await settle(pilot)
        why = app.screen.query_one("#operator-why")
        assert "required" in str(why.render()) and why.has_class("error")
        assert s.inspection.calls == []  # type: ignore[attr-defined]
        assert app.focused is not None and app.focused.id == "operator"  # the field in error has the focus
        await pilot.press(*"bob", "ctrl+s")
        await settle(pilot, lambda: bool(s.inspection.calls))  # type: ignore[attr-defined]
        assert s.inspection.calls == [("start", "XYZ987", "general", "bob")]  # type: ignore[attr-defined]
        assert s.inspection.vehicle == {"plate": "XYZ987"}  # type: ignore[attr-defined]  # normalised plate


async def test_entries_bad_tyre_and_missing_entry_are_refused_beside_the_field() -> None:
    s = fake_session(replace(ready_view(), state="entries", step="Entries"))
    app = StationConsole(s, live=False)
    async with app.run_test(size=SIZE) as pilot:
        await pilot.press("v")
        await settle(pilot, lambda: on_screen(app, "vehicle"))
        screen: Any = app.screen
        screen.query_one("#tyre_front").focus()
        await pilot.press(*"11R22.5", "tab", *"12Q99", "tab", *"11R22.5", "ctrl+s")
        await settle(pilot)
        tyre_why = str(screen.query_one("#tyre_tractor_rear-why").render())
        assert "12Q99" in tyre_why and "not a size code" in tyre_why
        assert "required" in str(screen.query_one("#susp_trailer-why").render())
        assert "required" in str(screen.query_one("#front_capacity-why").render())
        assert "ok 11R22.5" in str(screen.query_one("#tyre_front-why").render())
        assert s.inspection.calls == []  # type: ignore[attr-defined]
        assert app.focused is not None and app.focused.id == "tyre_tractor_rear"  # first error focused


async def test_valid_entries_are_submitted_and_the_result_shown() -> None:
    s = fake_session(replace(ready_view(), state="entries", step="Entries"), result=RESULT)
    app = StationConsole(s, live=False)
    async with app.run_test(size=SIZE) as pilot:
        await pilot.press("v")
        await settle(pilot, lambda: on_screen(app, "vehicle"))
        await settle(pilot, lambda: app.focused is not None and app.focused.id == "tyre_front", 60.0)
        screen: Any = app.screen
        for fid, value in (("tyre_front", "11R22.5"), ("tyre_tractor_rear", "11R22.5"), ("tyre_trailer", "11R22.5")):
            screen.query_one(f"#{fid}").focus()
            await pilot.press(*value)
        for g in ("tractor_rear", "trailer"):
            screen.query_one(f"#susp_{g}").focus()
            await pilot.press("enter", "down", "enter")
            screen.query_one(f"#rating_{g}").focus()
            await pilot.press(*"9000")
        screen.query_one("#front_capacity").focus()
        await pilot.press(*"5443", "ctrl+s")
        await settle(pilot, lambda: app.screen.name == "result" and app.screen.is_mounted)
        call = s.inspection.calls[-1]  # type: ignore[attr-defined]
        assert call[0] == "submit_entries" and isinstance(call[1], OperatorEntries)
        assert call[1].tyres == {"front": "11R22.5", "tractor_rear": "11R22.5", "trailer": "11R22.5"}
        assert set(call[1].suspensions) == {"tractor_rear", "trailer"}
        assert "0.331 g" in str(app.screen.query_one("#result-summary").render())


async def test_help_lists_the_keys_of_the_current_screen() -> None:
    app = StationConsole(fake_session(), live=False)
    async with app.run_test(size=SIZE) as pilot:
        await pilot.press("f1")
        await settle(pilot, lambda: app.screen.__class__.__name__ == "HelpScreen")
        text = str(app.screen.query_one("#help-text").render())
        assert "Keys: Deck" in text and "F3" in text and "F12" in text
        await pilot.press("escape", "v")
        await settle(pilot, lambda: on_screen(app, "vehicle"))
        await pilot.press("f1")
        await settle(pilot, lambda: app.screen.__class__.__name__ == "HelpScreen")
        assert "ctrl+s" in str(app.screen.query_one("#help-text").render())


class FakeCalibration:
    """The station calibration service's surface (station.calibration.CalibrationService), recording calls."""

    def __init__(self) -> None:
        self.calls: list[tuple[Any, ...]] = []

    def status(self) -> Any:
        from station.calibration import CalibrationStatus

        return CalibrationStatus({}, None, 30.0, "warn", datetime(2026, 12, 17, tzinfo=UTC))

    def zero_loadcells(self, who: str) -> dict[str, float]:
        self.calls.append(("zero", who))
        return {"high_front": 4000.0, "high_rear": 4000.0, "low_front": 4000.0, "low_rear": 4000.0}

    def span_loadcell(self, pad: str, known_n: float, who: str) -> float:
        self.calls.append(("span", pad, round(known_n, 3), who))
        return 1.0021

    def zero_inclinometer(self, who: str) -> float:
        self.calls.append(("incl", who))
        return 0.0009


async def test_calibration_needs_the_pin_and_runs_each_calibration_for_the_supervisor(tmp_path: Path) -> None:
    cal = FakeCalibration()
    PinStore(tmp_path).set_pin("2468")
    s = fake_session(tmp=tmp_path, calibration=cal)
    app = StationConsole(s, live=False)
    async with app.run_test(size=SIZE) as pilot:
        await pilot.press("c")
        await settle(pilot, lambda: on_screen(app, "calibration"))
        screen: Any = app.screen
        assert app.focused is None  # no field has the focus: the screen letters still work
        assert "CALIBRATION OVERDUE" in str(screen.query_one("#cal-last").render())
        await pilot.press("ctrl+o")
        await settle(pilot)
        assert cal.calls == [] and "locked" in str(screen.query_one("#cal-log").render())
        await pilot.press("tab", *"sue", "tab", *"11x11", "enter")  # a letter never lands in the PIN
        await settle(pilot)
        assert "wrong PIN: 2 tries left" in str(screen.query_one("#cal-pin-why").render()) and not screen.unlocked
        await pilot.press(*"2468", "enter", "tab", *"low_rear", "tab", *"2000", "ctrl+n")
        await settle(pilot, lambda: len(cal.calls) == 1)
        assert screen.unlocked
        await pilot.press("ctrl+o")
        await settle(pilot, lambda: len(cal.calls) == 2)
        await pilot.press("ctrl+t")
        await settle(pilot, lambda: len(cal.calls) == 3)
        await settle(pilot, lambda: "logged" in str(screen.query_one("#cal-log").render()))
        await pilot.press("escape", "d")  # Esc leaves the field, then d is the Deck screen
        await settle(pilot, lambda: on_screen(app, "deck"))
    assert cal.calls == [("span", "low_rear", round(2000 * 9.80665, 3), "sue"), ("zero", "sue"), ("incl", "sue")]


async def test_calibration_without_a_pin_says_how_to_set_one_and_never_sets_it(tmp_path: Path) -> None:
    app = StationConsole(fake_session(tmp=tmp_path, calibration=FakeCalibration()), live=False)
    async with app.run_test(size=SIZE) as pilot:
        await pilot.press("c")
        await settle(pilot, lambda: on_screen(app, "calibration"))
        screen: Any = app.screen
        assert "station supervisor set-pin" in str(screen.query_one("#cal-pin-why").render())
        await pilot.press("tab", *"sue", "tab", *"2468", "enter", "ctrl+o")
        await settle(pilot)
        assert "set-pin" in str(screen.query_one("#cal-log").render()) and not screen.unlocked
    assert not PinStore(tmp_path).is_set  # the console never sets the PIN


async def test_three_wrong_pins_lock_the_pin_across_restarts(tmp_path: Path) -> None:
    PinStore(tmp_path).set_pin("2468")
    app = StationConsole(fake_session(tmp=tmp_path, calibration=FakeCalibration()), live=False)
    async with app.run_test(size=SIZE) as pilot:
        await pilot.press("c")
        await settle(pilot, lambda: on_screen(app, "calibration"))
        screen: Any = app.screen
        await pilot.press("tab", *"sue", "tab")
        for _ in range(3):
            await pilot.press(*"1111", "enter")
        await pilot.press(*"2468", "enter")
        await settle(pilot)
        assert not screen.unlocked and "too many wrong PINs" in str(screen.query_one("#cal-pin-why").render())
    assert PinStore(tmp_path).locked_for_s() > 0  # in the file: a restart does not clear it


# --- log review over a real log --------------------------------------------------------------
def logged_inspection(repo: LogRepository, plate: str, verdict: str, day: int) -> int:
    from station import ticket as tk

    iid = repo.create_inspection(
        "station-1",
        operator="ann",
        vehicle_id=plate,
        plate=plate,
        started_at=datetime(2026, 3, day, 9, 30, tzinfo=UTC),
    )
    data = tk.TicketData(
        station_id="station-1",
        station_name="test",
        time=datetime(2026, 3, day, 9, 45, tzinfo=UTC),
        operator="ann",
        vehicle_id=plate,
        vehicle_class="general",
        verdict=verdict,
        reason=None,
        groups=(),
        threshold_g=0.33,
        threshold_lo_g=0.31,
        threshold_hi_g=0.35,
        limit_g=0.35,
        limit_source="test",
    )
    issued = tk.issue_ticket(repo, iid, data, None)
    assert issued.seal_hash
    return iid


async def test_review_finds_a_logged_inspection_and_reprints_it(tmp_path: Path) -> None:
    repo = LogRepository.open(tmp_path / "log.sqlite")
    try:
        logged_inspection(repo, "AAA111", "PASS", 1)
        target = logged_inspection(repo, "BBB222", "FAIL", 2)
        s = fake_session(tmp=tmp_path, repo=repo)
        app = StationConsole(s, live=False)
        async with app.run_test(size=SIZE) as pilot:
            await pilot.press("l")
            await settle(pilot, lambda: on_screen(app, "review"))
            screen: Any = app.screen
            await settle(pilot, lambda: screen.query_one("#review-table").row_count == 2)
            screen.query_one("#f-plate").focus()
            await pilot.press(*"bbb 222", "enter")
            await settle(pilot, lambda: screen.query_one("#review-table").row_count == 1)
            await settle(pilot, lambda: "BBB222" in str(screen.query_one("#review-detail-text").render()))
            assert screen.selected == target
            await pilot.press("ctrl+r")
            await settle(pilot, lambda: "reprinted" in str(screen.query_one("#review-message").render()))
            printed = list((tmp_path / "tickets").glob("ticket-*.txt"))  # never printed before: prints as the original
            assert len(printed) == 1 and "BBB222" in printed[0].read_text()
            await pilot.press("ctrl+g")
            await settle(pilot, lambda: "seal check" in str(screen.query_one("#review-message").render()))
            assert "sealed records intact" in str(screen.query_one("#review-message").render())
            await pilot.press("ctrl+o")
            await settle(pilot, lambda: "exported" in str(screen.query_one("#review-message").render()))
            assert (tmp_path / "tickets" / f"inspection-{target}.json").is_file()
            screen.query_one("#f-verdict").focus()
            await pilot.press(*"bogus", "enter")
            await settle(pilot)
            assert "use one of PASS" in str(screen.query_one("#review-message").render())
        d = repo.get_inspection(target)
        assert d.tickets[-1].printed_at is not None
    finally:
        repo.close()


def test_session_result_dict_falls_back_to_not_assessed() -> None:
    s = fake_session(replace(ready_view(), state="done", verdict=Verdict.NOT_ASSESSED))
    s.inspection.not_assessed = ["trailer group not tilted"]  # type: ignore[attr-defined]
    r = s.result_dict()
    assert r == {"assessed": False, "verdict": "NOT_ASSESSED", "reason": "trailer group not tilted"}
    assert math.isclose(s.max_angle_rad, 7.5 * math.pi / 180)


async def test_the_result_at_80x24_cuts_no_text_and_draws_each_groups_tilt_plot() -> None:
    """Issue 11 items 12 and 16: the limit's source and a long rigid-body reason are wrapped, not cut, and the
    tilt plot (points and fitted lines of both passes) is drawn for each tilted group in turn (tab)."""
    from textual.app import App

    from tui.result import ResultScreen

    reason = (
        "up: curvature: the quadratic term is significant (t = 138.2) and the slope changes by +14.4% across "
        "the fit range; the body rolls on its suspension"
    )
    cg = [dict(c, rigid_body_ok=False, rigid_body_reason=reason) for c in RESULT["cg"]]
    passes = RESULT["tilt_fits"][0]["passes"]
    groups = ["tractor_rear", "trailer"]
    result = dict(RESULT, cg=cg, tilt_fits=[{"group": g, "passes": passes} for g in groups])

    class Host(App[None]):
        busy = False  # settle() waits on the console's action thread; this host has none

        def on_mount(self) -> None:
            self.push_screen(ResultScreen(result))

    app = Host()
    async with app.run_test(size=SIZE) as pilot:
        await settle(pilot, lambda: app.screen.name == "result" and app.screen.is_mounted)
        summary = str(app.screen.query_one("#result-summary").render())
        assert "Australian PBS standard" in " ".join(summary.split())
        cg_text = str(app.screen.query_one("#result-cg").render())
        assert all(len(line) <= 80 for line in cg_text.splitlines())
        assert "the body rolls on its suspension" in " ".join(cg_text.split())
        plot: Any = app.screen.query_one("#result-plot")
        for group in groups * 2:  # tab cycles through the groups
            assert plot.display
            drawn = re.sub(r"\x1b\[[0-9;]*m", "", plot.plt.build())  # plotext's canvas, as the widget shows it
            assert f"tilt fit {group}" in drawn and "up fit" in drawn and "down points" in drawn
            await pilot.press("tab")
            await pilot.pause()


async def test_a_suspension_list_shows_each_name_on_one_line_at_80_columns() -> None:
    """The dropdown was as narrow as its field: "steel-multileaf (steel)" wrapped in two (found in tmux)."""
    from textual.widgets import Select
    from textual.widgets._select import SelectOverlay

    s = fake_session(replace(ready_view(), state="entries", step="Entries"))
    app = StationConsole(s, live=False)
    async with app.run_test(size=SIZE) as pilot:
        await pilot.press("v")
        await settle(pilot, lambda: on_screen(app, "vehicle"))
        select = app.screen.query_one("#susp_tractor_rear", Select)
        select.focus()
        await pilot.press("enter")
        await settle(pilot, lambda: select.expanded)
        overlay = select.query_one(SelectOverlay)
        longest = max(len(str(option.prompt)) for option in overlay.options)
        assert overlay.region.width >= longest + 4  # its border and padding beside the longest name
        assert overlay.region.right <= SIZE[0]
