"""The anchor file: the seal chain written outside the database, one line per seal, append only.

``<log file>.anchor`` beside the SQLite log (the station data directory). The first line is a header (JSON:
``{"anchor": "tiltdeck-seals", "version": 1, "created_at", "public_key"}``), then one JSON line per seal:
``{"seq", "hash", "kind", "subject", "sealed_at", "sig", "late"}`` (``late``: anchored after the fact, at a
station start, because the station stopped between sealing and anchoring or the seal predates anchoring).
The station appends with O_APPEND and fsync after each seal commits. Verification compares it with the
database: a seal changed, removed or added behind the station's back shows as a difference (docs/log.md).
"""

from __future__ import annotations

import json
import logging
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .db import LogError
from .models import utcnow

log = logging.getLogger(__name__)

ANCHOR_SUFFIX = ".anchor"
MAGIC = "tiltdeck-seals"
FILE_MODE = 0o640


def anchor_path_for(db_path: str | os.PathLike[str]) -> Path:
    p = Path(db_path)
    return p.with_name(p.name + ANCHOR_SUFFIX)


@dataclass
class AnchorContents:
    header: dict[str, Any] | None
    entries: list[dict[str, Any]] = field(default_factory=list)
    bad_lines: list[int] = field(default_factory=list)  # 1-based line numbers that are not anchor entries

    @property
    def by_seq(self) -> dict[int, list[dict[str, Any]]]:
        out: dict[int, list[dict[str, Any]]] = {}
        for e in self.entries:
            out.setdefault(int(e["seq"]), []).append(e)
        return out


class AnchorFile:
    """Append-only anchor lines for one log."""

    def __init__(self, path: str | os.PathLike[str], public_key: str | None = None):
        self.path = Path(path)
        self.public_key = public_key

    def exists(self) -> bool:
        return self.path.is_file()

    def _open_append(self) -> int:
        new = not self.path.exists()
        try:
            fd = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, FILE_MODE)
        except OSError as exc:
            raise LogError(
                f"cannot write the seal anchor file {self.path}: {exc.strerror}",
                "check the data directory's owner and permissions",
            ) from None
        if new:
            os.chmod(self.path, FILE_MODE)
            header = {"anchor": MAGIC, "version": 1, "created_at": utcnow().isoformat(), "public_key": self.public_key}
            os.write(fd, (json.dumps(header, sort_keys=True) + "\n").encode("utf-8"))
        return fd

    def append(self, entries: list[dict[str, Any]]) -> None:
        """Append anchor lines and fsync (raises LogError if the file cannot be written)."""
        if not entries:
            return
        fd = self._open_append()
        try:
            data = "".join(json.dumps(e, sort_keys=True, separators=(",", ":")) + "\n" for e in entries)
            os.write(fd, data.encode("utf-8"))
            os.fsync(fd)
        except OSError as exc:
            raise LogError(f"cannot write the seal anchor file {self.path}: {exc.strerror}") from None
        finally:
            os.close(fd)

    def read(self) -> AnchorContents:
        try:
            lines = self.path.read_bytes().decode("utf-8", "replace").splitlines()
        except OSError as exc:
            raise LogError(f"cannot read the seal anchor file {self.path}: {exc.strerror}") from None
        out = AnchorContents(header=None)
        for n, line in enumerate(lines, 1):
            if not line.strip():
                continue
            try:
                obj = json.loads(line)
            except ValueError:
                out.bad_lines.append(n)
                continue
            if n == 1 and isinstance(obj, dict) and obj.get("anchor") == MAGIC:
                out.header = obj
            elif isinstance(obj, dict) and isinstance(obj.get("seq"), int) and isinstance(obj.get("hash"), str):
                out.entries.append(obj)
            else:
                out.bad_lines.append(n)
        return out

    def last_seq(self) -> int:
        if not self.exists():
            return 0
        return max((int(e["seq"]) for e in self.read().entries), default=0)
