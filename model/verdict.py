"""How an inspection ends: one enum for the analysis, the station, the log, the ticket and the console.

The values are the log's, the ticket's and the JSON's (``"NOT_ASSESSED"``): a contract, never renamed.
"""

from __future__ import annotations

from enum import StrEnum


class Verdict(StrEnum):
    """PASS, FAIL, REFER or NOT_ASSESSED from the analysis; ABORTED is the station's (ended before a verdict)."""

    PASS = "PASS"
    FAIL = "FAIL"
    REFER = "REFER"
    NOT_ASSESSED = "NOT_ASSESSED"
    ABORTED = "ABORTED"

    @property
    def words(self) -> str:
        """The verdict as the ticket and the console print it ("NOT ASSESSED")."""
        return self.value.replace("_", " ")

    @property
    def decided(self) -> bool:
        """True for PASS, FAIL and REFER: the analysis gave a verdict on the vehicle."""
        return self in DECIDED

    @classmethod
    def parse(cls, text: object) -> Verdict:
        """The verdict named by ``text``, in any case, with a space or an underscore ("not assessed").

        Raises ``ValueError`` naming the verdicts when it names none."""
        if isinstance(text, cls):
            return text
        try:
            return cls(str(text).strip().upper().replace(" ", "_"))
        except ValueError:
            raise ValueError(f"verdict {text!r}: use one of {', '.join(v.value for v in cls)}") from None


DECIDED = frozenset({Verdict.PASS, Verdict.FAIL, Verdict.REFER})
