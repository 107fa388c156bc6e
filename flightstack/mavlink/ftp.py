"""MAVLink FTP server (FILE_TRANSFER_PROTOCOL payloads in, reply payloads out): pure protocol logic, no sockets.

A read-only virtual file system held in memory (:class:`VirtualFs`) is served the way PX4's
``mavlink_ftp.cpp`` serves its file system, with what QGroundControl's FTPManager and MAVProxy's ftp module
rely on (https://mavlink.io/en/services/ftp.html):

- Payload (251 bytes): seq_number u16, session u8, opcode u8, size u8, req_opcode u8, burst_complete u8,
  padding u8, offset u32, data[239]. A reply has seq_number = request's + 1, req_opcode = the request's opcode,
  opcode ACK (128) or NAK (129); a NAK carries the error code in data[0] (size 1), FailErrno also the errno in
  data[1] (size 2). The request's session and offset are kept in the reply.
- Sessions: the session id is the one the client put in OpenFileRO (QGC uses 0 and reads the id back from the
  ACK; MAVProxy picks its own ids and routes replies by them), kept per client (its address and ids), at most
  MAX_SESSIONS at once, closed after an idle timeout as PX4 does.
- A request repeated byte for byte (its reply was lost) gets the same reply again: replies without bulk data
  are kept per client (PX4 keeps its last small reply); data reads are side-effect free and are simply run again.
- BurstReadFile: consecutive ACK chunks (seq + 1, + 2, ...) from the offset; a burst is at most BURST_CHUNKS
  chunks, the last of a burst that stopped before the end of the file has burst_complete = 1 (the client asks
  for the next burst), and the end of the file is a NAK EOF right after the last chunk (PX4). All bursts of one
  I/O tick share a budget of CHUNKS_PER_TICK chunks (at least one chunk per request).
- The vehicle is read-only: create/write/remove/rename/truncate/mkdir/rmdir are NAK FailErrno EROFS.
- Nothing in a payload can raise: a malformed request is a NAK with the protocol's error code, or dropped and
  counted when it cannot even be parsed.

CRC32 (CalcFileCRC32, COMPONENT_METADATA.file_crc, the metadata's fileCrc, PX4's parameter hash) is PX4's
``crc32part``: the reflected 0xEDB88320 polynomial, initial value 0, no final inversion (:func:`crc32_px4`).
"""

from __future__ import annotations

import enum
import errno
import struct
import zlib
from collections import OrderedDict
from dataclasses import dataclass, field

PAYLOAD_LEN = 251
HEADER_LEN = 12
MAX_DATA = PAYLOAD_LEN - HEADER_LEN  # 239
_HEADER = struct.Struct("<HBBBBBBI")
#: Sessions open at once (all clients together), and per-client reply caches kept.
MAX_SESSIONS = 4
MAX_CLIENTS = 16
#: Chunks sent for one BurstReadFile request at most (4.8 kB; build + encode ~1-2 ms, so a burst cannot stall the
#: loop; PX4 bursts ~35 kB but paces them by its TX buffer).
BURST_CHUNKS = 20
#: Burst chunks sent per I/O tick (calls with the same now_s) at most, all clients together: a flood of burst
#: requests gets one chunk each (burst_complete set, so a real client goes on) instead of stalling the loop.
CHUNKS_PER_TICK = 60
#: Longest file or directory name in the virtual file system (a listing entry must fit one reply).
MAX_NAME = 100


class Op(enum.IntEnum):
    """MAV_FTP_OPCODE."""

    NONE = 0
    TERMINATE_SESSION = 1
    RESET_SESSIONS = 2
    LIST_DIRECTORY = 3
    OPEN_FILE_RO = 4
    READ_FILE = 5
    CREATE_FILE = 6
    WRITE_FILE = 7
    REMOVE_FILE = 8
    CREATE_DIRECTORY = 9
    REMOVE_DIRECTORY = 10
    OPEN_FILE_WO = 11
    TRUNCATE_FILE = 12
    RENAME = 13
    CALC_FILE_CRC32 = 14
    BURST_READ_FILE = 15
    ACK = 128
    NAK = 129


class Err(enum.IntEnum):
    """MAV_FTP_ERR (NAK data[0])."""

    NONE = 0
    FAIL = 1
    FAIL_ERRNO = 2
    INVALID_DATA_SIZE = 3
    INVALID_SESSION = 4
    NO_SESSIONS_AVAILABLE = 5
    EOF = 6
    UNKNOWN_COMMAND = 7
    FILE_EXISTS = 8
    FILE_PROTECTED = 9
    FILE_NOT_FOUND = 10


