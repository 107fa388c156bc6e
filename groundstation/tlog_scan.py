"""The fast path of `groundstation import`: a .tlog's framing walked and checked in compiled code, payloads decoded
with numpy.

A .tlog record is an 8-byte big-endian time stamp (us since the Unix epoch, groundstation.tlog.STAMP) followed by one
MAVLink frame: v2 (STX 0xFD, 10-byte header, payload, 2-byte CRC, 13-byte signature when incompat flag 0x01 is set)
or v1 (STX 0xFE, 6-byte header, payload, CRC). `scan_records` walks the records in a numba kernel, checks each
frame's X.25 CRC with the CRC_EXTRA of pymavlink's generated ardupilotmega dialect (a superset of common; a message
id it does not know cannot be checked and is kept as an unknown kind) and stops at the first damaged record,
reporting its byte offset. `decode` turns the payloads of one message id into a numpy structured array with the
field layout of pymavlink's generated class (MAVLink 2 trailing-zero truncation undone by zero padding).
pymavlink stays the reference: tests compare this decode with pymavlink's, field by field.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numba import njit

__all__ = ["Dialect", "Records", "decode", "dialect", "message_dtype", "scan_records"]

#: Bytes of the time stamp before each frame.
STAMP_BYTES = 8
STX_V2 = 0xFD
STX_V1 = 0xFE
#: Header bytes after STX (v2: len, incompat, compat, seq, sysid, compid, msgid x3; v1: len, seq, sysid, compid,
#: msgid), CRC bytes, signature bytes (v2, incompat flag 0x01).
V2_HEADER = 9
V1_HEADER = 5
CRC_BYTES = 2
SIGNATURE_BYTES = 13
INCOMPAT_SIGNED = 0x01
#: Message ids the CRC table covers (every id of the generated dialects is below it).
MSGID_TABLE = 65536
#: The smallest record: stamp + a v1 frame with an empty payload.
MIN_RECORD = STAMP_BYTES + 1 + V1_HEADER + CRC_BYTES

# scan_records status codes (STATUS_TEXT says them in words)
OK, TRUNCATED, NO_STX, BAD_CRC, BAD_FLAGS = range(5)
STATUS_TEXT = {
    TRUNCATED: "the file ends inside the record (truncated)",
    NO_STX: "no MAVLink frame starts after the time stamp",
    BAD_CRC: "the frame's CRC does not match (corrupt)",
    BAD_FLAGS: "unknown MAVLink 2 incompatibility flags (corrupt)",
}

_NUMPY_OF_STRUCT = {"Q": "<u8", "q": "<i8", "I": "<u4", "i": "<i4", "H": "<u2", "h": "<i2", "B": "u1", "b": "i1",
                    "f": "<f4", "d": "<f8", "c": "S1"}


@dataclass(frozen=True)
class Dialect:
    """Tables of a pymavlink dialect indexed by message id (MSGID_TABLE entries)."""

    crc_extra: np.ndarray  # int16, -1 for an id the dialect does not know
    payload_len: np.ndarray  # int16, full payload length (base + extensions) in bytes, 0 if unknown
    classes: dict  # msgid -> pymavlink message class
    module: object  # the dialect module


@lru_cache(maxsize=2)
def dialect(name: str = "ardupilotmega") -> Dialect:
    """The CRC_EXTRA and payload-length tables of pymavlink's generated MAVLink 2 dialect `name`."""
    import importlib

    module = importlib.import_module(f"pymavlink.dialects.v20.{name}")
    crc = np.full(MSGID_TABLE, -1, dtype=np.int16)
    length = np.zeros(MSGID_TABLE, dtype=np.int16)
    classes = {}
    for msgid, cls in module.mavlink_map.items():
        if 0 <= msgid < MSGID_TABLE:
            crc[msgid] = cls.crc_extra
            length[msgid] = cls.unpacker.size
            classes[msgid] = cls
    return Dialect(crc, length, classes, module)


@dataclass
class Records:
    """The intact records of a .tlog, in file order, up to the first damaged one."""

    record_offset: np.ndarray  # int64, byte offset of each record (its time stamp)
    payload_offset: np.ndarray  # int64, byte offset of each payload
    payload_len: np.ndarray  # int32, payload bytes as sent (MAVLink 2 may truncate trailing zeros)
    msgid: np.ndarray  # int32
    sysid: np.ndarray  # uint8
    compid: np.ndarray  # uint8
    time_us: np.ndarray  # uint64, the record's time stamp (us since the Unix epoch)
    end_offset: int  # byte offset where the walk stopped (the file's size when it is whole)
    status: int  # OK or the damage code at end_offset
    file_size: int

    def __len__(self) -> int:
        return int(self.msgid.shape[0])

    @property
    def damage(self) -> str | None:
        """One line naming the byte offset and the kind of damage, None for a whole file."""
        if self.status == OK:
            return None
        return f"byte {self.end_offset}: {STATUS_TEXT[self.status]}"


@njit(cache=True, nogil=True)
def _x25(buf, start, stop, crc):  # pragma: no cover - compiled
    for k in range(start, stop):
        crc = _x25_byte(crc, np.int64(buf[k]))
    return crc


@njit(cache=True, nogil=True)
def _x25_byte(crc, byte):  # pragma: no cover - compiled
    tmp = (byte ^ (crc & 0xFF)) & 0xFF
    tmp = (tmp ^ (tmp << 4)) & 0xFF
    return ((crc >> 8) ^ (tmp << 8) ^ (tmp << 3) ^ (tmp >> 4)) & 0xFFFF


