"""The operator console: a Textual app over a ConsoleSession (tui.session).

The screen refreshes from ``inspection.snapshot()`` at 10-20 Hz (set_interval); operator actions run one
after another on a single worker thread (they may touch the database or wait for the printer), and the
e-stop runs on its own thread at once, so neither the acquisition nor the screen ever waits for the other.
``make_app(config, sim=..., db=...)`` builds the session and the app; the app closes the session on exit.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable, Mapping
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from typing import Any

from textual.app import App, ComposeResult, ScreenStackError
from textual.binding import Binding
from textual.containers import Vertical
from textual.screen import ModalScreen
from textual.widgets import Input, Label, Select, Static

from model.recording import OperatorEntries

from .calibration import CalibrationScreen
from .deck import DeckScreen
from .help import HelpScreen
from .keys import ACTION_HELP, ACTION_KEYS, ESTOP_KEY, SCREEN_KEYS
from .result import ResultScreen
from .review import ReviewScreen
from .scenario import EMPTY_DECK, ScenarioScreen, scenario_choices
from .session import ConsoleSession, build_session
from .training import TrainingScreen
from .vehicle import REAR_GROUPS, VehicleScreen
from .widgets import RunLater, post_call

log = logging.getLogger(__name__)

MESSAGE_HOLD_S = 8.0  # an operator message stays this long on the deck screen (wall s)


class ReasonScreen(ModalScreen[str | None]):
    """Asks for the reason of a skip or an abort; Enter accepts, Esc cancels."""

    BINDINGS = [Binding("escape", "cancel", "cancel")]

    def __init__(self, question: str) -> None:
        super().__init__()
        self.question = question

    def compose(self) -> ComposeResult:
        with Vertical(id="reason-box"):
            yield Label(self.question)
            yield Input(id="reason-input", placeholder="reason (required)")
            yield Static("Enter: accept   Esc: cancel", id="reason-why")

    def on_input_submitted(self, event: Input.Submitted) -> None:
        if not event.value.strip():
            self.query_one("#reason-why", Static).update("! a reason is required (Esc cancels)")
            return
        self.dismiss(event.value.strip())

    def action_cancel(self) -> None:
        self.dismiss(None)


class ConfirmScreen(ModalScreen[bool]):
    """A yes/no question: y or Enter confirms, n or Esc cancels."""

    BINDINGS = [
        Binding("y,enter", "answer(True)", "yes"),
        Binding("n,escape", "answer(False)", "no"),
    ]

    def __init__(self, question: str) -> None:
        super().__init__()
        self.question = question

    def compose(self) -> ComposeResult:
        with Vertical(id="reason-box"):
            yield Label(self.question)
            yield Static("y or Enter: yes   n or Esc: no", id="confirm-why")

    def action_answer(self, yes: bool) -> None:
        self.dismiss(yes)


QUIT_SAFE_STATES = ("idle", "done", "aborted")
# states a quit waits out: the deck is moving (the abort lowers it) or the ticket is being written
QUIT_WAIT_STATES = ("aborting", "tilting", "holding", "lowering", "recovery lowering", "analysing", "ticket")
QUIT_LEVEL_RAD = math.radians(0.2)  # a deck further off level than this is asked about before a quit
QUIT_WAIT_S = 120.0  # wall s: how long a quit waits for a tilted deck to come down before disabling the drive


class StationConsole(App[None]):
    """The tilt-deck console. ``live=False`` draws once and never refreshes (frozen snapshot tests)."""

    CSS_PATH = "styles.tcss"
    ENABLE_COMMAND_PALETTE = False
    TITLE = "tilt-deck station"
    BINDINGS = [
        Binding(ESTOP_KEY, "estop", "E-STOP", priority=True),
        Binding("ctrl+q", "request_quit", "quit", priority=True),
        Binding("escape", "leave_field", "leave the text field", show=False),
        Binding("f1", "help", "help"),
        *(Binding(key, f"step('{name}')", ACTION_HELP[name], show=False) for name, key in ACTION_KEYS.items()),
        *(Binding(k, f"show('{name}')", text, show=False) for k, (name, text) in SCREEN_KEYS.items()),
    ]

    def __init__(
        self,
        session: ConsoleSession,
        *,
        refresh_hz: float = 15.0,
        live: bool = True,
        owns_session: bool = False,
        catalogs: tuple[Any, Any] | None = None,
        rebuild: Callable[[str | None], ConsoleSession] | None = None,
    ) -> None:
        """``rebuild(scenario)``: a new session on the simulated deck with that scenario (None: empty deck);
        the console offers the scenario picker when it has one."""
        super().__init__()
        if not 1.0 <= refresh_hz <= 30.0:
            raise ValueError(f"refresh rate {refresh_hz} Hz is outside 1..30 Hz")
        self.session = session
        self.refresh_hz = refresh_hz
        self.live = live
        self.owns_session = owns_session
        self._catalogs = catalogs
        self._executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix="console-action")
        self._pending = 0
        self._pending_lock = threading.Lock()
        self.message = ""
        self._message_t = 0.0
        self.refreshes = 0  # redraws done (the benchmark reads it)
        self._last_state = ""
        self._shown_result_for: object = None
        self.rebuild = rebuild
        self.switching = False  # a new session is being built: nothing to draw from
        self.quitting = False

    # --- set-up ----------------------------------------------------------------------------
    def on_mount(self) -> None:
        s = self.session
        tyres, susp = self._catalogs or _load_catalogs()
        suspensions = {g: [(f"{e.id} ({e.kind})", e.id) for e in susp.for_position(g)] for g in REAR_GROUPS}
        self.install_screen(DeckScreen(s.max_angle_rad, s.strip_switches), name="deck")
        self.install_screen(
            VehicleScreen(s.vehicle_classes, tyres.codes, suspensions, _tyre_lookup(tyres)), name="vehicle"
        )
        self.install_screen(ResultScreen(), name="result")
        self.install_screen(ReviewScreen(s.repo, s.ticket_dir), name="review")
        self.install_screen(CalibrationScreen(s), name="calibration")
        self.install_screen(TrainingScreen(s), name="training")
        self.push_screen("deck")
        self.call_after_refresh(self.refresh_view)
        if self.live:
            self.set_interval(1.0 / self.refresh_hz, self.refresh_view)
        if s.is_sim and s.scenario is None and self.rebuild is not None:
            self.call_after_refresh(self.action_pick_scenario)

    # --- the simulated vehicle (scenario) ------------------------------------------------------
    def action_pick_scenario(self) -> None:
        """The scenario picker (simulated deck); refused while an inspection is under way."""
        if self.rebuild is None or not self.session.is_sim:
            self.set_message("! the scenario is chosen on the simulated deck only (station console --sim)")
            return
        state = self.session.inspection.snapshot().state
        if state not in QUIT_SAFE_STATES:
            self.set_message(f"! finish or abort the inspection first (now: {state}), then choose a scenario")
            return
        choices = scenario_choices()
        if not choices:
            self.set_message("! no scenarios in this build (config/scenarios)")
            return
        current = getattr(self.session.scenario, "name", None)
        self.push_screen(ScenarioScreen(choices, current), self._scenario_chosen)

    def _scenario_chosen(self, name: str | None) -> None:
        if name is None:
            self.set_message("deck kept as it is" + ("" if self.session.mover else ": no vehicle (F1 help)"))
            return
        scenario = None if name == EMPTY_DECK else name
        self.switching = True
        self.set_message(f"loading {'the empty deck' if scenario is None else 'scenario ' + scenario}...")
        rebuild = self.rebuild
        assert rebuild is not None
        old = self.session

        def job() -> None:
            old.close()
            try:
                new = rebuild(scenario)
            except Exception as exc:  # noqa: BLE001 - shown; the console must not die
                log.exception("rebuilding the session for scenario %s", scenario)
                msg = getattr(exc, "user_message", None) or f"{type(exc).__name__}: {exc}"
                post_call(self, self._session_failed, f"! scenario {scenario}: {msg}")
                return
            post_call(self, self.replace_session, new)

        threading.Thread(target=job, name="console-scenario", daemon=True).start()

    def _session_failed(self, message: str) -> None:
        self.set_message(message + ": restart the console")

    def replace_session(self, new: ConsoleSession) -> None:
        """Use ``new`` from now on (the old one is closed): every screen that holds the session follows."""
        self.session = new
        self.owns_session = True
        for name in ("calibration", "training"):
            scr = self.get_screen(name)
            scr.session = new  # type: ignore[attr-defined]
            if hasattr(scr, "session_changed"):
                scr.session_changed()
        review = self.get_screen("review", ReviewScreen)
        review.repo, review.ticket_dir = new.repo, new.ticket_dir
        self._last_state = ""
        self.switching = False
        sc = new.scenario
        if sc is not None:
            self.set_message(f"scenario {sc.name}: {sc.title}. Press v to identify the vehicle"[:200])
        else:
            self.set_message("empty deck: no vehicle (calibration); t then o chooses a scenario")
        self.refresh_view()

    # --- keys that work everywhere ----------------------------------------------------------
    def action_leave_field(self) -> None:
        """Esc: leave the text field (letters switch screens again)."""
        focused = self.focused
        if isinstance(focused, (Input, Select)) or (
            focused is not None and focused.parent is not None and isinstance(focused.parent, Select)
        ):
            self.screen.set_focus(None)
            self.set_message("left the field: letters switch screens (v d r l c t), Tab enters the fields")

    def action_request_quit(self) -> None:
        """ctrl+q: quit at once when no inspection is under way; otherwise confirm, then leave the deck safe."""
        if self.quitting:
            return
        if isinstance(self.screen, ConfirmScreen):
            return
        try:
            view = self.session.inspection.snapshot()
        except Exception:  # noqa: BLE001 - no state to protect
            self.exit()
            return
        under_way = bool(view.vehicle_id) and view.state not in ("done", "aborted")
        tilted = not abs(view.angle_rad) <= QUIT_LEVEL_RAD or view.state == "recovery"  # nan: not known level
        if not under_way and view.state not in QUIT_WAIT_STATES and tilted:
            # no inspection to abort, but the deck is not known level: leaving it so is the operator's call
            question = (
                f"The deck stands at {math.degrees(view.angle_rad):.1f} deg ({view.state}). Quit and leave it "
                f"there, the drive disabled and the brake holding? No: stay, and lower it with "
                f"{ACTION_KEYS['confirm_lowering'].upper()} (after acknowledging a fault) once the deck is clear."
            )
            self.push_screen(ConfirmScreen(question), self._quit_tilted_answered)
            return
        if not under_way and view.state not in QUIT_WAIT_STATES:
            self.exit()  # no inspection, nothing moving: the session close leaves the drive disabled
            return
        what = f"vehicle {view.vehicle_id}" if view.vehicle_id else "the deck"
        question = (
            f"An inspection of {what} is under way ({view.state}). Quit? It is aborted and the deck "
            "is lowered and left with the drive disabled."
        )
        self.push_screen(ConfirmScreen(question), self._quit_answered)

    def _quit_tilted_answered(self, yes: bool | None) -> None:
        if not yes:
            self.set_message("not quitting: lower the deck first (the header says how)")
            return
        log.warning("console quit with the deck not level (operator confirmed)")
        self.exit()

    def _quit_answered(self, yes: bool | None) -> None:
        if not yes:
            self.set_message("not quitting: the inspection goes on")
            return
        self.quitting = True
        self.set_message("quitting: aborting the inspection and lowering the deck (F12 stops at once)")
        insp = self.session.inspection

        def job() -> None:
            try:
                make_deck_safe(insp, QUIT_WAIT_S)
            except Exception:  # noqa: BLE001 - quitting goes on; the drive is disabled by the session close
                log.exception("making the deck safe before quitting")
            post_call(self, self.exit)

        threading.Thread(target=job, name="console-quit", daemon=True).start()

    def on_run_later(self, message: RunLater) -> None:
        message.fn(*message.args)

    def on_unmount(self) -> None:
        # an action still running (a slow printer) finishes on its own thread; its result is dropped
        self._executor.shutdown(wait=False, cancel_futures=True)
        if self.owns_session:
            self.session.close()

    # --- the refresh ----------------------------------------------------------------------
    def refresh_view(self) -> None:
        """Redraw the current screen from one snapshot; follow the inspection to the next screen it needs."""
        if self.switching:
            return
        try:
            self.screen  # noqa: B018 - raises while the console starts or shuts down (no screen yet / any more)
        except ScreenStackError:
            return
        try:
            view = self.session.inspection.snapshot()
        except Exception as exc:  # noqa: BLE001 - the screen must keep running
            if self.switching:
                return
            log.exception("snapshot failed")
            self.set_message(f"! station state unavailable: {exc}")
            return
        self.refreshes += 1
        if self.message and time.monotonic() - self._message_t > MESSAGE_HOLD_S:
            self.message = ""
        if self._last_state and view.state != self._last_state and time.monotonic() - self._message_t > 0.5:
            # a message is about the step it was given in: a new step clears it (unless it was just given)
            self.message = ""
            setter = getattr(self.screen, "set_message", None)
            if callable(setter) and self.screen.is_mounted and isinstance(self.screen, VehicleScreen):
                setter("")
        screen = self.screen
        try:
            if not screen.is_mounted:  # switched to, not composed yet: the next refresh draws it
                pass
            elif isinstance(screen, DeckScreen):
                station = self.session.station_name or self.session.station_id
                screen.show(view, station, self.message, getattr(self.session, "sync_status", lambda: None)())
            elif isinstance(screen, TrainingScreen):
                screen.show(view)
            elif isinstance(screen, VehicleScreen):
                screen.show_state(view)
        except Exception:  # noqa: BLE001 - a drawing error must never end the console (the deck keeps running)
            log.exception("refreshing the %s screen failed", screen.name)
        if view.state != self._last_state:
            self._on_state(view)
            self._last_state = view.state

    def _on_state(self, view: Any) -> None:
        if view.state == "entries" and isinstance(self.screen, DeckScreen):
            self.set_message("all groups measured: enter the tyres and suspensions (Vehicle screen)")
            self.switch_to("vehicle")
        elif view.state == "done" and self._shown_result_for != view.inspection_id:
            self.show_result()

    def set_message(self, text: str) -> None:
        self.message = text
        self._message_t = time.monotonic()
        screen = self.screen
        setter = getattr(screen, "set_message", None)
        if callable(setter) and (screen.is_mounted or isinstance(screen, ResultScreen)):
            setter(text)

    # --- screens ----------------------------------------------------------------------------
    def switch_to(self, name: str) -> None:
        if self.screen.name != name and not isinstance(self.screen, ModalScreen):
            self.switch_screen(name)
            self.call_after_refresh(self.refresh_view)

    def action_show(self, name: str) -> None:
        if name == "result":
            self.get_screen("result", ResultScreen).set_result(self.session.result_dict())
        self.switch_to(name)

    def action_help(self) -> None:
        screen = self.screen
        keys = screen.help_keys() if hasattr(screen, "help_keys") else []
        self.push_screen(HelpScreen(getattr(screen, "HELP_TITLE", "console"), keys))

    def show_result(self) -> None:
        view = self.session.inspection.snapshot()
        self._shown_result_for = view.inspection_id
        self.get_screen("result", ResultScreen).set_result(self.session.result_dict())
        self.switch_to("result")
        ticket = view.ticket_path
        self.set_message(f"ticket: {ticket}" if ticket else "no ticket was printed (see the events)")

    # --- operator actions ---------------------------------------------------------------------
    @property
    def busy(self) -> bool:
        """True while an operator action is still running on the action thread."""
        return self._pending > 0

    def submit_action(
        self,
        label: str,
        fn: Callable[..., Any],
        *args: Any,
        then: Callable[[], None] | None = None,
        on_error: Callable[[BaseException], None] | None = None,
    ) -> Future[Any]:
        """Run ``fn(*args)`` on the action thread; errors come back as the operator message (and to
        ``on_error`` on the app's thread)."""
        with self._pending_lock:
            self._pending += 1

        def job() -> None:
            try:
                fn(*args)
            except Exception as exc:  # noqa: BLE001 - every failure is shown, none is lost
                msg = getattr(exc, "user_message", None)
                if msg is None:
                    log.exception("console action %s failed", label)
                    msg = f"{type(exc).__name__}: {exc}"
                post_call(self, self.set_message, f"! {label}: {msg}")
                if on_error is not None:
                    post_call(self, on_error, exc)
            else:
                if then is not None:
                    post_call(self, then)
            finally:
                with self._pending_lock:
                    self._pending -= 1

        return self._executor.submit(job)

    def action_step(self, name: str) -> None:
        insp = self.session.inspection
        if name in ("skip_group", "abort"):
            question = "Why is this group skipped?" if name == "skip_group" else "Why is the inspection aborted?"

            def answered(reason: str | None) -> None:
                if reason:
                    self.submit_action(name.replace("_", " "), getattr(insp, name), reason)

            self.push_screen(ReasonScreen(question), answered)
            return
        self.submit_action(name.replace("_", " "), getattr(insp, name))

    def action_estop(self) -> None:
        """E-stop: sent at once on its own thread (never queued behind another action)."""

        def stop() -> None:
            try:
                self.session.inspection.estop("console key")
            except Exception as exc:  # noqa: BLE001
                log.exception("e-stop failed")
                post_call(self, self.set_message, f"! E-STOP FAILED: {exc}: use the hard e-stop button")

        threading.Thread(target=stop, name="console-estop", daemon=True).start()
        self.set_message("E-STOP sent: the deck stops; acknowledge with F9 when safe")

    def start_inspection(
        self, vehicle_id: str, vehicle_class: str, operator: str, vehicle: Mapping[str, str] | None = None
    ) -> None:
        self._shown_result_for = None
        insp = self.session.inspection

        def start() -> None:
            insp.start(vehicle_id, vehicle_class, operator, vehicle=dict(vehicle or {}))

        self.submit_action("start", start, then=lambda: self.switch_to("deck"))

    def submit_entries(self, entries: OperatorEntries) -> None:
        def refused(exc: BaseException) -> None:
            # an entry the analysis cannot use: shown beside its field; the measurements are kept
            fid = getattr(exc, "field", None)
            screen = self.get_screen("vehicle", VehicleScreen)
            msg = str(getattr(exc, "user_message", exc))
            if fid and screen.is_mounted:
                screen.show_errors({fid: msg})
            if self.screen.name != "vehicle":
                self.switch_to("vehicle")

        self.submit_action(
            "entries", self.session.inspection.submit_entries, entries, then=self.show_result, on_error=refused
        )

    def action_print_ticket(self) -> None:
        view = self.session.inspection.snapshot()
        iid = view.inspection_id
        if iid is None or self.session.repo is None:
            self.set_message("! no logged inspection to print")
            return

        def job() -> None:
            from station import ticket as tk

            printer = self.session.printer or tk.FileBackend(self.session.ticket_dir or Path("tickets"))
            out = tk.reprint(self.session.repo, iid, printer)
            text = f"ticket printed: {out.message}" if out.ok else f"! ticket not printed: {out.message}"
            post_call(self, self.set_message, text)

        self.submit_action("print ticket", job)

    def action_save_record(self) -> None:
        view = self.session.inspection.snapshot()
        iid = view.inspection_id
        if iid is None or self.session.repo is None:
            self.set_message("! no logged inspection to save")
            return

        def job() -> None:
            import json

            rec = self.session.repo.export_recording(iid)
            folder = self.session.ticket_dir or Path(".")
            folder.mkdir(parents=True, exist_ok=True)
            path = folder / f"inspection-{iid}.json"
            path.write_text(json.dumps(rec.to_json_dict(), indent=1), encoding="utf-8")
            post_call(self, self.set_message, f"recording saved to {path}")

        self.submit_action("save", job)

    def action_new_inspection(self, keep: bool = False) -> None:
        """A new inspection: the Vehicle screen blank (``keep``: the same vehicle again, entries copied)."""
        screen = self.get_screen("vehicle", VehicleScreen)
        if screen.is_mounted:
            screen.clear_form(keep)
        self.switch_to("vehicle")

    def action_same_vehicle(self) -> None:
        self.action_new_inspection(keep=True)

    # --- training (simulated deck) ------------------------------------------------------------
    def _next_group_index(self) -> int:
        view = self.session.inspection.snapshot()
        names = [g.name for g in view.groups]
        if view.group in names and view.state not in ("weighed", "tilted"):
            return names.index(view.group)
        if view.group in names:
            return names.index(view.group) + 1
        return 0

    def action_sim_next_group(self) -> None:
        self.set_message(self.session.drive_to_group(self._next_group_index()))

    def action_sim_forward(self) -> None:
        self.set_message(self.session.drive_forward())

    def action_sim_stop(self) -> None:
        self.set_message(self.session.stop_vehicle())


def make_deck_safe(insp: Any, timeout_s: float) -> None:
    """Abort a running inspection and wait (host time, polling) until the deck is level with the drive off.

    A latched trip is aborted where the deck stands (the reaction already made it safe); a tilted deck is lowered
    by the abort. If it does not come down within ``timeout_s`` the drive is stopped and disabled (brake holds)."""
    view = insp.snapshot()
    if view.state not in QUIT_SAFE_STATES:
        try:
            insp.abort("console closed by the operator")
        except Exception as exc:  # noqa: BLE001 - fall back to the stop below
            log.warning("abort on quit refused: %s", getattr(exc, "user_message", exc))
    end = time.monotonic() + timeout_s
    while insp.snapshot().state in QUIT_WAIT_STATES and time.monotonic() < end:
        time.sleep(0.05)
    if insp.snapshot().state in QUIT_WAIT_STATES:
        insp.estop("console quit: the deck did not come down in time")


def _load_catalogs() -> tuple[Any, Any]:
    from model.suspensions import default_suspension_catalog
    from model.tyres import default_tyre_catalog

    return default_tyre_catalog(), default_suspension_catalog()


def _tyre_lookup(catalog: Any) -> Callable[[str], Any]:
    from model.tyres import lookup_tyre

    return lambda code: lookup_tyre(code, catalog)


def make_app(
    config: str | Path | None = None,
    *,
    sim: bool | None = None,
    db: str | None = None,
    scenario: str | None = None,
    time_scale: float | None = None,
    ticket_dir: str | Path | None = None,
    data_dir: str | Path | None = None,
    refresh_hz: float = 15.0,
    office: str | None = None,
) -> StationConsole:
    """Build the station session (devices open) and the console over it; the console closes it on exit."""

    def build(name: str | None) -> ConsoleSession:
        return build_session(
            config,
            sim=sim,
            db=db,
            scenario=name,
            time_scale=time_scale,
            ticket_dir=ticket_dir,
            data_dir=data_dir,
            office=office,
        )

    session = build(scenario)
    try:
        rebuild = build if session.is_sim else None
        return StationConsole(session, refresh_hz=refresh_hz, owns_session=True, rebuild=rebuild)
    except BaseException:
        session.close()
        raise
