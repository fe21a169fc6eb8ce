"""The model's user-facing error base: ``ModelError`` carries ``user_message`` (what is wrong, what to do).

model imports nothing of ours, so it cannot derive from station.errors.UserFacingError; station/errors.py
registers ``ModelError`` there instead, and ``isinstance(exc, UserFacingError)`` holds for every model error.

ModelError
  UserInputError   bad input (model.inputs; ValueError): vehicle, catalogues, entries, recordings, ...
  SolverError      no equilibrium where one must exist (model.rollover; RuntimeError)
  TiltError        no static equilibrium on the deck at this angle (model.tilt; RuntimeError)
"""

from __future__ import annotations


class ModelError(Exception):
    """Base of the model's errors: ``user_message`` is shown to the operator without a traceback."""

    def __init__(self, message: str):
        super().__init__(message)
        self.user_message = message
