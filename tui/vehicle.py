"""The Vehicle screen: identification, class, and the operator entries the analysis needs.

Every field says its unit and why it matters; errors appear beside the field. ``check_identity`` and
``check_entries`` are the pure validators (tested on their own): they return the values and a dict of
field id -> message.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from textual.app import ComposeResult
from textual.binding import Binding
from textual.containers import Horizontal, VerticalScroll
from textual.screen import Screen
from textual.suggester import SuggestFromList
from textual.widgets import Input, Label, Select, Static

from model.entry_ranges import (
    AXLE_RATING_KG,
    FRONT_AXLE_CAPACITY_KG,
    LEAF_COUNT,
    LEAF_LENGTH_M,
    LEAF_THICKNESS_M,
    LEAF_WIDTH_M,
    SPRING_SPACING_M,
    EntryRange,
)
from model.recording import OperatorEntries

TYRE_GROUPS = ("front", "tractor_rear", "trailer")
REAR_GROUPS = ("tractor_rear", "trailer")
UNKNOWN_SUSPENSION = "unknown"
GROUP_TEXT = {"front": "front axle", "tractor_rear": "tractor rear", "trailer": "trailer"}
SHORT = {"front": "front", "tractor_rear": "tractor", "trailer": "trailer"}


@dataclass(frozen=True)
class FieldSpec:
    """One entry field: id, label (with unit) and why it matters (shown beside it until there is an error)."""

    id: str
    label: str
    why: str
    placeholder: str = ""


IDENTITY_FIELDS = (
    FieldSpec("vehicle_id", "Tractor plate", "plate or permit: ticket, log", "e.g. ABC123"),
    FieldSpec("vehicle_class", "Vehicle class", "sets the threshold", "general"),
    FieldSpec("operator", "Operator", "name or badge: on the ticket", ""),
    FieldSpec("trailer_plate", "Trailer plate", "optional: ticket, log", "e.g. T4567"),
    FieldSpec("units", "Unit numbers", "optional: tractor,trailer", "e.g. 412,T88"),
)


def normalise_plate(text: str) -> str:
    """A plate as the log keeps it: capitals, no spaces ('ab 123 c' -> 'AB123C')."""
    return "".join(text.split()).upper()


def vehicle_details(values: Mapping[str, str]) -> dict[str, str]:
    """The plates (normalised) and unit numbers for Inspection.start(vehicle=...)."""
    out = {"plate": normalise_plate(values.get("vehicle_id", ""))}
    trailer = normalise_plate(values.get("trailer_plate", ""))
    if trailer:
        out["trailer_plate"] = trailer
    units = [u.strip() for u in values.get("units", "").split(",")]
    for key, u in zip(("tractor_unit", "trailer_unit"), units, strict=False):
        if u:
            out[key] = u
    return out


# number fields take digits, a decimal point or comma (leaf dims: several, comma separated): a screen letter
# typed by mistake never lands in them
NUMERIC_FIELDS = ("spacing_", "rating_", "front_capacity", "leaf_")
NUMERIC_RESTRICT = r"[0-9.,\s]*"


def tyre_field(g: str) -> FieldSpec:
    return FieldSpec(f"tyre_{g}", f"Tyre {GROUP_TEXT[g]}", "size code: tyre stiffness, height", "e.g. 11R22.5")


def entry_fields() -> list[FieldSpec]:
    """The entry fields in screen order (suspensions are Selects with id susp_<group>)."""
    out = [tyre_field(g) for g in TYRE_GROUPS]
    for g in REAR_GROUPS:
        out.append(FieldSpec(f"susp_{g}", f"Suspension {SHORT[g]}", "sets spring rate, roll stiffness"))
        out.append(FieldSpec(f"spacing_{g}", f"Spring sp. {SHORT[g]} m", "taped c-c, m; blank: typical"))
        out.append(FieldSpec(f"rating_{g}", f"Rating {SHORT[g]} kg", "kg per axle, from the plate"))
        out.append(FieldSpec(f"leaf_{g}", f"Leaf springs {SHORT[g]}", "unknown susp: span,width,thick,n"))
    out.append(FieldSpec("front_capacity", "Front axle capac. kg", "kg: sets the front spring rate", "e.g. 5443"))
    return out


def tyre_note(props: Any) -> str:
    """What the field says beside a valid tyre code: catalogued, or scaled from the baseline (+-5%)."""
    return f"ok {props.code}" + (" (scaled, +-5%)" if getattr(props, "note", "") else " (catalogue)")


def check_identity(values: Mapping[str, str], classes: Sequence[str]) -> tuple[tuple[str, str, str], dict[str, str]]:
    """(vehicle id, class, operator) and the errors by field id."""
    errors: dict[str, str] = {}
    vid = normalise_plate(values.get("vehicle_id", ""))
    vclass = values.get("vehicle_class", "").strip()
    op = values.get("operator", "").strip()
    if not vid:
        errors["vehicle_id"] = "required: enter the tractor's plate (or the permit)"
    if vclass not in classes:
        errors["vehicle_class"] = f"unknown class {vclass!r}: use {', '.join(classes)}" if vclass else "required"
    if not op:
        errors["operator"] = "required: enter your name or operator number"
    return (vid, vclass, op), errors


def _number(text: str, rng: EntryRange) -> float:
    """The number typed in a field (a decimal comma is taken), inside the entry's range (model.entry_ranges)."""
    try:
        x = float(text.replace(",", "."))
    except ValueError:
        raise ValueError(f"not a number: enter {rng.unit}") from None
    if x not in rng:
        raise ValueError(f"must be {rng.text}")
    return x


