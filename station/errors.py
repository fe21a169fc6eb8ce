"""The station's error tree. Every error carries ``user_message``: what is wrong and what to do.

StationError
  SafetyTrip     a safety guard stopped the deck (carries the trip)
  InputError     bad input from the operator, a config file or a scenario
  SequenceError  an action that the inspection's current step does not allow
"""

from __future__ import annotations

from typing import Any


class StationError(Exception):
    """Base of the station's errors; ``user_message`` is shown to the operator without a traceback."""

    def __init__(self, message: str, hint: str = ""):
        text = f"{message} ({hint})" if hint else message
        super().__init__(text)
        self.hint = hint
        self.user_message = text


class SafetyTrip(StationError):  # noqa: N818 - the name the project uses
    """A safety guard tripped; ``trip`` is the station.safety.Trip that caused it."""

    def __init__(self, message: str, trip: Any = None, hint: str = ""):
        super().__init__(message, hint)
        self.trip = trip


class InputError(StationError):
    """Bad input: the message names the field or file and says what to change."""


class SequenceError(StationError):
    """The requested action is not allowed in the current step; the message says why."""
