"""The project's one user-facing error base, and the station's error tree.

``UserFacingError`` is the one test for "show this to the operator, no traceback":
``isinstance(exc, UserFacingError)``, then ``exc.user_message`` says what is wrong and what to do. The layers
below the station cannot import it, so each has its own base, registered here as a virtual subclass:

  drivers.errors.DeviceError   every device driver's error (device, user_message)
  model.errors.ModelError      every model error (model.inputs.UserInputError and its loaders, SolverError,
                               TiltError); sim's input errors derive from UserInputError

The station's and the console's own errors derive from it (StationError, or UserFacingError beside their builtin
base, e.g. ``class PinError(ValueError, UserFacingError)``). tests/test_errors.py walks every exception class of
the project and checks it is one of these or on its short list of internal exceptions.

StationError
  SafetyTrip     a safety guard stopped the deck (carries the trip)
  InputError     bad input from the operator, a config file or a scenario
  SequenceError  an action that the inspection's current step does not allow
"""

from __future__ import annotations

from abc import ABC
from typing import Any

from drivers.errors import DeviceError
from model.errors import ModelError


class UserFacingError(ABC):  # noqa: B024 - a marker base with an attribute contract, no abstract method
    """An error the operator reads: ``user_message`` (str, non-empty) says what is wrong and what to do.

    Derive from it beside an exception base, or ``UserFacingError.register(Base)`` a base that cannot import
    the station (drivers, model)."""

    user_message: str


UserFacingError.register(DeviceError)
UserFacingError.register(ModelError)


def user_message_of(exc: BaseException) -> str | None:
    """The operator's message of ``exc`` (None: not a user-facing error, a bug to log with its traceback)."""
    return exc.user_message if isinstance(exc, UserFacingError) and exc.user_message else None


class StationError(Exception, UserFacingError):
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
