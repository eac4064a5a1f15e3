"""MAVLink 2 message signing: key files and the pymavlink signing set-up.

A key file holds the 32-byte secret, either as 32 raw bytes or as 64 hexadecimal digits on one
line (what :func:`write_key` writes). Anything else is refused with one line: a key that is
silently mangled would make every command fail later with nothing but missing ACKs.

Signing timestamps are in units of 10 microseconds since 2015-01-01 00:00 UTC (the MAVLink
specification); a receiver refuses a stream whose timestamps go backwards (replay protection).
"""

from __future__ import annotations

import os
import secrets
import time
from pathlib import Path

from ..vehicle import VehicleError

KEY_BYTES = 32
EPOCH_2015 = 1420070400  # s, Unix time of 2015-01-01 00:00 UTC


class SigningError(VehicleError):
    """A key file that cannot be used (one line)."""


def load_key(path: str | os.PathLike) -> bytes:
    """The 32-byte secret in ``path`` (raw or 64 hex digits)."""
    p = Path(path)
    try:
        data = p.read_bytes()
    except OSError as e:
        raise SigningError(f"signing key file {p}: cannot read: {e.strerror or e}") from None
    if len(data) == KEY_BYTES:
        return bytes(data)
    try:
        text = data.decode("ascii").strip()
    except UnicodeDecodeError:
        text = ""
    if len(text) == 2 * KEY_BYTES:
        try:
            return bytes.fromhex(text)
        except ValueError:
            pass
    raise SigningError(f"signing key file {p}: expected 32 raw bytes or 64 hex digits, got {len(data)} bytes "
                       "of something else (make one with scmp-sim sitl --new-key FILE)")


def write_key(path: str | os.PathLike, key: bytes | None = None) -> bytes:
    """Write a (new random) key as 64 hex digits, readable by the owner only; returns it."""
    key = secrets.token_bytes(KEY_BYTES) if key is None else bytes(key)
    if len(key) != KEY_BYTES:
        raise SigningError(f"a signing key has {KEY_BYTES} bytes, got {len(key)}")
    p = Path(path)
    try:
        fd = os.open(p, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        with os.fdopen(fd, "w") as f:
            f.write(key.hex() + "\n")
    except OSError as e:
        raise SigningError(f"signing key file {p}: cannot write: {e.strerror or e}") from None
    return key


def timestamp_now() -> int:
    """The current signing timestamp (10 us units since 2015-01-01)."""
    return int((time.time() - EPOCH_2015) * 100_000)


def setup_signing(mav, key: bytes, link_id: int = 0, allow_unsigned: frozenset[int] = frozenset()) -> None:
    """Sign everything ``mav`` (a pymavlink ``MAVLink`` codec) sends and accept only messages
    with a good signature, except the message ids in ``allow_unsigned`` (MAVLink suggests
    RADIO_STATUS from the local radio). Rejections are counted by pymavlink in
    ``mav.signing.reject_count`` (bad or missing signature) and ``badsig_count``."""
    if len(key) != KEY_BYTES:
        raise SigningError(f"a signing key has {KEY_BYTES} bytes, got {len(key)}")
    s = mav.signing
    s.secret_key = bytes(key)
    s.link_id = int(link_id) & 0xFF
    s.timestamp = max(int(s.timestamp), timestamp_now())
    s.sign_outgoing = True
    allowed = frozenset(int(m) for m in allow_unsigned)
    s.allow_unsigned_callback = lambda _mav, msg_id: msg_id in allowed
