"""Per-station Ed25519 signing of seals (docs/log.md, "Anchors and signatures").

The station's private key lives in its data directory (``station-seal.key``, PEM, mode 0600) with the public
key beside it (``station-seal.pub``, hex of the 32 raw bytes). A seal is signed as
``b"tiltdeck-seal\\0" + f"{seq}\\0{hash}"``: the hash chains every earlier seal, the sequence number fixes
its place. A fleet (the office) plugs in by holding the public keys, or by replacing ``Signer`` with its own
(a key issued per station, an HSM): anything with ``sign(bytes) -> bytes`` and ``public_hex``.
``cryptography`` is optional at run time: without it seals are not signed and verification says so.
"""

from __future__ import annotations

import hashlib
import logging
import os
from pathlib import Path
from typing import Protocol

from .db import LogError

log = logging.getLogger(__name__)

KEY_FILE = "station-seal.key"
PUBLIC_FILE = "station-seal.pub"


class SealSigner(Protocol):
    public_hex: str

    def sign(self, message: bytes) -> bytes: ...


def seal_message(seq: int, seal_hash: str) -> bytes:
    return b"tiltdeck-seal\0" + f"{seq}\0{seal_hash}".encode("ascii")


def key_id(public_hex: str) -> str:
    """A short name of a public key: the first 16 hex digits of its SHA-256."""
    return hashlib.sha256(bytes.fromhex(public_hex)).hexdigest()[:16]


def available() -> bool:
    try:
        import cryptography.hazmat.primitives.asymmetric.ed25519  # noqa: F401
    except ImportError:
        return False
    return True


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


def _write_private(path: Path, data: bytes, mode: int) -> bool:
    """Write ``path`` whole or not at all (a temporary file linked into place); False if it already exists (a
    second station process made the key at the same moment: the caller loads that one)."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, mode)
    try:
        os.write(fd, data)
        os.fsync(fd)
    finally:
        os.close(fd)
    try:
        os.chmod(tmp, mode)
        os.link(tmp, path)
    except FileExistsError:
        return False
    finally:
        tmp.unlink(missing_ok=True)
    return True


def load_or_create(data_dir: str | os.PathLike[str]) -> Ed25519Signer | None:
    """The station key in ``data_dir`` (made on first use); None when cryptography is not installed."""
    if not available():
        log.warning("the cryptography package is not installed: seals are not signed")
        return None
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
            loaded = serialization.load_pem_private_key(path.read_bytes(), password=None)
            if not isinstance(loaded, Ed25519PrivateKey):
                raise LogError(f"{path} is not an Ed25519 key", "move it away; the station makes a new one")
            signer = Ed25519Signer(loaded)
        pub = d / PUBLIC_FILE
        if not pub.exists() or pub.read_text(encoding="ascii").strip() != signer.public_hex:
            tmp = pub.with_name(f".{pub.name}.{os.getpid()}.tmp")
            tmp.write_text(signer.public_hex + "\n", encoding="ascii")
            os.chmod(tmp, 0o644)
            os.replace(tmp, pub)  # whole or not at all: another process may be reading it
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
    if available() and text.startswith("-----BEGIN"):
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
