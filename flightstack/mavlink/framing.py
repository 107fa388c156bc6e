"""MAVLink 2 framing of the vehicle's telemetry messages, byte for byte pymavlink's, without its per-frame objects.

pymavlink's `MAVLink_message._pack` builds a header object, strips the payload's trailing zeros one byte at a
time in Python and runs the CRC through two helper objects: ~3 us a frame, most of a telemetry frame's cost at
100x real time (~800 frames per sim second on the two default links). `fast_framing` gives one message object
(a stream's own, refilled every time) a `_pack` that frames it the same way in a few C calls: the payload still
comes from the generated class's `pack` (its struct), the CRC from the fastcrc function pymavlink itself uses.
Signed frames (and MAVLink 1) go through pymavlink's own `_pack`. The message's `get_msgbuf()` is the last frame;
its `_header`, `_payload` and `_crc` are left as built (nothing reads them on an outgoing message).
"""

from __future__ import annotations

import struct
from types import ModuleType

#: MAVLink 2 header after the start byte: len, incompat_flags, compat_flags, seq, sysid, compid, msgid (24 bit).
_HEADER = struct.Struct("<BBBBBBHB")
_CRC = struct.Struct("<H")
_MAGIC_V2 = b"\xfd"
#: The CRC's initial value (CRC-16/MCRF4XX, X.25).
_CRC_INIT = 0xFFFF


def fast_framing(msg, dialect: ModuleType):
    """msg (a message of the dialect) framed by this module's packer from now on; msg itself, for chaining. A dialect
    without fastcrc, or not generated for MAVLink 2, leaves msg to pymavlink."""
    crc16 = getattr(dialect, "mcrf4xx", None)
    if crc16 is None or str(getattr(dialect, "WIRE_PROTOCOL_VERSION", "")) != "2.0":
        return msg
    base_pack = dialect.MAVLink_message._pack
    header_pack = _HEADER.pack
    crc_pack = _CRC.pack
    msgid = msg._header.msgId
    id_low, id_high = msgid & 0xFFFF, msgid >> 16
    extra = bytes((msg.crc_extra,))  # what the generated pack passes as crc_extra

    def _pack(mav, crc_extra: int, payload: bytes, force_mavlink1: bool = False) -> bytes:
        if force_mavlink1 or mav.signing.sign_outgoing or crc_extra != extra[0]:
            return base_pack(msg, mav, crc_extra, payload, force_mavlink1=force_mavlink1)
        body = payload.rstrip(b"\x00") or payload[:1]  # MAVLink 2 truncates trailing zeros, keeping one byte
        covered = header_pack(len(body), 0, 0, mav.seq, mav.srcSystem, mav.srcComponent, id_low, id_high) + body
        frame = _MAGIC_V2 + covered + crc_pack(crc16(covered + extra, _CRC_INIT))
        msg._msgbuf = frame
        return frame

    msg._pack = _pack  # an instance attribute: the generated pack's self._pack finds it before the class's
    return msg


__all__ = ["fast_framing"]
