"""The pieces station.inspection was split into: events that carry their payload, the tilt pass's phases, the
ticker's device events, and every name the module offered still importable from it."""

from __future__ import annotations

import numpy as np
import pytest

import station.inspection
from station.errors import InputError
from station.inspection_inputs import StartRequest
from station.inspection_ticker import DEVICE_ERROR_EVENT_S, STARTUP_GRACE_S, DeviceEvents
from station.ports import DeviceHealth
from station.sequencer import Event, Sequencer, State, Transition
from station.tilt_pass import TiltPass, TiltPhase, data_gap

# the names station.inspection defined before the split (its own and the views): all still importable from it
NAMES = [
    "ActionView",
    "DECK_FAIL_FRACTION",
    "DEVICE_ERROR_EVENT_S",
    "ENTRY_FIELDS",
    "ENTRY_PROBLEM_PREFIXES",
    "EntriesRejected",
    "EventView",
    "G0_KG",
    "GROUP_LABELS",
    "GroupView",
    "Inspection",
    "InspectionConfig",
    "InspectionLog",
    "InspectionView",
    "KEEP_LOWERING_ON",
    "KEEP_TILT_ON",
    "LogSampleSink",
    "NEAR_LIFT_TRIPS",
    "NOMINAL_ZS3_M",
    "NO_PASS_AFTER",
    "RepositoryLog",
    "STARTUP_GRACE_S",
    "TILT_GAP_S",
    "TILT_GROUPS",
    "VEHICLE_KEYS",
    "checked_config",
    "entries_problem",
    "ticket_data",
    "tilt_fit_text",
    "run_auto",
    "wait_for",
]


@pytest.mark.parametrize("name", NAMES)
def test_every_name_is_still_importable_from_station_inspection(name: str) -> None:
    assert hasattr(station.inspection, name)


class _Context:
    def __init__(self) -> None:
        self.calls: list[tuple[object, ...]] = []

    def guard_ok(self) -> str | None:
        return None

    def action_take(self, cause: str, payload: object = "none") -> None:
        self.calls.append((cause, payload))


def test_an_event_carries_its_payload_to_the_action_and_one_without_passes_only_the_cause() -> None:
    ctx = _Context()
    table = (
        Transition(State.IDLE, Event.START, State.APPROACH, "ok", "take"),
        Transition(State.APPROACH, Event.SKIP_GROUP, State.ENTRIES, None, "take"),
    )
    seq = Sequencer(ctx, table)
    request = StartRequest.checked("ABC-1", "general", "op")
    seq.fire(Event.START, "start", request)
    seq.fire(Event.SKIP_GROUP, "skip")
    assert ctx.calls == [("start", request), ("skip", "none")]
    assert [r.cause for r in seq.history] == ["start", "skip"]


def test_the_start_request_is_checked_and_stripped() -> None:
    r = StartRequest.checked(" ABC-1 ", " general ", " op ", {"plate": " XY 12 ", "colour": "red", "trailer_plate": ""})
    assert (r.vehicle_id, r.vehicle_class, r.operator, dict(r.vehicle)) == (
        "ABC-1",
        "general",
        "op",
        {"plate": "XY 12"},
    )
    with pytest.raises(InputError, match="operator is empty"):
        StartRequest.checked("ABC-1", "general", " ")
    with pytest.raises(InputError, match="vehicle id holds control character"):
        StartRequest.checked("ABC\x1b[2J", "general", "op")
    with pytest.raises(InputError, match="trailer plate holds control characters"):
        StartRequest.checked("ABC-1", "general", "op", {"trailer_plate": "X\x07"})


def test_the_tilt_pass_keeps_each_phase_time_and_gives_the_sample_directions() -> None:
    tp = TiltPass(10.0)
    assert TiltPhase.UP in tp and "up" in tp and "level_stop" not in tp and "nonsense" not in tp
    tp.mark(TiltPhase.HOLD, 12.0)
    tp.mark_first(TiltPhase.LOWER, 14.0)
    tp.mark_first(TiltPhase.LOWER, 15.0)  # the first lowering command counts
    assert tp.at(TiltPhase.LOWER) == 14.0 and tp.get(TiltPhase.TRIP, -1.0) == -1.0
    assert tp.directions([10.0, 11.9, 12.0, 13.9, 14.0, 20.0], 21.0) == ("up", "up", "hold", "hold", "down", "down")
    tp.mark(TiltPhase.LEVEL_STOP, 20.0)
    assert "level_stop" in tp
    tp.unmark(TiltPhase.LEVEL_STOP)
    assert TiltPhase.LEVEL_STOP not in tp
    with pytest.raises(KeyError):
        TiltPass().at(TiltPhase.UP)
    # a trip before the hold: up until the trip, down after (no hold)
    tripped = TiltPass(0.0)
    tripped.mark(TiltPhase.TRIP, 3.0)
    assert tripped.directions([1.0, 3.0, 4.0], 5.0) == ("up", "down", "down")


