"""The CiA 402 drive states and commands as one table, for the station's driver and the simulated drive.

After canopen's profiles/p402.py. The state values are the profile's names: they appear in logs, events and
maintenance readings, so they are a contract (a ``StrEnum`` compares and formats as its value).
"""

from __future__ import annotations

from enum import StrEnum


class Cia402State(StrEnum):
    """A CiA 402 power state (``UNKNOWN``: no statusword seen yet, or one that matches no state)."""

    NOT_READY_TO_SWITCH_ON = "NOT READY TO SWITCH ON"
    SWITCH_ON_DISABLED = "SWITCH ON DISABLED"
    READY_TO_SWITCH_ON = "READY TO SWITCH ON"
    SWITCHED_ON = "SWITCHED ON"
    OPERATION_ENABLED = "OPERATION ENABLED"
    QUICK_STOP_ACTIVE = "QUICK STOP ACTIVE"
    FAULT_REACTION_ACTIVE = "FAULT REACTION ACTIVE"
    FAULT = "FAULT"
    UNKNOWN = "UNKNOWN"


# Statusword (mask, value) of each state on bits 0-3, 5, 6 (bit 5 quick stop: 1 = not active), decoded in order.
STATUSWORD: dict[Cia402State, tuple[int, int]] = {
    Cia402State.NOT_READY_TO_SWITCH_ON: (0x4F, 0x00),
    Cia402State.SWITCH_ON_DISABLED: (0x4F, 0x40),
    Cia402State.READY_TO_SWITCH_ON: (0x6F, 0x21),
    Cia402State.SWITCHED_ON: (0x6F, 0x23),
    Cia402State.OPERATION_ENABLED: (0x6F, 0x27),
    Cia402State.QUICK_STOP_ACTIVE: (0x6F, 0x07),
    Cia402State.FAULT_REACTION_ACTIVE: (0x4F, 0x0F),
    Cia402State.FAULT: (0x4F, 0x08),
}
DEVICE_STATES: tuple[Cia402State, ...] = tuple(STATUSWORD)  # the eight states a drive can report
FAULT_STATES = frozenset({Cia402State.FAULT, Cia402State.FAULT_REACTION_ACTIVE})

SW_VOLTAGE_ENABLED = 1 << 4
SW_REMOTE = 1 << 9
SW_TARGET_REACHED = 1 << 10
SW_INTERNAL_LIMIT = 1 << 11

# Controlword commands (bits 0-3 and 7) as the station sends them.
CW_SHUTDOWN = 0x06
CW_SWITCH_ON = 0x07
CW_ENABLE_OPERATION = 0x0F
CW_DISABLE_VOLTAGE = 0x00
CW_QUICK_STOP = 0x02
CW_FAULT_RESET = 0x80
# Controlword commands as a drive decodes them: name -> (mask, value) on bits 0-3 and 7.
COMMANDS: dict[str, tuple[int, int]] = {
    "SHUTDOWN": (0x87, CW_SHUTDOWN),
    "SWITCH ON": (0x8F, CW_SWITCH_ON),  # also "DISABLE OPERATION" from OPERATION ENABLED
    "ENABLE OPERATION": (0x8F, CW_ENABLE_OPERATION),  # also "SWITCH ON + ENABLE OPERATION"
    "DISABLE VOLTAGE": (0x82, CW_DISABLE_VOLTAGE),
    "QUICK STOP": (0x86, CW_QUICK_STOP),
}


def state_from_statusword(statusword: int) -> Cia402State:
    """The CiA 402 state of a statusword (``UNKNOWN`` when it matches none)."""
    for state, (mask, value) in STATUSWORD.items():
        if statusword & mask == value:
            return state
    return Cia402State.UNKNOWN


def is_fault(state: str) -> bool:
    """True in FAULT and FAULT REACTION ACTIVE (``state``: a ``Cia402State`` or its name)."""
    return state in FAULT_STATES