def check_entries(
    values: Mapping[str, str], tyre_lookup: Any, suspension_ids: Mapping[str, Sequence[str]]
) -> tuple[OperatorEntries | None, dict[str, str], dict[str, str]]:
    """Validate the entry fields: (entries or None, errors by field id, notes by field id).

    ``tyre_lookup(code)`` raises a ValueError with ``user_message`` for a bad code (model.tyres.lookup_tyre);
    ``suspension_ids[group]``: catalogue ids allowed for the group's axle position.
    """
    errors: dict[str, str] = {}
    notes: dict[str, str] = {}
    tyres: dict[str, str] = {}
    for g in TYRE_GROUPS:
        code = values.get(f"tyre_{g}", "").strip()
        if not code:
            errors[f"tyre_{g}"] = "required: the size on the sidewall, e.g. 11R22.5"
            continue
        try:
            props = tyre_lookup(code)
        except ValueError as exc:
            errors[f"tyre_{g}"] = str(getattr(exc, "user_message", exc))
            continue
        tyres[g] = props.code
        notes[f"tyre_{g}"] = tyre_note(props)
    suspensions: dict[str, str] = {}
    spacing: dict[str, float] = {}
    rating: dict[str, float] = {}
    leaves: dict[str, dict[str, float]] = {}
    for g in REAR_GROUPS:
        s = values.get(f"susp_{g}", "").strip()
        if not s:
            errors[f"susp_{g}"] = "required: choose the suspension (or unknown)"
        elif s == UNKNOWN_SUSPENSION:
            dims = values.get(f"leaf_{g}", "").strip()
            if not dims:
                errors[f"leaf_{g}"] = "required for an unknown suspension: span,width,thickness,leaves"
            else:
                parts = [p.strip() for p in dims.split(",")]
                try:
                    if len(parts) != 4:
                        raise ValueError("give 4 values: span m, width m, thickness m, leaves")
                    leaves[g] = {
                        "length_m": _number(parts[0], LEAF_LENGTH_M),
                        "width_m": _number(parts[1], LEAF_WIDTH_M),
                        "thickness_m": _number(parts[2], LEAF_THICKNESS_M),
                        "leaves": float(int(_number(parts[3], LEAF_COUNT))),
                    }
                except ValueError as exc:
                    errors[f"leaf_{g}"] = str(exc)
        elif s not in suspension_ids.get(g, ()):
            errors[f"susp_{g}"] = f"{s!r} does not fit the {GROUP_TEXT[g]} position"
        else:
            suspensions[g] = s
            if not values.get(f"rating_{g}", "").strip():
                # the catalogue curve is scaled to the axle's rating (model.estimate): no rating, no spring
                errors[f"rating_{g}"] = "required for a listed suspension: kg per axle from the axle plate"
        for fid, rng, into in (
            (f"spacing_{g}", SPRING_SPACING_M, spacing),
            (f"rating_{g}", AXLE_RATING_KG, rating),
        ):
            text = values.get(fid, "").strip()
            if text:
                try:
                    into[g] = _number(text, rng)
                except ValueError as exc:
                    errors[fid] = str(exc)
    cap_text = values.get("front_capacity", "").strip()
    capacity: float | None = None
    if not cap_text:
        errors["front_capacity"] = "required: the front suspension rating, kg"
    else:
        try:
            capacity = _number(cap_text, FRONT_AXLE_CAPACITY_KG)
        except ValueError as exc:
            errors["front_capacity"] = str(exc)
    if errors:
        return None, errors, notes
    entries = OperatorEntries(
        tyres=tyres,
        suspensions=suspensions,
        spring_spacing_m=spacing,
        front_axle_capacity_kg=capacity,
        axle_rating_kg=rating,
        leaf_springs=leaves,
    )
    return entries, errors, notes