def test_a_gap_in_the_tilt_rows_is_named() -> None:
    assert data_gap(np.array([]), 0.0, 1.0) == "no samples"
    assert data_gap(np.arange(0.0, 1.01, 0.01), 0.0, 1.0) is None
    assert data_gap(np.array([0.0, 0.1, 0.6, 1.0]), 0.0, 1.0) == "0.50 s without load-cell or inclinometer data"


def test_device_events_tell_each_change_once() -> None:
    told: list[tuple[str, str]] = []
    dev = DeviceEvents(lambda kind, text: told.append((kind, text)))
    now = [0.0]
    clock = lambda: now[0]  # noqa: E731
    dev.check({"drive": DeviceHealth("drive", False, message="no heartbeat")}, [], clock)
    assert told == [] and dev.since_s == 0.0  # not up yet, within the start-up grace
    now[0] = STARTUP_GRACE_S + 0.1
    dev.check({"drive": DeviceHealth("drive", False, message="no heartbeat")}, ["move refused"], clock)
    dev.check({"drive": DeviceHealth("drive", False, message="no heartbeat")}, ["move refused"], clock)
    assert told == [("fault", "deck command failed: move refused"), ("device", "drive: no heartbeat")]
    dev.check({"drive": DeviceHealth("drive", True, errors=0)}, ["move refused"], clock)
    dev.check({"drive": DeviceHealth("drive", True, errors=2, message="CRC")}, ["move refused"], clock)
    assert told[2:] == [("device", "drive: healthy again"), ("device", "drive: 2 new error(s): CRC")]
    dev.check({"drive": DeviceHealth("drive", True, errors=3, message="CRC")}, ["move refused"], clock)
    assert len(told) == 4  # at most one such event per DEVICE_ERROR_EVENT_S
    now[0] += DEVICE_ERROR_EVENT_S + 0.1
    dev.check({"drive": DeviceHealth("drive", True, errors=3, message="CRC")}, ["move refused"], clock)
    assert told[4:] == [("device", "drive: 1 new error(s): CRC")]
    assert dev.errors_told["drive"] == (3, now[0]) and dev.command_errors_told == 1


def _window(n: int, dt_s: float, pads_n: tuple[float, float, float, float], drift_n: float = 0.0) -> np.ndarray:
    t = np.arange(n) * dt_s
    rows = np.column_stack([t, *(np.full(n, p) for p in pads_n)])
    rows[:, 1] += np.linspace(0.0, drift_n, n)  # the high front pad loads up: the load moves
    return rows


def test_a_full_still_window_is_still_and_a_moving_one_is_not() -> None:
    from station.safety import SafetyConfig
    from station.standstill import window_stillness

    sc = SafetyConfig()
    n = int(sc.standstill_window_s / 0.01) + 1
    still = window_stillness(_window(n, 0.01, (20e3, 20e3, 20e3, 20e3)), False, sc, 3.0)
    assert still.still and not still.moving and still.here is not None
    assert still.here[0] == pytest.approx(80e3) and still.here[1] == pytest.approx(0.5)
    assert not window_stillness(_window(n, 0.01, (20e3,) * 4), True, sc, 3.0).still  # the indicator says motion
    short = window_stillness(_window(n // 2, 0.01, (20e3,) * 4), False, sc, 3.0)
    assert not short.still and short.here is None  # not a full window yet
    moving = window_stillness(_window(n, 0.01, (20e3,) * 4, drift_n=8e3), False, sc, 3.0)
    assert not moving.still and moving.moving
    assert window_stillness(np.zeros((0, 5)), False, sc, 3.0).span_s == 0.0
