"""The console's key map, in one place (the help overlay and docs/console.md are drawn from it).

Function keys for the step actions (they work whatever has the focus); letters switch screens when no text
field has the focus. F12 is the e-stop on every screen.
"""

from __future__ import annotations

ESTOP_KEY = "f12"

# step action (station.inspection.Inspection method) -> key
ACTION_KEYS: dict[str, str] = {
    "weigh": "f2",
    "tilt": "f3",
    "lower": "f4",
    "next_group": "f5",
    "repeat_tilt": "f6",
    "skip_group": "f7",
    "abort": "f8",
    "acknowledge_fault": "f9",
    "confirm_lowering": "f10",
    "reset_drive_fault": "f11",
}

SCREEN_KEYS: dict[str, tuple[str, str]] = {
    "d": ("deck", "Deck: live deck and the current step"),
    "v": ("vehicle", "Vehicle: identification and operator entries"),
    "r": ("result", "Result of the last inspection"),
    "l": ("review", "Log review"),
    "c": ("calibration", "Calibration (supervisor PIN)"),
    "t": ("training", "Training (simulated deck only)"),
}

GLOBAL_HELP: tuple[tuple[str, str], ...] = (
    ("F12", "E-STOP: stop the deck now (any screen)"),
    ("F1", "this help"),
    *((k, v[1]) for k, v in SCREEN_KEYS.items()),
    ("Esc", "leave a text field (then letters switch screens)"),
    ("ctrl+q", "quit (asks first during an inspection: aborts it, lowers the deck, drive off)"),
)

ACTION_HELP: dict[str, str] = {
    "weigh": "weigh the group on the scale (standstill needed)",
    "tilt": "tilt with the group on the scale",
    "lower": "stop the tilt and lower to level",
    "next_group": "next axle group (or the entries after the last)",
    "repeat_tilt": "repeat the tilt of this group",
    "skip_group": "skip this group (asks the reason)",
    "abort": "abort the inspection (asks the reason)",
    "acknowledge_fault": "acknowledge a latched safety fault",
    "confirm_lowering": "confirm lowering a deck found tilted (recovery)",
    "reset_drive_fault": "reset the drive fault (CiA 402) once its cause is gone",
}

SIM_KEYS: tuple[tuple[str, str], ...] = (
    ("g", "sim: drive the next axle group onto the scale (stops there)"),
    ("f", "sim: drive forward slowly"),
    ("s", "sim: stop the vehicle"),
)
