"""The CiA 402 drive state machine written as data (device side), after canopen's profiles/p402.py.

``step(state, controlword, previous_controlword)`` returns the new state and the transition numbers taken. A
controlword can take more than one transition (0x0F in READY TO SWITCH ON: transition 3 then 4).
"""

from __future__ import annotations

from enum import Enum


class State(Enum):
    NOT_READY_TO_SWITCH_ON = "NOT READY TO SWITCH ON"
    SWITCH_ON_DISABLED = "SWITCH ON DISABLED"
    READY_TO_SWITCH_ON = "READY TO SWITCH ON"
    SWITCHED_ON = "SWITCHED ON"
    OPERATION_ENABLED = "OPERATION ENABLED"
    QUICK_STOP_ACTIVE = "QUICK STOP ACTIVE"
    FAULT_REACTION_ACTIVE = "FAULT REACTION ACTIVE"
    FAULT = "FAULT"


# Statusword bits 0-3, 5, 6 of each state (bit 5 quick stop is 1 = not active).
STATUSWORD: dict[State, int] = {
    State.NOT_READY_TO_SWITCH_ON: 0x0000,
    State.SWITCH_ON_DISABLED: 0x0040,
    State.READY_TO_SWITCH_ON: 0x0021,
    State.SWITCHED_ON: 0x0023,
    State.OPERATION_ENABLED: 0x0027,
    State.QUICK_STOP_ACTIVE: 0x0007,
    State.FAULT_REACTION_ACTIVE: 0x000F,
    State.FAULT: 0x0008,
}
SW_VOLTAGE_ENABLED = 1 << 4
SW_REMOTE = 1 << 9
SW_TARGET_REACHED = 1 << 10
SW_INTERNAL_LIMIT = 1 << 11

# Controlword commands: name -> (mask, value) on bits 0-3 and 7.
COMMANDS: dict[str, tuple[int, int]] = {
    "SHUTDOWN": (0x87, 0x06),
    "SWITCH ON": (0x8F, 0x07),  # also "DISABLE OPERATION" from OPERATION ENABLED
    "ENABLE OPERATION": (0x8F, 0x0F),  # also "SWITCH ON + ENABLE OPERATION"
    "DISABLE VOLTAGE": (0x82, 0x00),
    "QUICK STOP": (0x86, 0x02),
}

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