STATUS_WIDTH = 80  # the console's narrowest terminal


class VehicleScreen(Screen[None]):
    """Identification (start an inspection) and the operator entries (submit them). ctrl+s does whichever
    the inspection's step needs."""

    BINDINGS = [Binding("ctrl+s", "submit", "start / submit", show=False)]
    HELP_TITLE = "Vehicle"
    AUTO_FOCUS = "#vehicle_id"

    def help_keys(self) -> list[tuple[str, str]]:
        return [
            ("tab", "next field (shift+tab: previous)"),
            ("ctrl+s", "start the inspection (identify step) or submit the entries (entries step)"),
            ("enter", "open a suspension list / choose"),
        ]

    def __init__(
        self,
        classes: Mapping[str, tuple[float, str]],
        tyre_codes: Sequence[str],
        suspensions: Mapping[str, Sequence[tuple[str, str]]],
        tyre_lookup: Any,
    ) -> None:
        super().__init__(name="vehicle")
        self.vehicle_classes = dict(classes)
        self.tyre_codes = list(tyre_codes)
        self.suspension_choices = {g: list(v) for g, v in suspensions.items()}
        self.tyre_lookup = tyre_lookup

    def compose(self) -> ComposeResult:
        yield Static("Vehicle and entries  (ctrl+s: start / submit, F1: help)", id="vehicle-status", classes="status")
        with VerticalScroll(id="vehicle-form", can_focus=False):  # Tab goes from field to field, never to it
            for spec in IDENTITY_FIELDS:
                yield from self._row(spec)
            yield Static("Operator entries (after the last group):", classes="section")
            for spec in entry_fields():
                yield from self._row(spec)
        yield Static("", id="vehicle-message", classes="reasons")

    def _why_text(self, spec: FieldSpec) -> str:
        """The note beside a field when it has no error (the class's: each class's limit)."""
        if spec.id == "vehicle_class":
            return "limit: " + ", ".join(f"{k} {v[0]:.2f} g" for k, v in self.vehicle_classes.items())
        return spec.why

    def _row(self, spec: FieldSpec) -> ComposeResult:
        why = self._why_text(spec)
        with Horizontal(classes="field-row"):
            yield Label(spec.label, classes="field-label")
            if spec.id.startswith("susp_"):
                g = spec.id[len("susp_") :]
                options = [*self.suspension_choices.get(g, []), ("unknown: leaf dims", UNKNOWN_SUSPENSION)]
                yield Select(options, prompt="choose", id=spec.id, classes="field-input")
            else:
                suggester = None
                value = ""
                if spec.id.startswith("tyre_"):
                    suggester = SuggestFromList(self.tyre_codes, case_sensitive=False)
                elif spec.id == "vehicle_class":
                    suggester = SuggestFromList(list(self.vehicle_classes), case_sensitive=False)
                    value = "general" if "general" in self.vehicle_classes else ""
                yield Input(
                    value=value,
                    placeholder=spec.placeholder,
                    id=spec.id,
                    suggester=suggester,
                    classes="field-input",
                    restrict=NUMERIC_RESTRICT if spec.id.startswith(NUMERIC_FIELDS) else None,
                )
            yield Static(why, id=f"{spec.id}-why", classes="field-why")

    IDENTITY_IDS = tuple(f.id for f in IDENTITY_FIELDS)

    def show_state(self, view: Any) -> None:
        """Follow the inspection: the identification is locked once the inspection has started (a change
        would not reach the record); the status line says the step."""
        locked = view.state not in ("idle", "done", "aborted")
        if view.state != getattr(self, "_shown_state", ""):
            self.set_message("")  # a message is about the step it was given in
            if view.state == "entries":
                self.query_one("#tyre_front", Input).focus()  # the entries start at the first tyre
        self._shown_state = view.state
        for fid in self.IDENTITY_IDS:
            for w in self.query(f"#{fid}").results(Input):
                if w.disabled != locked:
                    w.disabled = locked
                    why = self.query_one(f"#{fid}-why", Static)
                    if locked:
                        why.update("locked: inspection started")
                    else:
                        why.update(self._why_text(next(f for f in IDENTITY_FIELDS if f.id == fid)))
        vid = f"vehicle {view.vehicle_id}: " if view.vehicle_id and locked else ""
        todo = "ctrl+s submits the entries" if view.state == "entries" else "ctrl+s starts the inspection"
        if locked and view.state != "entries":
            todo = "entries after the last group"
        for status in self.query("#vehicle-status").results(Static):
            line = f"Vehicle  {vid}{view.step}: {todo}"
            hint = "  (Esc leaves a field, F1 help)"  # only where it fits whole: the step comes first
            status.update(line + hint if len(line + hint) <= STATUS_WIDTH else line)

    def clear_form(self, keep: bool = False) -> None:
        """A new inspection starts blank; ``keep``: the same vehicle again (entries copied on purpose)."""
        if keep:
            self.set_message("same vehicle again: identification and entries copied; check them, then ctrl+s")
            return
        for w in self.query(".field-input"):
            if isinstance(w, Input):
                w.value = "general" if w.id == "vehicle_class" and "general" in self.vehicle_classes else ""
            elif isinstance(w, Select):
                w.clear()
        self.show_errors({})
        self.set_message("new inspection: enter the plate and your name, then ctrl+s")

    def values(self) -> dict[str, str]:
        """Every field's current text (a Select gives its value, '' when blank)."""
        out: dict[str, str] = {}
        for w in self.query(".field-input"):
            if isinstance(w, Input):
                out[str(w.id)] = w.value
            elif isinstance(w, Select):
                v = w.value
                out[str(w.id)] = "" if v is Select.NULL or v is None else str(v)
        return out

    def show_errors(self, errors: Mapping[str, str], notes: Mapping[str, str] | None = None) -> None:
        """Put each error beside its field (and restore the help text of the fields now valid)."""
        notes = notes or {}
        specs = {s.id: s for s in (*IDENTITY_FIELDS, *entry_fields())}
        for fid, spec in specs.items():
            why = self.query_one(f"#{fid}-why", Static)
            if fid in self.IDENTITY_IDS and self.query_one(f"#{fid}").disabled:
                continue  # locked: its note says so
            if fid in errors:
                why.update(f"! {errors[fid]}")
                why.add_class("error")
            else:
                why.remove_class("error")
                if fid in notes:
                    why.update(notes[fid])
                else:
                    why.update(self._why_text(spec))
        first = next((fid for fid in specs if fid in errors), None)
        if first is not None:
            self.query_one(f"#{first}").focus()
        n = len(errors)
        self.set_message(f"{n} field{'s' if n != 1 else ''} to correct: {errors[first]}" if first else "")

    def set_message(self, text: str) -> None:
        self.query_one("#vehicle-message", Static).update(text)

    def on_input_changed(self, event: Input.Changed) -> None:
        """An edited field loses its old error (it is checked again at ctrl+s); a tyre code is checked as it is
        typed (once it looks complete)."""
        fid = str(event.input.id)
        why_w = self.query(f"#{fid}-why").results(Static)
        for w in why_w:
            if w.has_class("error"):
                w.remove_class("error")
                spec = next((f for f in (*IDENTITY_FIELDS, *entry_fields()) if f.id == fid), None)
                if spec is not None:
                    w.update(self._why_text(spec))
        if not fid.startswith("tyre_"):
            return
        why = self.query_one(f"#{fid}-why", Static)
        code = event.value.strip()
        if len(code) < 6:
            why.remove_class("error")
            return
        try:
            props = self.tyre_lookup(code)
        except ValueError as exc:
            why.update(f"! {getattr(exc, 'user_message', exc)}")
            why.add_class("error")
        else:
            why.remove_class("error")
            why.update(tyre_note(props))

    def action_submit(self) -> None:
        app: Any = self.app
        view = app.session.inspection.snapshot()
        values = self.values()
        if view.state in ("idle", "done", "aborted"):
            ident, errors = check_identity(values, list(self.vehicle_classes))
            self.show_errors(errors)
            if not errors:
                self.set_message(f"starting inspection of {ident[0]}")
                app.start_inspection(*ident, vehicle=vehicle_details(values))
            return
        if view.state != "entries":
            self.set_message(f"entries are submitted after the last group; now: {view.step}")
            return
        ids = {g: [v for _, v in self.suspension_choices.get(g, [])] for g in REAR_GROUPS}
        entries, errors, notes = check_entries(values, self.tyre_lookup, ids)
        self.show_errors(errors, notes)
        if entries is not None:
            self.set_message("entries submitted: analysing")
            app.submit_entries(entries)
