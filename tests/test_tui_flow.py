"""The console's flow (issue 11), driven by the keys an operator presses (Pilot at 80x24) over scripted
inspections (tests.test_tui_fakes): the scenario picker, Esc out of a field, entries refused beside their field,
the drive fault reset key, the locked identification, a blank new inspection and "same vehicle again", ctrl+q
that confirms and makes the deck safe, the help with the procedure, the action bar. Every wait is a predicate.
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path
from typing import Any

import pytest

from model.recording import OperatorEntries
from model.units import DEG
from station.inspection import EntriesRejected
from tests.test_tui_fakes import RESULT, ScriptedInspection, actions, fake_session, ready_view
from tests.test_tui_screens import SIZE, on_screen
from tests.test_tui_screens import settle as _settle
from tui.app import ConfirmScreen, StationConsole
from tui.scenario import DEFAULT_SCENARIO, ScenarioScreen
from tui.widgets import Panel


async def settle(pilot: Any, pred: Any = None, timeout_s: float = 60.0) -> None:
    """tests.test_tui_screens.settle with a generous deadline: a loaded host composes a screen slowly."""
    await _settle(pilot, pred, timeout_s)


async def started(pilot: Any) -> None:
    """The console is up: the Deck screen (or the scenario picker over it) is shown; keys pressed before that
    would reach the screen the console replaces."""
    app = pilot.app
    await settle(
        pilot, lambda: app.screen.is_mounted and app.screen.name in ("deck",) or isinstance(app.screen, ScenarioScreen)
    )


def text_of(app: Any, wid: str) -> str:
    return str(app.screen.query_one(wid).render())


# --- item 1: the first run offers a vehicle ---------------------------------------------------------------------
async def test_the_simulated_deck_without_a_scenario_offers_the_picker_with_a_default(tmp_path: Path) -> None:
    built: list[str | None] = []

    def rebuild(name: str | None) -> Any:
        built.append(name)
        sc = argparse.Namespace(name=name, title=f"title of {name}", truth=lambda: {})
        return fake_session(tmp=tmp_path, sim_deck=object(), scenario=sc, mover=object())

    s = fake_session(replace(ready_view(), state="idle", step="Identify"), tmp=tmp_path, sim_deck=object())
    app = StationConsole(s, live=False, rebuild=rebuild)
    async with app.run_test(size=SIZE) as pilot:
        await started(pilot)
        await settle(pilot, lambda: isinstance(app.screen, ScenarioScreen))
        ol = app.screen.query_one("#scenario-list")
        first = ol.get_option_at_index(0)  # type: ignore[attr-defined]
        assert first.id == DEFAULT_SCENARIO and "(default)" in str(first.prompt)
        await pilot.press("enter")
        await settle(pilot, lambda: app.session is not s)
        assert built == [DEFAULT_SCENARIO]
        assert app.session.scenario.name == DEFAULT_SCENARIO
        await settle(pilot, lambda: "Press v to identify" in app.message)


# --- item 3: Esc leaves a text field; letters never land in number fields ---------------------------------------
async def test_escape_leaves_the_text_field_and_the_next_letter_switches_screens() -> None:
    s = fake_session(replace(ready_view(), state="idle", step="Identify"))
    app = StationConsole(s, live=False)
    async with app.run_test(size=SIZE) as pilot:
        await started(pilot)
        await pilot.press("v")
        await settle(pilot, lambda: on_screen(app, "vehicle"))
        vehicle: Any = app.screen
        await settle(pilot, lambda: app.focused is not None and app.focused.id == "vehicle_id")
        await pilot.press(*"ABC", "escape", "d")
        await settle(pilot, lambda: on_screen(app, "deck"))
        assert vehicle.query_one("#vehicle_id").value == "ABC"
        await pilot.press("v")
        await settle(pilot, lambda: on_screen(app, "vehicle"))
        vehicle.query_one("#rating_trailer").focus()
        await pilot.press(*"9d0x0")
        assert vehicle.query_one("#rating_trailer").value == "900"


# --- item 2 (console): an entry refused by the station is marked beside its field ------------------------------
class RefusingInspection(ScriptedInspection):
    def submit_entries(self, entries: OperatorEntries) -> None:
        self.calls.append(("submit_entries", entries))
        raise EntriesRejected("trailer axle rating is missing: enter the rating per axle (kg)", "rating_trailer")


async def test_an_entry_the_station_refuses_is_shown_beside_its_field_and_the_screen_stays() -> None:
    s = fake_session(replace(ready_view(), state="entries", step="Entries"))
    s.inspection = RefusingInspection(replace(ready_view(), state="entries", step="Entries"))
    app = StationConsole(s, live=False)
    async with app.run_test(size=SIZE) as pilot:
        await started(pilot)
        # at the entries step the console shows the Vehicle screen itself, the focus on the first tyre
        await settle(pilot, lambda: on_screen(app, "vehicle"))
        await settle(pilot, lambda: app.focused is not None and app.focused.id == "tyre_front")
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
        await settle(pilot, lambda: "rating is missing" in text_of(app, "#rating_trailer-why"))
        assert app.screen.name == "vehicle"
        assert "measurements are kept" in app.message
        assert app.focused is not None and app.focused.id == "rating_trailer"


# --- item 4: the drive fault reset key ---------------------------------------------------------------------------
async def test_f11_resets_a_drive_fault_and_the_action_bar_shows_it() -> None:
    view = replace(
        ready_view(),
        state="tripped",
        step="FAULT",
        fault="drive fault: the jack drive reports a fault; reset the drive fault at the cabinet, then acknowledge",
        actions=actions({"acknowledge_fault": None, "abort": None, "reset_drive_fault": None}),
        drive_state="fault",
    )
    s = fake_session(view)
    app = StationConsole(s, live=False)
    async with app.run_test(size=SIZE) as pilot:
        await started(pilot)
        await settle(pilot)
        bar = app.screen.query_one("#deck-actions", Panel).text
        assert "F11 Reset" in bar and "F9 Ack" in bar and len(bar) <= 80
        instruction = app.screen.query_one("#deck-instruction", Panel)
        assert "F11 resets the drive" in instruction.text and instruction.size.height == 3
        await pilot.press("f11")
        await settle(pilot, lambda: ("reset_drive_fault",) in s.inspection.calls)  # type: ignore[attr-defined]


async def test_recovery_shows_f10_in_the_action_bar() -> None:
    view = replace(
        ready_view(),
        state="recovery",
        step="Recovery",
        instruction="The deck is not level: check that nobody is near the deck, then confirm lowering",
        actions=actions({"confirm_lowering": None}),
    )
    app = StationConsole(fake_session(view), live=False)
    async with app.run_test(size=SIZE) as pilot:
        await started(pilot)
        await settle(pilot)
        bar = app.screen.query_one("#deck-actions", Panel).text
        assert "F10 Lower-OK" in bar and "F2" not in bar  # only this step's keys: the bar fits 80 columns


# --- item 10: the vehicle id is locked after the start -------------------------------------------------------
async def test_the_identification_is_locked_once_the_inspection_has_started() -> None:
    app = StationConsole(fake_session(ready_view()), live=False)  # state "ready": started
    async with app.run_test(size=SIZE) as pilot:
        await started(pilot)
        await pilot.press("v")
        await settle(pilot, lambda: on_screen(app, "vehicle"))
        app.refresh_view()
        screen: Any = app.screen
        await settle(pilot, lambda: screen.query_one("#vehicle_id").disabled)
        assert "locked" in text_of(app, "#vehicle_id-why")
        assert "vehicle ABC123" in text_of(app, "#vehicle-status")


# --- item 9: a new inspection starts blank; "same vehicle again" copies on purpose ---------------------------
async def test_n_starts_blank_and_a_keeps_the_same_vehicle() -> None:
    done = replace(ready_view(), state="done", step="Done", verdict="PASS")
    s = fake_session(done, result=RESULT)
    app = StationConsole(s, live=False)
    async with app.run_test(size=SIZE) as pilot:
        await started(pilot)
        await pilot.press("v")
        await settle(pilot, lambda: on_screen(app, "vehicle"))
        screen: Any = app.screen
        await settle(pilot, lambda: app.focused is not None and app.focused.id == "vehicle_id")
        await pilot.press(*"OLD111", "tab", "tab", *"ann", "escape", "r")
        await settle(pilot, lambda: on_screen(app, "result"))
        await pilot.press("a")
        await settle(pilot, lambda: on_screen(app, "vehicle"))
        assert screen.query_one("#vehicle_id").value == "OLD111"
        await pilot.press("escape", "r")
        await settle(pilot, lambda: on_screen(app, "result"))
        await pilot.press("n")
        await settle(pilot, lambda: on_screen(app, "vehicle"))
        assert screen.query_one("#vehicle_id").value == "" and screen.query_one("#operator").value == ""
        assert screen.query_one("#vehicle_class").value == "general"


# --- item 11: ctrl+q mid-inspection confirms, then aborts and leaves the deck safe ------------------------------
class AbortingInspection(ScriptedInspection):
    def abort(self, reason: str) -> None:
        self.calls.append(("abort", reason))
        self.view = replace(self.view, state="aborted", step="Aborted")


async def test_ctrl_q_mid_inspection_asks_first_then_aborts_and_quits() -> None:
    s = fake_session()
    s.inspection = AbortingInspection(replace(ready_view(), state="tilting", step="Tilting"))
    app = StationConsole(s, live=False)
    async with app.run_test(size=SIZE) as pilot:
        await started(pilot)
        await pilot.press("ctrl+q")
        await settle(pilot, lambda: isinstance(app.screen, ConfirmScreen))
        assert "Quit?" in text_of(app, "Label")
        await pilot.press("n")
        await settle(pilot, lambda: not isinstance(app.screen, ConfirmScreen))
        assert s.inspection.calls == []  # type: ignore[attr-defined]
        await pilot.press("ctrl+q")
        await settle(pilot, lambda: isinstance(app.screen, ConfirmScreen))
        await pilot.press("y")
        await settle(pilot, lambda: bool(s.inspection.calls), 10.0)  # type: ignore[attr-defined]
    assert s.inspection.calls == [("abort", "console closed by the operator")]  # type: ignore[attr-defined]
    assert app.return_code in (None, 0)


async def test_ctrl_q_with_no_inspection_quits_at_once() -> None:
    idle = replace(ready_view(), state="tripped", step="FAULT", vehicle_id="", fault="e-stop: e-stop from console key")
    app = StationConsole(fake_session(idle), live=False)  # a trip with no inspection: nothing to confirm
    async with app.run_test(size=SIZE) as pilot:
        await started(pilot)
        await pilot.press("ctrl+q")
        await settle(pilot, lambda: not app.is_running, 10.0)


async def test_ctrl_q_with_the_deck_found_tilted_asks_before_leaving_it_tilted() -> None:
    """Recovery (the deck found tilted at start-up) with no inspection: a quit would leave the deck tilted, so the
    operator is asked, told how to lower it, and "no" keeps the console."""
    tilted = replace(
        ready_view(),
        state="recovery",
        step="Recovery",
        vehicle_id="",
        angle_rad=3.4 * DEG,
        actions=actions({"confirm_lowering": None}),
    )
    app = StationConsole(fake_session(tilted), live=False)
    async with app.run_test(size=SIZE) as pilot:
        await started(pilot)
        await pilot.press("ctrl+q")
        await settle(pilot, lambda: isinstance(app.screen, ConfirmScreen))
        question = text_of(app, "Label")
        assert "3.4 deg" in question and "F10" in question and "leave it" in question
        await pilot.press("n")
        await settle(pilot, lambda: not isinstance(app.screen, ConfirmScreen))
        assert app.is_running
        await pilot.press("ctrl+q")
        await settle(pilot, lambda: isinstance(app.screen, ConfirmScreen))
        await pilot.press("y")
        await settle(pilot, lambda: not app.is_running, 10.0)


# --- item 19: F1 help has the procedure and says how to close it --------------------------------------------
async def test_help_gives_the_procedure_step_by_step_and_how_to_close_it() -> None:
    app = StationConsole(fake_session(), live=False)
    async with app.run_test(size=SIZE) as pilot:
        await started(pilot)
        await pilot.press("f1")
        await settle(pilot, lambda: app.screen.__class__.__name__ == "HelpScreen")
        text = text_of(app, "#help-text")
        assert text.splitlines()[0].endswith("(Esc, F1 or q closes this help (up/down scroll).)")
        for step in ("1. v  Vehicle screen", "F2 weighs", "F3 tilts", "ctrl+s submits", "F11", "F10"):
            assert step in text, step
        await pilot.press("q")
        await settle(pilot, lambda: on_screen(app, "deck"))


# --- item 12: stale messages are cleared by a new step ------------------------------------------------------
async def test_a_message_is_cleared_when_the_step_changes() -> None:
    s = fake_session()
    app = StationConsole(s, live=False)
    async with app.run_test(size=SIZE) as pilot:
        await started(pilot)
        await settle(pilot)
        app.refresh_view()
        app.set_message("! weigh: the vehicle is not at standstill")
        app._message_t -= 1.0  # given a second ago (one just given, e.g. "E-STOP sent", outlives the step)
        s.inspection.view = replace(ready_view(), state="weighed", step="Weighed")  # type: ignore[attr-defined]
        app.refresh_view()
        await settle(pilot)
        assert app.message == ""
        assert "standstill" not in app.screen.query_one("#deck-reasons", Panel).text


# --- item 16: the result in words --------------------------------------------------------------------------------
def test_the_result_says_the_verdict_in_words_and_what_the_cg_columns_mean() -> None:
    from tui.result import render_cg, render_summary

    fail = dict(RESULT, interval_g=[0.290, 0.314], threshold_g=0.302)
    assert "upper 95% bound 0.314 g is below the limit 0.35 g: FAIL" in render_summary(fail)
    passing = dict(RESULT, verdict="PASS", interval_g=[0.361, 0.387])
    assert "lower 95% bound 0.361 g reaches the limit 0.35 g: PASS" in render_summary(passing)
    refer = dict(RESULT, verdict="REFER", interval_g=[0.340, 0.362])
    assert "holds the limit 0.35 g: REFER to a tilt-table test" in render_summary(refer)
    cg = render_cg(RESULT)
    assert "+-se: its standard error" in cg and "rigid body" in cg and "NO: the load transfer was not straight" in cg


# --- item 18: training: data sheet, active faults, debrief, scenario chosen inside --------------------------------
async def test_training_shows_the_data_sheet_active_faults_and_the_debrief(tmp_path: Path) -> None:
    from model.recording import OperatorEntries as Entries

    entries = Entries(
        tyres={"front": "295/75R22.5", "tractor_rear": "295/75R22.5", "trailer": "295/75R22.5"},
        suspensions={"tractor_rear": "neway-air", "trailer": "4-spring"},
        axle_rating_kg={"tractor_rear": 9071.85, "trailer": 9071.85},
        front_axle_capacity_kg=5443.0,
    )
    truth = {
        "group_loads_kg": {"front": 5220.0, "tractor_rear": 15400.0, "trailer": 15400.0},
        "axles": {},
        "vehicle": {"ZS3": 1.95},
        "expected_verdict": "PASS",
    }
    sc = argparse.Namespace(
        name="loaded_dry_van", title="Loaded van", entries=entries, truth=lambda: truth, true_threshold_g=lambda: 0.38
    )
    fault = argparse.Namespace(kind=argparse.Namespace(value="drive_fault"), target="drive", active_at=lambda t: True)
    deck = argparse.Namespace(faults=argparse.Namespace(t_s=1.0, all=lambda: [fault]))
    done = replace(ready_view(), state="done", step="Done", verdict="PASS")
    s = fake_session(done, tmp=tmp_path, sim_deck=deck, scenario=sc, result=RESULT)
    app = StationConsole(s, live=False, rebuild=lambda name: s)
    async with app.run_test(size=SIZE) as pilot:
        await started(pilot)
        await pilot.press("t")
        await settle(pilot, lambda: on_screen(app, "training"))
        app.refresh_view()
        await settle(pilot, lambda: "true 0.380" in text_of(app, "#training-compare"))
        sheet = text_of(app, "#training-sheet")
        assert "tractor 295/75R22.5 rated 9072 kg" in sheet and "front   295/75R22.5 capacity 5443 kg" in sheet
        assert "neway-air, spacing typical" in sheet and "4-spring, spacing typical" in sheet
        assert text_of(app, "#training-active") == "active faults: drive_fault@drive"
        debrief = text_of(app, "#training-compare")
        assert "threshold g: trainee 0.331, true 0.380" in debrief and "trailer CG m: model -, true 1.95" in debrief
        assert "verdict: trainee PASS, expected PASS" in debrief
        await pilot.press("o")
        await settle(pilot, lambda: isinstance(app.screen, ScenarioScreen))


@pytest.mark.parametrize("name", ["test1", "tanker", "lifts_below_max"])
def test_the_training_data_sheet_holds_every_entry_whole_in_its_column_at_80_columns(name: str) -> None:
    """The trainee copies the sheet: a value cut at the column's edge (the trailer's spring spacing, a rating)
    is a wrong entry (found in tmux at 80x24)."""
    from sim.scenarios import load_scenario
    from tui.training import SHEET_WIDTH, data_sheet

    sc = load_scenario(name)
    sheet = data_sheet(sc)
    assert all(len(line) <= SHEET_WIDTH for line in sheet.splitlines())
    e = sc.entries
    for value in [*e.tyres.values(), *e.suspensions.values()]:
        assert value in sheet
    for m in e.spring_spacing_m.values():
        assert f"spacing {m:g} m" in sheet
    for kg in [*e.axle_rating_kg.values(), e.front_axle_capacity_kg]:
        assert f"{kg:.0f} kg" in sheet
