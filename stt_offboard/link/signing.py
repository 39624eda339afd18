"""MAVLink 2 message signing configuration (pure; the codec applies it to pymavlink).

MAVLink 2 signing appends link_id, a 48-bit timestamp and the first 6 bytes of
SHA-256(secret_key + frame) to each frame; receivers reject bad signatures and timestamps that
do not increase per (link_id, sysid, compid) stream (replay protection). pymavlink implements it
in ``MAVLink_message.sign_packet`` and ``MAVLink.check_signature``.

Time: the signing timestamp counts 10 µs units since 2015-01-01 00:00:00 UTC. pymavlink's
``mavutil.setup_signing`` reads ``time.time()``; we never read a clock: the caller gives the
initial wall time in ``SigningConfig.initial_unix_time_s`` and may advance it with
``MavlinkCodec.advance_signing_clock(unix_time_s)``. Between calls pymavlink increments the
timestamp by one per signed frame and raises it to the newest timestamp it accepted, so frames
stay strictly increasing. Tests pass a fixed time and get byte-identical frames.

A peer (PX4) accepts a *new* stream only if its timestamp is at most one minute behind the peer's
own signing clock, so flight use must pass a real UTC wall time.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

__all__ = [
    "KEY_LEN_BYTES",
    "SIGNING_EPOCH_UNIX_S",
    "SigningConfig",
    "SigningError",
    "load_key",
    "signing_timestamp",
]

KEY_LEN_BYTES = 32
SIGNING_EPOCH_UNIX_S = 1_420_070_400  # 2015-01-01T00:00:00Z
_TICKS_PER_S = 100_000  # 10 µs units
_TIMESTAMP_MAX = (1 << 48) - 1


class SigningError(ValueError):
    """A signing key or setting is invalid (names the file or field and the value)."""


def signing_timestamp(unix_time_s: float) -> int:
    """MAVLink signing timestamp (10 µs since 2015-01-01) for a UNIX time; clamped at 0."""
    if unix_time_s != unix_time_s or unix_time_s in (float("inf"), float("-inf")):
        raise SigningError(f"signing time must be finite, got {unix_time_s!r}")
    ticks = int((unix_time_s - SIGNING_EPOCH_UNIX_S) * _TICKS_PER_S)
    return min(max(ticks, 0), _TIMESTAMP_MAX)


def load_key(path: str | Path) -> bytes:
    """Read a 32-byte signing key from ``path``: 64 hex digits (whitespace ignored) or 32 raw bytes.

    Raises:
        SigningError: unreadable file, or content that is neither form (message names the file).
    """
    p = Path(path)
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise SigningError(f"cannot read signing key file {p}: {exc.strerror or exc}") from exc
    text = raw.strip()
    if len(text) == 2 * KEY_LEN_BYTES:
        try:
            return bytes.fromhex(text.decode("ascii"))
        except (UnicodeDecodeError, ValueError):
            pass  # 64 bytes that are not hex: fall through to the length error
    if len(raw) == KEY_LEN_BYTES:
        return raw
    raise SigningError(
        f"signing key file {p}: expected {KEY_LEN_BYTES} raw bytes or {2 * KEY_LEN_BYTES} hex "
        f"digits, got {len(raw)} bytes"
    )


@dataclass(frozen=True, slots=True)
class SigningConfig:
    """How one link signs and checks frames.

    ``require_signed``: drop every unsigned incoming frame (counted as rejected) except the ids in
    ``unsigned_allowed_msg_ids``. Without it, unsigned frames pass but frames that *carry* a
    signature must still verify (a wrong key is never accepted).
    """

    key: bytes = field(repr=False)
    link_id: int = 0
    initial_unix_time_s: float = float(SIGNING_EPOCH_UNIX_S)
    sign_outgoing: bool = True
    require_signed: bool = False
    unsigned_allowed_msg_ids: frozenset[int] = frozenset()

    def __post_init__(self) -> None:
        if not isinstance(self.key, bytes | bytearray) or len(self.key) != KEY_LEN_BYTES:
            n = len(self.key) if isinstance(self.key, bytes | bytearray) else type(self.key)
            raise SigningError(f"signing key must be {KEY_LEN_BYTES} bytes, got {n}")
        if not 0 <= self.link_id <= 255:
            raise SigningError(f"signing link_id must be 0..255, got {self.link_id}")
        signing_timestamp(self.initial_unix_time_s)  # validates finiteness

    @staticmethod
    def from_key_file(path: str | Path, **kwargs: object) -> SigningConfig:
        """Config with the key read by ``load_key(path)``; other fields as keyword arguments."""
        return SigningConfig(load_key(path), **kwargs)  # type: ignore[arg-type]
