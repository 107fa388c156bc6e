"""MAVLink 2 message signing: the key file, the receive-side check, and the outgoing configuration.

pymavlink signs outgoing frames well, but its receive path (MAVLink.check_signature) records a stream's
timestamp before it checks the signature, so one forged frame with a far-future timestamp locks the real
sender out. Our links therefore parse with pymavlink's generated parser *without* a key and hand every frame
to `SignatureChecker.check`, which verifies the signature first and only then touches any state.

Rules (MAVLink signing spec, PX4 `mavlink_sign_control`):
- a stream is (link id, sysid, compid) of the signature block; a timestamp must be newer than its stream's last
  one; a new stream may be at most one minute behind the local timestamp;
- with a key set, unsigned frames are accepted only for the messages PX4 accepts unsigned (`UNSIGNED_ALLOWED`);
  MAVLink 1 frames (which cannot be signed) likewise;
- the local timestamp only moves forward, and only on an authenticated frame.
Timestamps are in 10 us units since 2015-01-01 00:00 UTC.
"""

from __future__ import annotations

import enum
import hashlib
import hmac
import os
import stat
from pathlib import Path

#: Unix time of the signing epoch (2015-01-01 00:00:00 UTC), s.
SIGNING_EPOCH_UNIX_S = 1420070400
#: Signing timestamp units per second (10 us).
TIMESTAMP_UNITS_PER_S = 100_000
#: A new stream may start at most this far (s) behind the local timestamp.
NEW_STREAM_MAX_AGE_S = 60.0
KEY_BYTES = 32
#: Timestamps are 48-bit on the wire; one beyond this could not be sent (or would wrap to 0).
MAX_TIMESTAMP = (1 << 48) - 1
SIGNATURE_BLOCK_BYTES = 13
#: Streams remembered at most (each needs an authenticated frame to exist, so only key holders fill it).
MAX_STREAMS = 256
#: Message ids PX4 accepts unsigned while signing is on: HEARTBEAT, RADIO_STATUS, ADSB_VEHICLE, COLLISION.
UNSIGNED_ALLOWED = frozenset({0, 109, 246, 247})
_MAVLINK2_MARKER = 0xFD
_IFLAG_SIGNED = 0x01


class SigningKeyError(ValueError):
    """A signing key file that cannot be used."""


class Verdict(enum.Enum):
    """What the check decided about one frame; the rejections are counted under their value."""

    SIGNED = "signed_ok"
    UNSIGNED_ALLOWED = "unsigned_accepted"
    UNSIGNED = "rejected_unsigned"
    MAVLINK1 = "rejected_mavlink1"
    BAD_SIGNATURE = "rejected_bad_signature"
    REPLAYED = "rejected_replayed"
    TOO_OLD = "rejected_too_old"

    @property
    def accepted(self) -> bool:
        """The frame may be handled."""
        return self in (Verdict.SIGNED, Verdict.UNSIGNED_ALLOWED)

    @property
    def authenticated(self) -> bool:
        """The frame proves the sender holds the key (only such senders become telemetry peers)."""
        return self is Verdict.SIGNED


REJECTIONS = tuple(v for v in Verdict if not v.accepted)


def parse_key(data: bytes, source: str = "key") -> bytes:
    """A 32-byte key from 64 hex digits (surrounding whitespace allowed) or from exactly 32 raw bytes."""
    text = data.strip()
    if len(text) == 2 * KEY_BYTES:
        try:
            return bytes.fromhex(text.decode("ascii"))
        except (UnicodeDecodeError, ValueError):
            pass
    if len(data) == KEY_BYTES:
        return bytes(data)
    raise SigningKeyError(f"{source}: a signing key is 64 hexadecimal digits or 32 raw bytes "
                          f"(got {len(data)} bytes)")


def load_key_file(path: str | os.PathLike) -> bytes:
    """Read a key file (see parse_key) for --signing-key-file; SigningKeyError with the reason when it cannot be
    used, the all-zero key (which means "signing off") included."""
    p = Path(path)
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise SigningKeyError(f"cannot read signing key file {str(p)!r}: {exc.strerror or exc}") from None
    key = parse_key(data, f"signing key file {str(p)!r}")
    if not any(key):
        raise SigningKeyError(f"signing key file {str(p)!r} holds the all-zero key, which means no signing")
    return key


def key_option(path: str | None) -> bytes | None:
    """The key of a --signing-key-file option (None when the option was not given); SigningKeyError if bad."""
    return None if path is None else load_key_file(path)


