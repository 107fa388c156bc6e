"""The vehicle's frame packer (flightstack.mavlink.fastpack) against pymavlink's, message by message."""

from __future__ import annotations

import inspect

import numpy as np
import pytest

from flightstack.mavlink import dialect
from flightstack.mavlink.fastpack import FramePacker

D = dialect.load()
#: struct format character -> a value drawer (seeded): full ranges, zeros often (MAVLink 2 strips trailing zeros)
RANGES = {"b": (-128, 127), "B": (0, 255), "h": (-2**15, 2**15 - 1), "H": (0, 2**16 - 1), "i": (-2**31, 2**31 - 1),
          "I": (0, 2**32 - 1), "q": (-2**63, 2**63 - 1), "Q": (0, 2**64 - 1)}


def message_classes():
    """Every message class of the vehicle's dialect (pymavlink's generated module)."""
    return sorted((c for _n, c in inspect.getmembers(D, inspect.isclass)
                   if issubclass(c, D.MAVLink_message) and c is not D.MAVLink_message and hasattr(c, "unpacker")
                   and c.__name__ not in ("MAVLink_bad_data", "MAVLink_unknown")), key=lambda c: c.id)


def draw(rng, fmt_char: str, zero: bool):
    if zero:
        return 0.0 if fmt_char in "fd" else 0
    if fmt_char in "fd":
        return float(np.float32(rng.normal(0, 100))) if fmt_char == "f" else float(rng.normal(0, 1e6))
    lo, hi = RANGES[fmt_char]
    return int(rng.integers(lo, hi, endpoint=True, dtype=np.int64 if fmt_char != "Q" else np.uint64))


def random_message(cls, rng, zero_tail: bool):
    """An instance of cls with seeded random field values (the trailing fields zero when zero_tail)."""
    types = dict(zip(cls.fieldnames, cls.fieldtypes, strict=True))
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))
    fmt = {"int8_t": "b", "uint8_t": "B", "int16_t": "h", "uint16_t": "H", "int32_t": "i", "uint32_t": "I",
           "int64_t": "q", "uint64_t": "Q", "float": "f", "double": "d", "char": "c",
           "uint8_t_mavlink_version": "B"}
    args = []
    ordered = list(cls.ordered_fieldnames)
    for name in cls.fieldnames:
        zero = zero_tail and ordered.index(name) >= len(ordered) // 2
        t = fmt[types[name]]
        n = lengths[name]
        if t == "c":
            text = b"" if zero else bytes(rng.integers(32, 127, size=int(rng.integers(1, max(2, n or 1) + 1))))
            args.append(text[: n or 1])
        elif n:
            args.append([draw(rng, t, zero) for _ in range(n)])
        else:
            args.append(draw(rng, t, zero))
    return cls(*args)


@pytest.mark.parametrize("signed", [False, True])
def test_every_message_of_the_dialect_frames_as_pymavlink_frames_it(signed):
    # GIVEN two MAVLink objects with the same ids (one packs with pymavlink, one with the packer)
    rng = np.random.default_rng(20261218)
    ref = D.MAVLink(None, srcSystem=42, srcComponent=1)
    ours = D.MAVLink(None, srcSystem=42, srcComponent=1)
    if signed:
        for mav in (ref, ours):
            mav.signing.secret_key = bytes(range(32))
            mav.signing.sign_outgoing = True
            mav.signing.timestamp = 123456789
            mav.signing.link_id = 3
    packer = FramePacker(ours)
    classes = message_classes()
    assert len(classes) > 200
    checked = 0
    for cls in classes:
        for zero_tail in (False, True):
            msg = random_message(cls, rng, zero_tail)
            # WHEN both frame it with the same sequence number
            want = msg.pack(ref)
            got = packer.pack(msg)
            # THEN the same bytes, and pymavlink parses ours back to the same fields
            assert got == want, cls.__name__
            checked += 1
            ref.seq = ours.seq = (ref.seq + 1) & 0xFF
    assert checked == 2 * len(classes)


def test_the_packed_frames_parse_back_with_pymavlink():
    rng = np.random.default_rng(7)
    mav = D.MAVLink(None, srcSystem=3, srcComponent=1)
    packer = FramePacker(mav)
    parser = D.MAVLink(None)
    for cls in message_classes():
        msg = random_message(cls, rng, zero_tail=False)
        frame = packer.pack(msg)
        back = parser.parse_char(frame)
        assert back is not None and back.get_type() == msg.get_type(), cls.__name__
        assert back.get_srcSystem() == 3


def test_an_all_zero_payload_keeps_one_byte_as_pymavlink_does():
    mav = D.MAVLink(None, srcSystem=1, srcComponent=1)
    msg = mav.attitude_encode(0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    frame = FramePacker(mav).pack(msg)
    assert frame == msg.pack(mav) and frame[1] == 1
