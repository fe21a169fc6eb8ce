"""The station seal key is made whole, once, by one of several threads, and on a file system without hard links
(issue 14, the log items; station.log.signing)."""

from __future__ import annotations

import contextlib
import errno
import os
import threading
from pathlib import Path

import pytest

from station.log import signing
from station.log.db import LogError


def _mode(p: Path) -> int:
    return p.stat().st_mode & 0o777


@pytest.mark.parametrize("err", [errno.EPERM, errno.ENOTSUP, errno.ENOSYS])
def test_a_file_system_without_hard_links_still_gets_its_key(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture, err: int
) -> None:
    def no_link(src: object, dst: object) -> None:
        raise OSError(err, os.strerror(err))

    monkeypatch.setattr(signing.os, "link", no_link)
    made = signing.load_or_create(tmp_path)
    assert made is not None
    key = tmp_path / signing.KEY_FILE
    assert _mode(key) == 0o600 and "no hard links" in caplog.text
    assert [p.name for p in tmp_path.iterdir() if p.name.endswith(".tmp")] == []  # no temporary file left
    again = signing.load_or_create(tmp_path)  # the next start loads the same key
    assert again is not None and again.public_hex == made.public_hex
    assert signing.read_public(tmp_path / signing.PUBLIC_FILE) == made.public_hex


def test_a_key_cut_short_is_refused_with_what_to_do(tmp_path: Path) -> None:
    (tmp_path / signing.KEY_FILE).write_bytes(b"-----BEGIN PRIVATE KEY-----\nMC4CAQAwBQYDK2Vw")
    os.chmod(tmp_path / signing.KEY_FILE, 0o600)
    with pytest.raises(LogError, match="cannot be read as a key") as exc:
        signing.load_or_create(tmp_path)
    assert "move it away" in exc.value.user_message


def test_two_threads_making_the_key_at_once_end_with_one_key_they_both_use(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Both threads write their temporary file before either links it into place (a barrier in fsync): each has
    its own, and the thread whose link wins signs with the key the file holds (the other loads it)."""
    names: list[str] = []
    real_open, real_fsync = os.open, os.fsync
    both_written = threading.Barrier(2, timeout=30)

    def open_(path: object, flags: int, mode: int = 0o777) -> int:
        if str(path).endswith(".tmp") and signing.KEY_FILE in str(path):
            names.append(str(path))
        return real_open(path, flags, mode)  # type: ignore[arg-type]

    waited: set[str] = set()

    def fsync(fd: int) -> None:
        real_fsync(fd)
        me = threading.current_thread().name
        if me.startswith("maker") and me not in waited:  # the first fsync: the key's temporary file
            waited.add(me)
            with contextlib.suppress(threading.BrokenBarrierError):
                both_written.wait()

    monkeypatch.setattr(signing.os, "open", open_)
    monkeypatch.setattr(signing.os, "fsync", fsync)
    out: dict[str, object] = {}

    def make(name: str) -> None:
        try:
            out[name] = signing.load_or_create(tmp_path)
        except Exception as exc:  # noqa: BLE001 - reported below
            out[name] = exc

    threads = [threading.Thread(target=make, args=(f"maker-{i}",), name=f"maker-{i}") for i in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(60)
    assert len(set(names)) == len(names) == 2, names  # a temporary file each
    signers = list(out.values())
    assert all(isinstance(s, signing.Ed25519Signer) for s in signers), signers
    on_disk = signing.load_or_create(tmp_path)
    assert on_disk is not None
    # whichever made it: every thread signs with the key the file holds
    assert {s.public_hex for s in signers if isinstance(s, signing.Ed25519Signer)} == {on_disk.public_hex}
    assert [p.name for p in tmp_path.iterdir() if p.name.endswith(".tmp")] == []