_WRITE_PATH_OPS = frozenset({Op.CREATE_FILE, Op.REMOVE_FILE, Op.CREATE_DIRECTORY, Op.REMOVE_DIRECTORY,
                             Op.OPEN_FILE_WO, Op.TRUNCATE_FILE, Op.RENAME})
_M32 = 0xFFFFFFFF


def crc32_px4(data: bytes, crc: int = 0) -> int:
    """PX4's / NuttX's crc32part(data, len, crc): CRC-32 (poly 0xEDB88320 reflected), no pre/post inversion."""
    return zlib.crc32(data, (crc ^ _M32) & _M32) ^ _M32


@dataclass(frozen=True)
class Header:
    """The fixed 12 bytes of an FTP payload."""

    seq: int
    session: int
    opcode: int
    size: int
    req_opcode: int
    burst_complete: int
    offset: int


def pack_payload(seq: int, session: int, opcode: int, size: int, req_opcode: int, burst_complete: int,
                 offset: int, data: bytes = b"") -> bytes:
    """A 251-byte FTP payload (data zero-padded to 239 bytes)."""
    head = _HEADER.pack(seq & 0xFFFF, session & 0xFF, opcode & 0xFF, size & 0xFF, req_opcode & 0xFF,
                        burst_complete & 0xFF, 0, offset & _M32)
    return head + data[:MAX_DATA] + bytes(MAX_DATA - min(len(data), MAX_DATA))


def unpack_payload(payload: bytes) -> tuple[Header, bytes]:
    """(header, data[239]) of a 251-byte payload."""
    h = Header(*(v for i, v in enumerate(_HEADER.unpack_from(payload)) if i != 6))
    return h, payload[HEADER_LEN:PAYLOAD_LEN]


def nak_error(payload: bytes) -> int | None:
    """The error code of a NAK payload (None for an ACK)."""
    h, data = unpack_payload(payload)
    return data[0] if h.opcode == Op.NAK else None


class VirtualFs:
    """A read-only in-memory file tree: paths like ``metadata/parameters.json`` (no leading slash)."""

    def __init__(self) -> None:
        self._files: dict[str, bytes] = {}
        self._dirs: dict[str, set[str]] = {"": set()}

    def add(self, path: str, data: bytes) -> None:
        """Add (or replace) a file; its parent folders come into being."""
        parts = [p for p in path.split("/") if p]
        if not parts or any(p in (".", "..") or len(p) > MAX_NAME or "\t" in p for p in parts):
            raise ValueError(f"bad virtual path {path!r}")
        for depth in range(len(parts) - 1):
            parent, name = "/".join(parts[:depth]), parts[depth]
            if "/".join(parts[:depth + 1]) in self._files:
                raise ValueError(f"{path!r}: {name!r} is a file")
            self._dirs.setdefault(parent, set()).add(name)
            self._dirs.setdefault("/".join(parts[:depth + 1]), set())
        key = "/".join(parts)
        if key in self._dirs:
            raise ValueError(f"{path!r} is a folder")
        self._dirs.setdefault("/".join(parts[:-1]), set()).add(parts[-1])
        self._files[key] = bytes(data)

    @staticmethod
    def normalize(path: str) -> str | None:
        """The key of a client path (leading and doubled slashes dropped); None if it has . or .. parts."""
        parts = [p for p in path.split("/") if p]
        if any(p in (".", "..") for p in parts):
            return None
        return "/".join(parts)

    def file(self, path: str) -> bytes | None:
        """The bytes of a file, None if there is none at path."""
        key = self.normalize(path)
        return None if key is None else self._files.get(key)

    def is_dir(self, path: str) -> bool:
        """Whether path is a folder (the root is '' or '/')."""
        key = self.normalize(path)
        return key is not None and key in self._dirs

    def listing(self, path: str) -> list[str]:
        """The folder's entries as FTP list strings ('D' + name, 'F' + name + TAB + size), sorted by name."""
        key = self.normalize(path) or ""
        out = []
        for name in sorted(self._dirs.get(key, ())):
            child = f"{key}/{name}" if key else name
            out.append(f"F{name}\t{len(self._files[child])}" if child in self._files else f"D{name}")
        return out

    def paths(self) -> list[str]:
        """Every file path."""
        return sorted(self._files)


@dataclass
class FtpStats:
    """What the FTP server did and refused."""

    requests: int = 0
    acks: int = 0
    naks: int = 0
    burst_chunks: int = 0
    bursts_shortened: int = 0  # bursts cut short by the per-tick budget
    resent: int = 0  # a repeated request answered from the reply cache
    dropped: int = 0  # unparsable payloads (no reply)
    wrong_network: int = 0  # target_network != 0 (counted by the server's handler, no reply)
    sessions_opened: int = 0
    sessions_expired: int = 0
    by_error: dict[str, int] = field(default_factory=dict)


