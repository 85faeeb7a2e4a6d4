"""Message authentication for one experiment: HMAC-SHA256 over a canonical form (pure, no ROS).

On a shared DDS domain anyone can publish on ``hive/sortie`` and ``swarm/upload``. The
launcher creates a per-run secret (:func:`create_key_file`: 32 random bytes, hex, in a
file readable by its owner only) and hands its path to every node of the experiment;
each broadcast and upload then carries ``HMAC-SHA256(key, canonical(kind, fields))``
(:func:`sign`), and a receiver accepts a message only when :func:`verify` says the tag
fits. What the tag covers is every field of the message except the tag itself and the
header's stamp, as the receiver sees it on the wire (so units or float rounding cannot
differ between the signer and the checker).

The canonical form (:func:`canonical_bytes`) is a byte string that two processes build
identically from the same values: the message kind, then the fields sorted by name,
each as ``name=<type tag>:<value>``; integers in decimal, floats as the hexadecimal
form of their IEEE-754 double (``float.hex``: exact, no rounding), strings as UTF-8 in
hex, bools as 0/1, and sequences of numbers as the bytes of a little-endian float64 /
int64 array in hex. Python's :mod:`hmac` and :mod:`hashlib` do the cryptography.

What this protects against and what it does not: docs/SECURITY.md.
"""

from __future__ import annotations

import hashlib
import hmac
import os
import secrets
import stat

import numpy as np

KEY_BYTES = 32
TAG_HEX_LENGTH = 64          # a SHA-256 digest in hex


class SigningError(ValueError):
    """A key file that cannot be used, or a value the canonical form does not cover (a
    ``ValueError``: a node given a bad ``key_file`` exits 2 with this one line)."""


def _encode_value(value) -> str:
    if isinstance(value, bool) or isinstance(value, np.bool_):
        return f"b:{int(bool(value))}"
    if isinstance(value, (int, np.integer)):
        return f"i:{int(value)}"
    if isinstance(value, (float, np.floating)):
        return f"f:{float(value).hex()}"
    if isinstance(value, str):
        return f"s:{value.encode('utf-8').hex()}"
    if isinstance(value, (bytes, bytearray)):
        return f"y:{bytes(value).hex()}"
    arr = np.asarray(value)
    if arr.dtype.kind in "iu":
        return f"I:{np.ascontiguousarray(arr, dtype='<i8').reshape(-1).tobytes().hex()}"
    if arr.dtype.kind == "f":
        return f"F:{np.ascontiguousarray(arr, dtype='<f8').reshape(-1).tobytes().hex()}"
    raise SigningError(f"cannot sign a value of type {type(value).__name__}")


def canonical_bytes(kind: str, fields: dict) -> bytes:
    """The canonical byte form of a message of ``kind`` with ``fields`` (name -> value)."""
    parts = [f"kind={kind}"]
    for name in sorted(fields):
        parts.append(f"{name}={_encode_value(fields[name])}")
    return "\n".join(parts).encode("ascii")


def sign(key: bytes, kind: str, fields: dict) -> str:
    """The hex HMAC-SHA256 tag of the message."""
    return hmac.new(key, canonical_bytes(kind, fields), hashlib.sha256).hexdigest()


def verify(key: bytes, kind: str, fields: dict, tag: str) -> bool:
    """True when ``tag`` is the message's tag under ``key`` (constant-time comparison)."""
    if not isinstance(tag, str) or len(tag) != TAG_HEX_LENGTH:
        return False
    return hmac.compare_digest(sign(key, kind, fields), tag)


def create_key_file(path: str) -> bytes:
    """Create ``path`` holding a new random key (hex), readable and writable by its owner
    only (mode 0600, created that way, never widened); refuses to overwrite a file."""
    key = secrets.token_bytes(KEY_BYTES)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "w", encoding="ascii") as fh:
        fh.write(key.hex() + "\n")
        fh.flush()
        os.fsync(fh.fileno())
    return key


def load_key_file(path: str) -> bytes:
    """The key in ``path``; :class:`SigningError` naming the file when it is missing, not a
    key, or readable by others than its owner."""
    try:
        st = os.stat(path)
    except OSError as exc:
        raise SigningError(f"{path}: cannot read the key file ({exc.strerror})") from None
    if not stat.S_ISREG(st.st_mode):
        raise SigningError(f"{path}: the key file is not a regular file")
    if st.st_mode & 0o077:
        raise SigningError(f"{path}: the key file is readable by others (mode {stat.S_IMODE(st.st_mode):04o}); "
                           f"it must be 0600")
    with open(path, "rb") as fh:
        raw = fh.read(4 * KEY_BYTES)
    try:
        key = bytes.fromhex(raw.decode("ascii").strip())
    except (UnicodeDecodeError, ValueError):
        raise SigningError(f"{path}: not a key file (expected {2 * KEY_BYTES} hex digits)") from None
    if len(key) != KEY_BYTES:
        raise SigningError(f"{path}: not a key file (expected {2 * KEY_BYTES} hex digits, got {2 * len(key)})")
    return key


def load_key(path: str) -> bytes | None:
    """:func:`load_key_file` for a node's ``key_file`` parameter; None when it is empty
    (unsigned messages)."""
    return load_key_file(path) if path else None
