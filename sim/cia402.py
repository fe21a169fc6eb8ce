"""The CiA 402 drive state machine written as data (device side), after canopen's profiles/p402.py.

The states, statusword values and controlword commands are the driver's table (drivers.cia402): one table for
both ends of the wire. This module adds what only the device does: the transitions.

``step(state, controlword, previous_controlword)`` returns the new state and the transition numbers taken. A
controlword can take more than one transition (0x0F in READY TO SWITCH ON: transition 3 then 4).
"""

from __future__ import annotations

from drivers.cia402 import (
    COMMANDS,
    SW_INTERNAL_LIMIT,
    SW_REMOTE,
    SW_TARGET_REACHED,
    SW_VOLTAGE_ENABLED,
)
from drivers.cia402 import STATUSWORD as _STATUSWORD_MASKS
from drivers.cia402 import Cia402State as State

__all__ = ["COMMANDS", "ENABLED_STATES", "STATUSWORD", "TRANSITIONS", "State", "command_of", "statusword", "step"]

# The statusword bits 0-3, 5, 6 the device sends in each state (the value of the shared decode table).
STATUSWORD: dict[State, int] = {state: value for state, (_, value) in _STATUSWORD_MASKS.items()}

# (state, command) -> (new state, transition number)
TRANSITIONS: dict[tuple[State, str], tuple[State, int]] = {
    (State.SWITCH_ON_DISABLED, "SHUTDOWN"): (State.READY_TO_SWITCH_ON, 2),  # transition 2
    (State.READY_TO_SWITCH_ON, "SWITCH ON"): (State.SWITCHED_ON, 3),  # transition 3
    (State.READY_TO_SWITCH_ON, "ENABLE OPERATION"): (State.SWITCHED_ON, 3),  # transition 3 (then 4)
    (State.SWITCHED_ON, "ENABLE OPERATION"): (State.OPERATION_ENABLED, 4),  # transition 4
    (State.OPERATION_ENABLED, "SWITCH ON"): (State.SWITCHED_ON, 5),  # transition 5: disable operation
    (State.SWITCHED_ON, "SHUTDOWN"): (State.READY_TO_SWITCH_ON, 6),  # transition 6
    (State.READY_TO_SWITCH_ON, "DISABLE VOLTAGE"): (State.SWITCH_ON_DISABLED, 7),  # transition 7
    (State.READY_TO_SWITCH_ON, "QUICK STOP"): (State.SWITCH_ON_DISABLED, 7),  # transition 7
    (State.OPERATION_ENABLED, "SHUTDOWN"): (State.READY_TO_SWITCH_ON, 8),  # transition 8
    (State.OPERATION_ENABLED, "DISABLE VOLTAGE"): (State.SWITCH_ON_DISABLED, 9),  # transition 9
    (State.SWITCHED_ON, "DISABLE VOLTAGE"): (State.SWITCH_ON_DISABLED, 10),  # transition 10
    (State.SWITCHED_ON, "QUICK STOP"): (State.SWITCH_ON_DISABLED, 10),  # transition 10
    (State.OPERATION_ENABLED, "QUICK STOP"): (State.QUICK_STOP_ACTIVE, 11),  # transition 11
    (State.QUICK_STOP_ACTIVE, "DISABLE VOLTAGE"): (State.SWITCH_ON_DISABLED, 12),  # transition 12
    (State.QUICK_STOP_ACTIVE, "ENABLE OPERATION"): (State.OPERATION_ENABLED, 16),  # transition 16
}
# Automatic transitions: 0 (power on -> NOT READY), 1 (-> SWITCH ON DISABLED), 12 (quick stop done, option
# codes 0-3), 13 (fault -> FAULT REACTION ACTIVE), 14 (reaction done -> FAULT); 15 is the fault reset edge.
FAULT_RESET_BIT = 0x80
ENABLED_STATES = frozenset({State.OPERATION_ENABLED, State.QUICK_STOP_ACTIVE, State.FAULT_REACTION_ACTIVE})


def command_of(controlword: int) -> str | None:
    """The command a controlword encodes (bits 0-3, 7), or None."""
    for name, (mask, value) in COMMANDS.items():
        if controlword & mask == value:
            return name
    return None


def step(state: State, controlword: int, previous_controlword: int) -> tuple[State, list[int]]:
    """Apply a controlword; return the new state and the transition numbers taken (empty: no change)."""
    taken: list[int] = []
    if state is State.FAULT:
        if controlword & FAULT_RESET_BIT and not previous_controlword & FAULT_RESET_BIT:
            return State.SWITCH_ON_DISABLED, [15]  # transition 15: fault reset edge
        return state, taken
    if state in (State.FAULT_REACTION_ACTIVE, State.NOT_READY_TO_SWITCH_ON):
        return state, taken
    cmd = command_of(controlword)
    for _ in range(3):
        if cmd is None:
            break
        nxt = TRANSITIONS.get((state, cmd))
        if nxt is None:
            break
        state, number = nxt
        taken.append(number)
    return state, taken


def statusword(state: State, *, internal_limit: bool = False, target_reached: bool = False) -> int:
    """The statusword of a state, with remote and voltage-enabled bits and optional flags."""
    sw = STATUSWORD[state] | SW_REMOTE
    if state not in (State.NOT_READY_TO_SWITCH_ON, State.SWITCH_ON_DISABLED, State.FAULT):
        sw |= SW_VOLTAGE_ENABLED
    if internal_limit:
        sw |= SW_INTERNAL_LIMIT
    if target_reached:
        sw |= SW_TARGET_REACHED
    return sw
