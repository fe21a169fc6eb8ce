"""Per-station Ed25519 signing of seals (docs/log.md, "Anchors and signatures").

The station's private key lives in its data directory (``station-seal.key``, PEM, mode 0600) with the public
key beside it (``station-seal.pub``, hex of the 32 raw bytes). A seal is signed as
``b"tiltdeck-seal\\0" + f"{seq}\\0{hash}"``: the hash chains every earlier seal, the sequence number fixes
its place. A fleet (the office) plugs in by holding the public keys, or by replacing ``Signer`` with its own
(a key issued per station, an HSM): anything with ``sign(bytes) -> bytes`` and ``public_hex``.
``cryptography`` is optional at run time: without it seals are not signed and verification says so.
"""

from __future__ import annotations

import errno
import hashlib
import logging
import os
import secrets
import threading
from pathlib import Path
from typing import Protocol

from .db import LogError

log = logging.getLogger(__name__)

KEY_FILE = "station-seal.key"
PUBLIC_FILE = "station-seal.pub"
# link(2) refused by a file system that has no hard links (vfat: EPERM; others: ENOTSUP, ENOSYS, EMLINK)
NO_HARD_LINKS = frozenset({errno.EPERM, errno.ENOTSUP, errno.EOPNOTSUPP, errno.ENOSYS, errno.EMLINK})


class SealSigner(Protocol):
    public_hex: str

    def sign(self, message: bytes) -> bytes: ...


def seal_message(seq: int, seal_hash: str) -> bytes:
    return b"tiltdeck-seal\0" + f"{seq}\0{seal_hash}".encode("ascii")


def key_id(public_hex: str) -> str:
    """A short name of a public key: the first 16 hex digits of its SHA-256."""
    return hashlib.sha256(bytes.fromhex(public_hex)).hexdigest()[:16]


class Ed25519Signer:
    """The station's own key (cryptography's Ed25519)."""

    def __init__(self, private_key: object):
        from cryptography.hazmat.primitives import serialization
        from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey

        assert isinstance(private_key, Ed25519PrivateKey)
        self._key = private_key
        raw = private_key.public_key().public_bytes(serialization.Encoding.Raw, serialization.PublicFormat.Raw)
        self.public_hex = raw.hex()

    def sign(self, message: bytes) -> bytes:
        return self._key.sign(message)


def _tmp_beside(path: Path, data: bytes, mode: int) -> Path:
    """A new temporary file beside ``path`` holding ``data`` (its name is this process's and thread's own, made
    with O_EXCL: two threads or processes writing the same file never share one)."""
    while True:
        tmp = path.with_name(f".{path.name}.{os.getpid()}.{threading.get_ident()}.{secrets.token_hex(4)}.tmp")
        try:
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, mode)
        except FileExistsError:
            continue
        break
    try:
        os.write(fd, data)
        os.fsync(fd)
        os.fchmod(fd, mode)
    except BaseException:
        os.close(fd)
        tmp.unlink(missing_ok=True)
        raise
    os.close(fd)
    return tmp


def _write_private(path: Path, data: bytes, mode: int) -> bool:
    """Write ``path`` whole or not at all (a temporary file linked into place); False if it already exists (a
    second station process or thread made the key at the same moment: the caller loads that one). On a file
    system without hard links (FAT, some network shares) the file is created in place with O_EXCL instead."""
    tmp = _tmp_beside(path, data, mode)
    try:
        os.link(tmp, path)
    except FileExistsError:
        return False
    except OSError as exc:
        if exc.errno not in NO_HARD_LINKS:
            raise
        log.warning("%s: the file system has no hard links (%s): the key is written in place", path.parent, exc)
        return _create_in_place(path, data, mode)
    finally:
        tmp.unlink(missing_ok=True)
    return True


def _create_in_place(path: Path, data: bytes, mode: int) -> bool:
    """``path`` created with O_EXCL and written in one call (False: it exists). A crash while writing can leave
    it short: loading it then says so (``load_or_create``)."""
    try:
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, mode)
    except FileExistsError:
        return False
    try:
        if os.write(fd, data) != len(data):
            raise OSError(errno.ENOSPC, "the key file was written short")
        os.fsync(fd)
    except OSError:
        os.close(fd)
        path.unlink(missing_ok=True)
        raise
    os.close(fd)
    return True


def load_or_create(data_dir: str | os.PathLike[str]) -> Ed25519Signer:
    """The station key in ``data_dir`` (made on first use)."""
    from cryptography.hazmat.primitives import serialization
    from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey

    d = Path(data_dir)
    path = d / KEY_FILE
    try:
        made = None
        if not path.exists():
            key = Ed25519PrivateKey.generate()
            pem = key.private_bytes(
                serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8, serialization.NoEncryption()
            )
            if _write_private(path, pem, 0o600):
                made = Ed25519Signer(key)
                log.info("station seal key made: %s (key id %s)", path, key_id(made.public_hex))
        if made is not None:
            signer = made
        else:
            mode = path.stat().st_mode & 0o777
            if mode & 0o077:
                os.chmod(path, 0o600)
                log.warning("station seal key %s was readable by others (%o): now 0600", path, mode)
            try:
                loaded = serialization.load_pem_private_key(path.read_bytes(), password=None)
            except ValueError as exc:  # cut short (a crash while it was written in place), or not a key at all
                raise LogError(
                    f"the station seal key {path} cannot be read as a key ({exc})",
                    "move it away (the station makes a new key; keep the old station-seal.pub to verify old seals)",
                ) from None
            if not isinstance(loaded, Ed25519PrivateKey):
                raise LogError(f"{path} is not an Ed25519 key", "move it away; the station makes a new one")
            signer = Ed25519Signer(loaded)
        pub = d / PUBLIC_FILE
        if not pub.exists() or pub.read_text(encoding="ascii").strip() != signer.public_hex:
            tmp = _tmp_beside(pub, (signer.public_hex + "\n").encode("ascii"), 0o644)
            try:
                os.replace(tmp, pub)  # whole or not at all: another process may be reading it
            finally:
                tmp.unlink(missing_ok=True)
        return signer
    except (OSError, ValueError) as exc:
        raise LogError(
            f"cannot use the station seal key {path}: {exc}", "check the data directory's owner and permissions"
        ) from None


def read_public(path: str | os.PathLike[str]) -> str:
    """A public key file: hex of the 32 raw bytes (station-seal.pub), or the private key file (its public half)."""
    p = Path(path)
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise LogError(f"cannot read the public key {p}: {exc.strerror}") from None
    text = data.decode("ascii", "replace").strip()
    if len(text) == 64 and all(c in "0123456789abcdefABCDEF" for c in text):
        return text.lower()
    if text.startswith("-----BEGIN"):
        from cryptography.hazmat.primitives import serialization
        from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey

        try:
            key = serialization.load_pem_private_key(data, password=None)
        except ValueError:
            key = None
        if isinstance(key, Ed25519PrivateKey):
            return Ed25519Signer(key).public_hex
    raise LogError(f"{p} is not a station public key", "give station-seal.pub (64 hex digits)")


def verify_signature(public_hex: str, message: bytes, signature_hex: str) -> bool:
    """True if ``signature_hex`` is the key's signature of ``message`` (False on any malformed input)."""
    from cryptography.exceptions import InvalidSignature
    from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PublicKey

    try:
        Ed25519PublicKey.from_public_bytes(bytes.fromhex(public_hex)).verify(bytes.fromhex(signature_hex), message)
    except (InvalidSignature, ValueError):
        return False
    return True
