"""The CiA 402 table (drivers.cia402) and the simulated drive's state machine over it."""

from __future__ import annotations

import pytest

from drivers.cia402 import DEVICE_STATES, Cia402State, is_fault, state_from_statusword
from sim.cia402 import State, command_of, statusword, step


def test_enable_sequence_takes_transitions_2_3_4() -> None:
    s, t2 = step(State.SWITCH_ON_DISABLED, 0x06, 0x00)
    s, t3 = step(s, 0x07, 0x06)
    s, t4 = step(s, 0x0F, 0x07)
    assert (t2, t3, t4) == ([2], [3], [4])
    assert s is State.OPERATION_ENABLED


def test_enable_operation_from_ready_takes_3_then_4() -> None:
    assert step(State.READY_TO_SWITCH_ON, 0x0F, 0x06) == (State.OPERATION_ENABLED, [3, 4])


@pytest.mark.parametrize(
    ("state", "cw", "new", "taken"),
    [
        (State.OPERATION_ENABLED, 0x07, State.SWITCHED_ON, [5]),
        (State.SWITCHED_ON, 0x06, State.READY_TO_SWITCH_ON, [6]),
        (State.READY_TO_SWITCH_ON, 0x00, State.SWITCH_ON_DISABLED, [7]),
        (State.OPERATION_ENABLED, 0x06, State.READY_TO_SWITCH_ON, [8]),
        (State.OPERATION_ENABLED, 0x00, State.SWITCH_ON_DISABLED, [9]),
        (State.SWITCHED_ON, 0x00, State.SWITCH_ON_DISABLED, [10]),
        (State.OPERATION_ENABLED, 0x02, State.QUICK_STOP_ACTIVE, [11]),
        (State.QUICK_STOP_ACTIVE, 0x00, State.SWITCH_ON_DISABLED, [12]),
        (State.QUICK_STOP_ACTIVE, 0x0F, State.OPERATION_ENABLED, [16]),
    ],
)
def test_table_transitions(state: State, cw: int, new: State, taken: list[int]) -> None:
    assert step(state, cw, 0x0F) == (new, taken)


def test_fault_reset_needs_a_rising_edge_of_bit_7() -> None:
    assert step(State.FAULT, 0x80, 0x00) == (State.SWITCH_ON_DISABLED, [15])
    assert step(State.FAULT, 0x80, 0x80) == (State.FAULT, [])
    assert step(State.FAULT, 0x0F, 0x00) == (State.FAULT, [])


def test_commands_that_do_not_apply_change_nothing() -> None:
    assert step(State.SWITCH_ON_DISABLED, 0x0F, 0x00) == (State.SWITCH_ON_DISABLED, [])
    assert step(State.FAULT_REACTION_ACTIVE, 0x06, 0x00) == (State.FAULT_REACTION_ACTIVE, [])
    assert command_of(0x06) == "SHUTDOWN" and command_of(0x02) == "QUICK STOP"


@pytest.mark.parametrize("state", DEVICE_STATES)
def test_driver_decodes_every_statusword_the_device_sends(state: State) -> None:
    assert state_from_statusword(statusword(state, internal_limit=True, target_reached=True)) is state


def test_one_state_table_for_driver_and_device_with_the_profile_names() -> None:
    assert State is Cia402State
    assert [s.value for s in DEVICE_STATES] == [
        "NOT READY TO SWITCH ON",
        "SWITCH ON DISABLED",
        "READY TO SWITCH ON",
        "SWITCHED ON",
        "OPERATION ENABLED",
        "QUICK STOP ACTIVE",
        "FAULT REACTION ACTIVE",
        "FAULT",
    ]
    assert f"drive in {Cia402State.FAULT}" == "drive in FAULT"  # the names logs and events carry
    assert state_from_statusword(0x4F7F) is Cia402State.UNKNOWN  # no state has bits 0-3, 6 all set
    assert [s for s in Cia402State if is_fault(s)] == [Cia402State.FAULT_REACTION_ACTIVE, Cia402State.FAULT]
    assert is_fault("FAULT") and not is_fault("QUICK STOP ACTIVE")
