"""MAVLink 2 frames of pymavlink's generated messages, bit for bit what `msg.pack(mav)` gives, at less cost.

pymavlink's `MAVLink_message._pack` builds a header object, a bytearray and two CRC objects per frame; a swarm of
vehicles sends tens of thousands of telemetry frames a second, and that is the largest share of its CPU. The
packer here takes each message class's own layout from pymavlink (its `unpacker` struct, `ordered_fieldnames`,
`array_lengths`, `fieldtypes`, `crc_extra`, `id`) once, and then per frame packs the payload with that struct,
strips the trailing zeros (MAVLink 2), prefixes the header and appends the CRC (fastcrc, pymavlink's own). Signed
links, MAVLink 1 and any class it cannot plan go through pymavlink itself. tests/test_fastpack.py checks every
message of the dialect against pymavlink, unsigned and signed.
"""

from __future__ import annotations

import operator
import struct
import sys

from fastcrc import crc16

#: MAVLink 2's start byte and header layout after it: len, incompat, compat, seq, sysid, compid, msgid (24 bits).
STX_V2 = 0xFD
_HEADER = struct.Struct("<BBBBBBBHB")
_CRC = struct.Struct("<H")
#: The CRC's initial value (X.25 / MCRF4XX).
CRC_INIT = 0xFFFF


def _values_getter(cls):
    """A function message -> the flat tuple of payload values in wire order (as the class's generated pack)."""
    names = list(cls.ordered_fieldnames)
    lengths = list(getattr(cls, "array_lengths", [0] * len(names)))
    types = dict(zip(cls.fieldnames, cls.fieldtypes, strict=True))
    if not any(lengths):
        getter = operator.attrgetter(*names)
        return getter if len(names) > 1 else (lambda m: (getter(m),))
    items = []
    for name, length in zip(names, lengths, strict=True):
        if not name.isidentifier():
            raise ValueError(f"field name {name!r}")
        if length and types[name] == "char":
            items.append(f"m._{name}_raw")  # pymavlink packs a char array from its raw bytes
        elif length:
            items.extend(f"m.{name}[{k}]" for k in range(length))
        else:
            items.append(f"m.{name}")
    # one expression per class, as pymavlink's generated pack() reads its fields (names from the class itself)
    return eval(f"lambda m: ({', '.join(items)},)")  # noqa: S307


class FramePacker:
    """Frames messages for one pymavlink MAVLink object (its ids, sequence and signing), as `msg.pack(mav)`."""

    def __init__(self, mav) -> None:
        self.mav = mav
        self._plans: dict[type, tuple | None] = {}
        #: the dialect module's wire protocol (pymavlink generates a module per version)
        self._v2 = float(getattr(sys.modules[type(mav).__module__], "WIRE_PROTOCOL_VERSION", "1.0")) == 2.0

    def _plan(self, cls) -> tuple | None:
        try:
            plan = (_values_getter(cls), cls.unpacker, cls.id, bytes([cls.crc_extra]))
        except (AttributeError, TypeError, ValueError):
            plan = None
        self._plans[cls] = plan
        return plan

    @property
    def frames_itself(self) -> bool:
        """Whether frames of this MAVLink object are plain unsigned MAVLink 2 (what this packer and the compiled
        telemetry, flightstack.mavlink.compiled, write themselves); else pymavlink frames them (signing, v1)."""
        return self._v2 and not self.mav.signing.sign_outgoing

    def pack(self, msg) -> bytes:
        """The frame of msg with the MAVLink object's ids and current sequence (the caller advances it)."""
        mav = self.mav
        if mav.signing.sign_outgoing or not self._v2:
            return msg.pack(mav)
        cls = type(msg)
        plan = self._plans.get(cls, False)
        if plan is False:
            plan = self._plan(cls)
        if plan is None:
            return msg.pack(mav)
        values, unpacker, msgid, extra = plan
        payload = unpacker.pack(*values(msg))
        stripped = payload.rstrip(b"\0") or payload[:1]
        header = _HEADER.pack(STX_V2, len(stripped), 0, 0, mav.seq, mav.srcSystem, mav.srcComponent,
                              msgid & 0xFFFF, msgid >> 16)
        body = header[1:] + stripped
        return header[:1] + body + _CRC.pack(crc16.mcrf4xx(body + extra, CRC_INIT))