@dataclass
class _Session:
    data: bytes
    last_s: float


class FtpServer:
    """The FTP protocol over a VirtualFs: `handle(payload, client, now_s)` -> the reply payloads, in order."""

    def __init__(self, fs: VirtualFs, session_timeout_s: float = 10.0, max_sessions: int = MAX_SESSIONS,
                 burst_chunks: int = BURST_CHUNKS, chunks_per_tick: int = CHUNKS_PER_TICK) -> None:
        self.fs = fs
        self.session_timeout_s = session_timeout_s
        self.max_sessions = max_sessions
        self.burst_chunks = max(1, int(burst_chunks))
        self.chunks_per_tick = max(1, int(chunks_per_tick))
        self._tick: tuple[float, int] = (float("nan"), 0)  # (now_s of this tick, burst chunks sent in it)
        self.stats = FtpStats()
        self._sessions: dict[tuple, _Session] = {}
        self._cache: OrderedDict[tuple, tuple[bytes, tuple[bytes, ...]]] = OrderedDict()

    # ---- entry point
    def handle(self, payload, client: tuple = (), now_s: float = 0.0) -> list[bytes]:
        """Replies (251-byte payloads) to one request payload from `client` (any hashable id) at sim time now_s (s).
        Never raises: an unparsable payload gives no reply and counts as dropped."""
        try:
            raw = bytes(payload)
        except (TypeError, ValueError, OverflowError):
            self.stats.dropped += 1
            return []
        if len(raw) > PAYLOAD_LEN or len(raw) < HEADER_LEN:
            self.stats.dropped += 1
            return []
        raw = raw + bytes(PAYLOAD_LEN - len(raw))  # MAVLink 2 trims trailing zeros
        self.stats.requests += 1
        self._expire(now_s)
        cached = self._cache.get(client)
        if cached is not None and cached[0] == raw:
            self.stats.resent += 1
            self._cache.move_to_end(client)
            return list(cached[1])
        head, data = unpack_payload(raw)
        try:
            replies = self._dispatch(head, data, client, now_s)
        except Exception:  # a bug here must not take the link down: answer Fail
            replies = [self._nak(head, Err.FAIL)]
        if all(unpack_payload(r)[0].size <= 4 for r in replies):
            self._cache[client] = (raw, tuple(replies))
            self._cache.move_to_end(client)
            while len(self._cache) > MAX_CLIENTS:
                self._cache.popitem(last=False)
        else:
            self._cache.pop(client, None)
        return replies

    def open_sessions(self) -> int:
        """How many sessions are open now."""
        return len(self._sessions)

    # ---- replies
    def _ack(self, h: Header, data: bytes = b"", session: int | None = None) -> bytes:
        self.stats.acks += 1
        return pack_payload(h.seq + 1, h.session if session is None else session, Op.ACK, len(data), h.opcode,
                            0, h.offset, data)

    def _nak(self, h: Header, err: Err, errno_value: int | None = None) -> bytes:
        self.stats.naks += 1
        self.stats.by_error[err.name] = self.stats.by_error.get(err.name, 0) + 1
        data = bytes([err]) if errno_value is None else bytes([err, errno_value & 0xFF])
        return pack_payload(h.seq + 1, h.session, Op.NAK, len(data), h.opcode, 0, h.offset, data)

    # ---- work
    def _expire(self, now_s: float) -> None:
        stale = [k for k, s in self._sessions.items()
                 if now_s - s.last_s > self.session_timeout_s or s.last_s > now_s]
        for k in stale:
            del self._sessions[k]
            self.stats.sessions_expired += 1

    @staticmethod
    def _path(h: Header, data: bytes) -> str | None:
        """The path in data[:size] (cut at a NUL); None if it is not text."""
        text = data[:h.size].split(b"\x00", 1)[0]
        try:
            return text.decode("utf-8")
        except UnicodeDecodeError:
            return None

    def _dispatch(self, h: Header, data: bytes, client: tuple, now_s: float) -> list[bytes]:
        if h.size > MAX_DATA:
            return [self._nak(h, Err.INVALID_DATA_SIZE)]
        op = h.opcode
        if op == Op.NONE:
            return [self._ack(h)]
        if op == Op.TERMINATE_SESSION:
            if self._sessions.pop((client, h.session), None) is None:
                return [self._nak(h, Err.INVALID_SESSION)]
            return [self._ack(h)]
        if op == Op.RESET_SESSIONS:  # this client's sessions (another client's transfer is not cut off)
            for key in [k for k in self._sessions if k[0] == client]:
                del self._sessions[key]
            return [self._ack(h)]
        if op == Op.LIST_DIRECTORY:
            return [self._list(h, data)]
        if op == Op.OPEN_FILE_RO:
            return [self._open(h, data, client, now_s)]
        if op == Op.READ_FILE:
            return [self._read(h, client, now_s)]
        if op == Op.BURST_READ_FILE:
            return self._burst(h, client, now_s)
        if op == Op.CALC_FILE_CRC32:
            return [self._crc(h, data)]
        if op in _WRITE_PATH_OPS:
            return [self._nak(h, Err.FAIL_ERRNO, errno.EROFS)]
        if op == Op.WRITE_FILE:
            if (client, h.session) not in self._sessions:
                return [self._nak(h, Err.INVALID_SESSION)]
            return [self._nak(h, Err.FAIL_ERRNO, errno.EBADF)]  # sessions are read-only
        return [self._nak(h, Err.UNKNOWN_COMMAND)]

    def _list(self, h: Header, data: bytes) -> bytes:
        path = self._path(h, data)
        if path is None or not self.fs.is_dir(path):
            return self._nak(h, Err.FILE_NOT_FOUND)
        entries = self.fs.listing(path)
        if h.offset >= len(entries):
            return self._nak(h, Err.EOF)
        out = bytearray()
        for entry in entries[h.offset:]:
            encoded = entry.encode() + b"\x00"
            if len(out) + len(encoded) > MAX_DATA:
                break
            out += encoded
        return self._ack(h, bytes(out))

    def _open(self, h: Header, data: bytes, client: tuple, now_s: float) -> bytes:
        path = self._path(h, data)
        content = None if path is None else self.fs.file(path)
        if content is None:
            if path is not None and self.fs.is_dir(path):
                return self._nak(h, Err.FAIL_ERRNO, errno.EISDIR)
            return self._nak(h, Err.FILE_NOT_FOUND)
        key = (client, h.session)
        if key not in self._sessions and len(self._sessions) >= self.max_sessions:
            return self._nak(h, Err.NO_SESSIONS_AVAILABLE)
        self._sessions[key] = _Session(content, now_s)  # the same client reopening its session id replaces it
        self.stats.sessions_opened += 1
        return self._ack(h, struct.pack("<I", len(content)))

    def _session(self, h: Header, client: tuple, now_s: float) -> _Session | None:
        s = self._sessions.get((client, h.session))
        if s is not None:
            s.last_s = now_s
        return s

    @staticmethod
    def _chunk(h: Header) -> int:
        return h.size if 0 < h.size <= MAX_DATA else MAX_DATA

    def _read(self, h: Header, client: tuple, now_s: float) -> bytes:
        s = self._session(h, client, now_s)
        if s is None:
            return self._nak(h, Err.INVALID_SESSION)
        if h.offset >= len(s.data):
            return self._nak(h, Err.EOF)
        return self._ack(h, s.data[h.offset:h.offset + self._chunk(h)])

    def _burst(self, h: Header, client: tuple, now_s: float) -> list[bytes]:
        s = self._session(h, client, now_s)
        if s is None:
            return [self._nak(h, Err.INVALID_SESSION)]
        if h.offset >= len(s.data):
            return [self._nak(h, Err.EOF)]
        chunk = self._chunk(h)
        tick_s, used = self._tick
        if tick_s != now_s:
            used = 0
        limit = max(1, min(self.burst_chunks, self.chunks_per_tick - used))
        if limit < self.burst_chunks:
            self.stats.bursts_shortened += 1
        out = []
        offset, seq = h.offset, h.seq + 1
        for i in range(limit):
            piece = s.data[offset:offset + chunk]
            last_of_burst = i == limit - 1 and offset + len(piece) < len(s.data)
            out.append(pack_payload(seq, h.session, Op.ACK, len(piece), Op.BURST_READ_FILE, int(last_of_burst),
                                    offset, piece))
            offset += len(piece)
            seq += 1
            if offset >= len(s.data):
                self.stats.naks += 1
                self.stats.by_error[Err.EOF.name] = self.stats.by_error.get(Err.EOF.name, 0) + 1
                out.append(pack_payload(seq, h.session, Op.NAK, 1, Op.BURST_READ_FILE, 0, offset, bytes([Err.EOF])))
                break
        self.stats.burst_chunks += len(out)
        self._tick = (now_s, used + len(out))
        return out

    def _crc(self, h: Header, data: bytes) -> bytes:
        path = self._path(h, data)
        content = None if path is None else self.fs.file(path)
        if content is None:
            return self._nak(h, Err.FILE_NOT_FOUND)
        return self._ack(h, struct.pack("<I", crc32_px4(content)))
