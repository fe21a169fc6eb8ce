"""Frozen inspection views and a scripted inspection for the console tests (no tests of its own).

The views are station.inspection.InspectionView records with fixed values, so screens draw the same every run.
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path
from typing import Any

from model.recording import AxleGeometry, OperatorEntries
from station.inspection import ActionView, EventView, GroupView, InspectionView
from station.ports import DeviceHealth, PadLoads
from tui.session import ConsoleSession

DEG = math.pi / 180

ACTION_NAMES = (
    "weigh",
    "tilt",
    "lower",
    "next_group",
    "repeat_tilt",
    "skip_group",
    "abort",
    "acknowledge_fault",
    "confirm_lowering",
    "submit_entries",
    "reset_drive_fault",
)


def actions(enabled: dict[str, str | None]) -> tuple[ActionView, ...]:
    """ActionViews: names in ``enabled`` map to None (enabled) or a reason; others 'not possible'."""
    out = [ActionView("estop", True)]
    for n in ACTION_NAMES:
        if n in enabled:
            why = enabled[n]
            out.append(ActionView(n, why is None, why or ""))
        else:
            out.append(ActionView(n, False, "not possible while ready"))
    return tuple(out)


def ready_view(**kw: Any) -> InspectionView:
    """The tractor rear group at standstill on the scale, ready to tilt (fixed values)."""
    axles = (
        AxleGeometry(2.05, 0.0, 1, 1.025),
        AxleGeometry(1.865, 0.351, 2, 0.757, 4.3),
    )
    v = InspectionView(
        state="ready",
        step="Measure",
        instruction="Tractor rear group at standstill: weigh or tilt",
        group="tractor_rear",
        vehicle_id="ABC123",
        inspection_id=7,
        actions=actions({"weigh": None, "tilt": None, "skip_group": None, "abort": None}),
        angle_rad=0.02 * DEG,
        jack_angle_rad=0.01 * DEG,
        loads=PadLoads(20100.0, 19800.0, 20500.0, 20300.0),
        groups=(
            GroupView("front", 51200.0, 25500.0, 25700.0, 1, "weighed"),
            GroupView("tractor_rear", None, None, None, 1, "pending"),
            GroupView("trailer", None, None, None, 0, "pending"),
        ),
        drive_state="disabled",
        lower_limit=True,
        upper_limit=False,
        health=(
            DeviceHealth("drive", True, 0.04, 0),
            DeviceHealth("inclinometer", True, 0.05, 0),
            DeviceHealth("strip", True, 0.06, 0),
            DeviceHealth("loadcells", True, 0.01, 2),
        ),
        strip_closed=frozenset(),
        axles=axles,
        events=(
            EventView(12.5, "transition", "approach -> settling: group on the scale (scale load 80000 N)"),
            EventView(14.0, "transition", "settling -> ready: standstill"),
        ),
        fault=None,
        verdict=None,
        ticket_path=None,
        lost_samples=0,
    )
    return replace(v, **kw)


RESULT: dict[str, Any] = {
    "assessed": True,
    "reason": None,
    "verdict": "FAIL",
    "threshold_g": 0.331,
    "interval_g": [0.312, 0.350],
    "worst_case_g": [0.30, 0.36],
    "limit_g": 0.35,
    "limit_source": "NZ Heavy Vehicle Static Roll Threshold (VDAM Rule); Australian PBS standard",
    "vehicle_class": "general",
    "first_lift_axle": 3,
    "cg": [
        {
            "group": "tractor_rear",
            "apparent_z_m": 1.62,
            "apparent_se_m": 0.03,
            "model_z_m": 1.71,
            "rigid_body_ok": True,
        },
        {"group": "trailer", "apparent_z_m": 1.88, "apparent_se_m": 0.04, "model_z_m": None, "rigid_body_ok": False},
    ],
    "tilt_fits": [
        {
            "group": "tractor_rear",
            "passes": [
                {
                    "direction": "up",
                    "x": [0.01, 0.03, 0.05, 0.07, 0.09, 0.105],
                    "y": [0.012, 0.036, 0.061, 0.085, 0.110, 0.128],
                    "slope": 1.22,
                    "intercept": 0.0,
                },
                {
                    "direction": "down",
                    "x": [0.1, 0.08, 0.06, 0.04, 0.02],
                    "y": [0.118, 0.094, 0.070, 0.046, 0.022],
                    "slope": 1.19,
                    "intercept": -0.002,
                },
            ],
        },
        {"group": "trailer", "passes": []},
    ],
    "tornado": [
        {"parameter": "ZS3", "description": "trailer CG height", "precision_rel": 0.02, "effect_g": -0.012},
        {"parameter": "KT21", "description": "tyre stiffness", "precision_rel": 0.05, "effect_g": 0.004},
        {"parameter": "T3", "description": "trailer half track", "precision_rel": 0.005, "effect_g": 0.002},
    ],
    "would_pass": {"zs3_max_m": 1.74, "lower_load_by_m": 0.14},
    "parameters": {"ZS3": {"value": 1.88, "unit": "m", "source": "measured", "precision_rel": 0.02}},
}


class ScriptedInspection:
    """An Inspection stand-in: a fixed view, the actions recorded in ``calls``; ``fail`` maps an action to
    an error message it raises (with ``user_message``, like the station's errors)."""

    def __init__(self, view: InspectionView, result: dict[str, Any] | None = None):
        self.view = view
        self.result = result
        self.calls: list[tuple[Any, ...]] = []
        self.fail: dict[str, str] = {}
        self.not_assessed: list[str] = []

    def snapshot(self) -> InspectionView:
        return self.view

    def _call(self, name: str, *args: Any) -> None:
        self.calls.append((name, *args))
        if name in self.fail:
            from station.errors import SequenceError

            raise SequenceError(self.fail[name])

    def start(self, vehicle_id: str, vehicle_class: str, operator: str, *, vehicle: Any = None) -> None:
        self.vehicle = vehicle
        self._call("start", vehicle_id, vehicle_class, operator)

    def weigh(self) -> None:
        self._call("weigh")

    def tilt(self) -> None:
        self._call("tilt")

    def lower(self) -> None:
        self._call("lower")

    def next_group(self) -> None:
        self._call("next_group")

    def repeat_tilt(self) -> None:
        self._call("repeat_tilt")

    def confirm_lowering(self) -> None:
        self._call("confirm_lowering")

    def skip_group(self, reason: str) -> None:
        self._call("skip_group", reason)

    def abort(self, reason: str) -> None:
        self._call("abort", reason)

    def estop(self, source: str = "console key") -> None:
        self._call("estop", source)

    def acknowledge_fault(self) -> None:
        self._call("acknowledge_fault")

    def reset_drive_fault(self) -> None:
        self._call("reset_drive_fault")

    def submit_entries(self, entries: OperatorEntries) -> None:
        self._call("submit_entries", entries)


def fake_session(view: InspectionView | None = None, tmp: Path | None = None, **kw: Any) -> ConsoleSession:
    insp = ScriptedInspection(view or ready_view(), kw.pop("result", None))
    return ConsoleSession(
        inspection=insp,
        station_id="station-1",
        station_name="Tilt-deck station",
        vehicle_classes={"general": (0.35, "NZ VDAM"), "dangerous_goods": (0.40, "NZ VDAM"), "bus": (0.40, "")},
        data_dir=tmp or Path("."),
        ticket_dir=(tmp / "tickets") if tmp else None,
        **kw,
    )
