"""The supervisor PIN: a salted scrypt hash in the station's data directory, with a retry limit.

The PIN guards the Calibration screen. It is set by a supervisor with `station supervisor set-pin` (never by the
first person to type one in the console). Wrong PINs are counted in the same file: after ``MAX_TRIES`` in a row
the PIN is refused for ``LOCKOUT_S`` seconds, also across console restarts.

The data directory is ``[station] data_dir``, else ``$TILTDECK_DATA_DIR``, else ``~/.local/share/tiltdeck``
(``$XDG_DATA_HOME/tiltdeck``): never the working directory, so a checkout stays clean.
"""

from __future__ import annotations

import hashlib
import hmac
import json
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from station.errors import UserFacingError

PIN_FILE = "supervisor-pin"
MAX_TRIES = 3  # wrong PINs in a row before the lockout
LOCKOUT_S = 300.0  # wall seconds the PIN is refused after MAX_TRIES wrong ones
_SCRYPT = {"n": 2**14, "r": 8, "p": 1}


class PinError(ValueError, UserFacingError):
    """The PIN cannot be set or checked; ``user_message`` says why and what to do."""

    def __init__(self, message: str):
        super().__init__(message)
        self.user_message = message


def station_data_dir(configured: str = "") -> Path:
    """The station's data directory (see the module doc): ``configured`` first, then the environment."""
    if configured.strip():
        return Path(configured).expanduser()
    env = os.environ.get("TILTDECK_DATA_DIR", "").strip()
    if env:
        return Path(env).expanduser()
    base = os.environ.get("XDG_DATA_HOME", "").strip() or str(Path.home() / ".local" / "share")
    return Path(base) / "tiltdeck"


def check_pin_format(pin: str) -> None:
    if not (pin.isdigit() and 4 <= len(pin) <= 12):
        raise PinError("the PIN must be 4 to 12 digits")


class PinStore:
    """The supervisor PIN file (JSON, mode 0600): scheme, salt, hash, and the count of wrong tries."""

    def __init__(self, data_dir: Path, clock: Callable[[], float] = time.time):
        self.path = Path(data_dir) / PIN_FILE
        self.clock = clock

    @property
    def is_set(self) -> bool:
        return self.path.exists()

    @staticmethod
    def _hash(pin: str, salt: bytes) -> bytes:
        return hashlib.scrypt(pin.encode("utf-8"), salt=salt, dklen=32, **_SCRYPT)

    def _read(self) -> dict[str, Any]:
        try:
            data = json.loads(self.path.read_text(encoding="utf-8"))
            if not isinstance(data, dict) or data.get("scheme") != "scrypt":
                raise ValueError("not a scrypt PIN record")
            bytes.fromhex(str(data["salt"]))
            bytes.fromhex(str(data["hash"]))
            return data
        except FileNotFoundError:
            raise PinError(
                f"no supervisor PIN is set ({self.path}): a supervisor runs `station supervisor set-pin`"
            ) from None
        except (OSError, ValueError, KeyError) as exc:
            raise PinError(
                f"the PIN file {self.path} is unreadable ({exc}): a supervisor sets it again with "
                "`station supervisor set-pin --force`"
            ) from None

    def _write(self, data: dict[str, Any]) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        tmp = self.path.with_suffix(".tmp")
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            json.dump(data, f)
        tmp.replace(self.path)

    def set_pin(self, pin: str) -> None:
        """Store ``pin`` (4-12 digits) salted and hashed; clears the wrong-try count."""
        check_pin_format(pin)
        salt = os.urandom(16)
        self._write(
            {"scheme": "scrypt", **_SCRYPT, "salt": salt.hex(), "hash": self._hash(pin, salt).hex(), "failures": 0}
        )

    def locked_for_s(self) -> float:
        """Seconds the PIN is still refused after too many wrong tries (0 when it may be tried)."""
        data = self._read()
        until = float(data.get("locked_until", 0.0) or 0.0)
        return max(0.0, until - self.clock())

    def check(self, pin: str) -> bool:
        """True when ``pin`` matches. A wrong PIN counts; the MAX_TRIES-th in a row locks it for LOCKOUT_S.
        PinError while locked or when the file is missing or unreadable."""
        data = self._read()
        wait = float(data.get("locked_until", 0.0) or 0.0) - self.clock()
        if wait > 0:
            raise PinError(f"too many wrong PINs: try again in {wait / 60:.0f} min ({wait:.0f} s)")
        ok = hmac.compare_digest(self._hash(pin, bytes.fromhex(data["salt"])), bytes.fromhex(data["hash"]))
        failures = 0 if ok else int(data.get("failures", 0) or 0) + 1
        data["failures"] = failures
        if failures >= MAX_TRIES:
            data["failures"] = 0
            data["locked_until"] = self.clock() + LOCKOUT_S
        elif ok:
            data.pop("locked_until", None)
        self._write(data)
        return ok

    def tries_left(self) -> int:
        return max(0, MAX_TRIES - int(self._read().get("failures", 0) or 0))