def write_key_file(path: str | os.PathLike, key: bytes) -> None:
    """Write a key as 64 hex digits, readable by the owner only."""
    p = Path(path)
    fd = os.open(p, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, stat.S_IRUSR | stat.S_IWUSR)
    with os.fdopen(fd, "w") as f:
        f.write(key.hex() + "\n")


def unix_to_timestamp(unix_s: float) -> int:
    """A signing timestamp (10 us since 2015-01-01) from a Unix time, s."""
    return max(0, int((unix_s - SIGNING_EPOCH_UNIX_S) * TIMESTAMP_UNITS_PER_S))


def signature(key: bytes, frame_without_signature: bytes) -> bytes:
    """The 6-byte MAVLink 2 signature of a frame (header .. link id and timestamp included)."""
    return hashlib.sha256(key + frame_without_signature).digest()[:6]


class SignatureChecker:
    """One system's receive-side signing state: the key, the stream timestamps and the local timestamp.

    With no key (`key is None`) every frame is accepted, as an unsigned link is."""

    def __init__(self, key: bytes | None = None, local_timestamp: int = 0) -> None:
        self.key: bytes | None = None
        self.local_timestamp = int(local_timestamp)
        self.streams: dict[tuple[int, int, int], int] = {}
        self.set_key(key)

    @property
    def enabled(self) -> bool:
        """A key is set: signing is enforced."""
        return self.key is not None

    def set_key(self, key: bytes | None) -> None:
        """Use `key` (32 bytes; None or all zeros switch signing off); the stream table starts afresh."""
        if key is not None:
            if len(key) != KEY_BYTES:
                raise SigningKeyError(f"a signing key is {KEY_BYTES} bytes")
            if not any(key):  # the all-zero key means "no signing" (PX4, ArduPilot)
                key = None
        self.key = bytes(key) if key is not None else None
        self.streams.clear()

    def advance(self, timestamp: int) -> None:
        """Move the local timestamp forward to `timestamp` (never back, never past what 48 bits hold)."""
        if timestamp > self.local_timestamp:
            self.local_timestamp = min(int(timestamp), MAX_TIMESTAMP)

    def check(self, msg) -> Verdict:
        """Decide about one frame parsed by pymavlink (its `_msgbuf` is the whole frame as received)."""
        if self.key is None:
            return Verdict.SIGNED if getattr(msg, "_signed", False) else Verdict.UNSIGNED_ALLOWED
        buf = msg.get_msgbuf()
        msg_id = msg.get_msgId()
        if not buf or buf[0] != _MAVLINK2_MARKER:
            return Verdict.UNSIGNED_ALLOWED if msg_id in UNSIGNED_ALLOWED else Verdict.MAVLINK1
        if not (buf[2] & _IFLAG_SIGNED) or len(buf) < SIGNATURE_BLOCK_BYTES + 12:
            return Verdict.UNSIGNED_ALLOWED if msg_id in UNSIGNED_ALLOWED else Verdict.UNSIGNED
        if not hmac.compare_digest(signature(self.key, bytes(buf[:-6])), bytes(buf[-6:])):
            return Verdict.UNSIGNED_ALLOWED if msg_id in UNSIGNED_ALLOWED else Verdict.BAD_SIGNATURE
        link_id = buf[-13]
        timestamp = int.from_bytes(buf[-12:-6], "little")
        stream = (link_id, msg.get_srcSystem(), msg.get_srcComponent())
        last = self.streams.get(stream)
        if last is not None:
            if timestamp <= last:
                return Verdict.REPLAYED
        elif timestamp + int(NEW_STREAM_MAX_AGE_S * TIMESTAMP_UNITS_PER_S) < self.local_timestamp:
            return Verdict.TOO_OLD
        elif len(self.streams) >= MAX_STREAMS:
            self.streams.pop(min(self.streams, key=self.streams.__getitem__))
        self.streams[stream] = timestamp
        self.advance(timestamp)
        return Verdict.SIGNED


def configure_outgoing(mav, key: bytes | None, link_id: int) -> None:
    """Make a pymavlink MAVLink object sign what it packs with `key` (None: send unsigned)."""
    mav.signing.secret_key = key
    mav.signing.link_id = link_id & 0xFF
    mav.signing.sign_outgoing = key is not None


def lift_outgoing_timestamp(mav, timestamp: int) -> None:
    """Keep a sender's next signing timestamp at least `timestamp` (it also rises by one per frame)."""
    if timestamp > mav.signing.timestamp:
        mav.signing.timestamp = min(int(timestamp), MAX_TIMESTAMP)