@njit(cache=True, nogil=True)
def _scan(buf, crc_extra, rec_off, pay_off, pay_len, msgid, sysid, compid, stamp):  # pragma: no cover
    n = 0
    pos = 0
    end = buf.shape[0]
    status = 0
    while pos < end:
        if end - pos < MIN_RECORD:
            status = TRUNCATED
            break
        f = pos + STAMP_BYTES
        stx = buf[f]
        plen = np.int64(buf[f + 1])
        if stx == STX_V2:
            if end - f < 1 + V2_HEADER:
                status = TRUNCATED
                break
            flags = buf[f + 2]
            if flags & ~INCOMPAT_SIGNED:
                status = BAD_FLAGS
                break
            mid = np.int64(buf[f + 7]) | (np.int64(buf[f + 8]) << 8) | (np.int64(buf[f + 9]) << 16)
            sid, cid = buf[f + 5], buf[f + 6]
            head = 1 + V2_HEADER
            size = head + plen + CRC_BYTES + (SIGNATURE_BYTES if flags & INCOMPAT_SIGNED else 0)
        elif stx == STX_V1:
            mid = np.int64(buf[f + 5])
            sid, cid = buf[f + 3], buf[f + 4]
            head = 1 + V1_HEADER
            size = head + plen + CRC_BYTES
        else:
            status = NO_STX
            break
        if f + size > end:
            status = TRUNCATED
            break
        if mid < crc_extra.shape[0] and crc_extra[mid] >= 0:
            crc = _x25_byte(_x25(buf, f + 1, f + head + plen, 0xFFFF), crc_extra[mid])
            got = np.int64(buf[f + head + plen]) | (np.int64(buf[f + head + plen + 1]) << 8)
            if crc != got:
                status = BAD_CRC
                break
        t = np.uint64(0)
        for k in range(STAMP_BYTES):
            t = (t << np.uint64(8)) | np.uint64(buf[pos + k])
        rec_off[n] = pos
        pay_off[n] = f + head
        pay_len[n] = plen
        msgid[n] = mid
        sysid[n] = sid
        compid[n] = cid
        stamp[n] = t
        n += 1
        pos = f + size
    return n, pos, status


def scan_records(data: bytes | np.ndarray, table: Dialect | None = None) -> Records:
    """Walk a .tlog's records (bytes or a uint8 array) up to the end or the first damaged record (see Records)."""
    buf = np.frombuffer(data, dtype=np.uint8) if not isinstance(data, np.ndarray) else data
    table = table or dialect()
    cap = buf.shape[0] // MIN_RECORD + 1
    rec_off = np.empty(cap, np.int64)
    pay_off = np.empty(cap, np.int64)
    pay_len = np.empty(cap, np.int32)
    msgid = np.empty(cap, np.int32)
    sysid = np.empty(cap, np.uint8)
    compid = np.empty(cap, np.uint8)
    stamp = np.empty(cap, np.uint64)
    n, pos, status = _scan(buf, table.crc_extra, rec_off, pay_off, pay_len, msgid, sysid, compid,
                           stamp)
    return Records(rec_off[:n].copy(), pay_off[:n].copy(), pay_len[:n].copy(), msgid[:n].copy(), sysid[:n].copy(),
                   compid[:n].copy(), stamp[:n].copy(), int(pos), int(status), int(buf.shape[0]))


@lru_cache(maxsize=512)
def message_dtype(cls) -> np.dtype:
    """The packed little-endian numpy dtype of a pymavlink message class's payload, fields in wire order."""
    fmt = cls.unpacker.format
    fmt = fmt.decode() if isinstance(fmt, bytes) else fmt
    codes = re.findall(r"(\d*)([a-zA-Z])", fmt.lstrip("<"))
    if len(codes) != len(cls.ordered_fieldnames):
        raise ValueError(f"{cls.__name__}: format {fmt!r} does not match its {len(cls.ordered_fieldnames)} fields")
    out = []
    for name, (count, code) in zip(cls.ordered_fieldnames, codes, strict=True):
        n = int(count) if count else 1
        if code == "s":
            out.append((name, f"S{n}"))
        elif n > 1:
            out.append((name, _NUMPY_OF_STRUCT[code], (n,)))
        else:
            out.append((name, _NUMPY_OF_STRUCT[code]))
    dt = np.dtype(out)
    if dt.itemsize != cls.unpacker.size:
        raise ValueError(f"{cls.__name__}: dtype of {dt.itemsize} bytes for a {cls.unpacker.size}-byte payload")
    return dt


def decode(buf: np.ndarray, records: Records, index: np.ndarray, cls) -> np.ndarray:
    """Payloads of records[index] (all of message class cls) as a structured array, truncated payloads zero-padded
    (MAVLink 2 drops trailing zero bytes)."""
    dt = message_dtype(cls)
    full = dt.itemsize
    index = np.asarray(index, dtype=np.int64)
    if index.size == 0:
        return np.zeros(0, dtype=dt)
    out = np.zeros((index.size, full), dtype=np.uint8)
    _gather(buf, records.payload_offset[index], records.payload_len[index], out)
    return out.view(dt).reshape(-1)


@njit(cache=True, nogil=True)
def _gather(buf, offsets, lengths, out):  # pragma: no cover - compiled
    """Copy each payload into its zeroed row of out (a newer dialect's extra extension bytes are dropped)."""
    full = out.shape[1]
    for i in range(offsets.shape[0]):
        n = min(lengths[i], full)
        o = offsets[i]
        for k in range(n):
            out[i, k] = buf[o + k]
