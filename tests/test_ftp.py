"""Unit tests of the MAVLink FTP server (`flightstack/mavlink/ftp.py`): every opcode, every error path, bursts,
sessions, EOF, repeated requests, malformed payloads; and the component metadata it serves
(`flightstack/param_metadata.py`) with PX4's parameter hash. Pure protocol logic: no sockets, no vehicle.
Every test is written GIVEN / WHEN / THEN."""

from __future__ import annotations

import errno
import json
import random
import struct

import pytest

from flightstack.cli import main as flightstack_main
from flightstack.mavlink.ftp import (
    BURST_CHUNKS,
    CHUNKS_PER_TICK,
    MAX_DATA,
    MAX_SESSIONS,
    PAYLOAD_LEN,
    Err,
    FtpServer,
    Op,
    VirtualFs,
    crc32_px4,
    pack_payload,
    unpack_payload,
)
from flightstack.param_metadata import (
    GENERAL_PATH,
    PARAMETERS_PATH,
    metadata_fs,
    param_hash,
    parameter_metadata,
    value_bytes,
)
from flightstack.params import ParamStore, ParamType

BIG = bytes(random.Random(7).randbytes(20_000))  # 20,000 bytes: 84 chunks, more than one burst


def bitwise_crc32part(data: bytes, crc: int = 0) -> int:
    """NuttX's crc32part written out bit by bit (reflected polynomial 0xEDB88320, no inversion)."""
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = (crc >> 1) ^ (0xEDB88320 if crc & 1 else 0)
    return crc


@pytest.fixture
def fs() -> VirtualFs:
    fs = VirtualFs()
    fs.add("metadata/a.json", b'{"x": 1}')
    fs.add("metadata/big.bin", BIG)
    fs.add("top.txt", b"hello")
    return fs


class Client:
    """Builds requests with increasing seq numbers and keeps the server's replies."""

    def __init__(self, server: FtpServer, key: tuple = ("gcs",), now_s: float = 0.0) -> None:
        self.server, self.key, self.seq, self.now_s = server, key, 0, now_s

    def raw(self, payload: bytes) -> list[tuple]:
        return [unpack_payload(r) for r in self.server.handle(payload, self.key, self.now_s)]

    def req(self, opcode: int, data: bytes = b"", session: int = 0, offset: int = 0, size: int | None = None,
            seq: int | None = None) -> list[tuple]:
        if seq is None:
            seq, self.seq = self.seq, self.seq + 1
        payload = pack_payload(seq, session, opcode, len(data) if size is None else size, 0, 0, offset, data)
        self.last = payload
        return self.raw(payload)

    def one(self, *a, **k) -> tuple:
        replies = self.req(*a, **k)
        assert len(replies) == 1, replies
        return replies[0]


def nak(reply) -> tuple:
    h, data = reply
    assert h.opcode == Op.NAK, h
    return tuple(data[:h.size])


def ack_data(reply) -> bytes:
    h, data = reply
    assert h.opcode == Op.ACK, (h, data[:2])
    return data[:h.size]


def open_ro(c: Client, path: bytes, session: int = 0) -> int:
    """Open path read-only; the file size from the ACK."""
    return struct.unpack("<I", ack_data(c.one(Op.OPEN_FILE_RO, path, session=session)))[0]


def burst_download(c: Client, session: int = 0, max_requests: int = 100) -> tuple[bytes, list]:
    """Download the open file with BurstReadFile as QGC does (next burst after burst_complete, done at NAK EOF)."""
    out = bytearray()
    headers = []
    for _ in range(max_requests):
        c.now_s += 0.001  # each burst request in its own I/O tick
        replies = c.req(Op.BURST_READ_FILE, session=session, offset=len(out), size=MAX_DATA)
        headers.append([h for h, _ in replies])
        for h, data in replies:
            if h.opcode == Op.NAK:
                assert data[0] == Err.EOF and h.offset == len(out)
                return bytes(out), headers
            assert h.offset == len(out), "chunks arrive in order"
            out += data[:h.size]
    raise AssertionError("no EOF")


# ------------------------------------------------------------------------------------------------ CRC


def test_crc32_px4_is_nuttx_crc32part_with_zero_seed():
    """GIVEN the check string "123456789" and random data WHEN crc32_px4 computes them THEN it equals crc32part
    written out bit by bit (seed 0, no inversion: not zlib's CRC-32), also when chained part by part."""
    assert crc32_px4(b"123456789") == bitwise_crc32part(b"123456789") == 0x2DFD2D88
    data = random.Random(1).randbytes(1000)
    assert crc32_px4(data) == bitwise_crc32part(data)
    assert crc32_px4(data[500:], crc32_px4(data[:500])) == crc32_px4(data)
    assert crc32_px4(b"") == 0


# ------------------------------------------------------------------------------------------------ opcodes


def test_none_is_acked_with_the_next_seq_number(fs):
    """GIVEN a server WHEN a None request with seq 41 arrives THEN the reply is an ACK with seq 42, req_opcode
    None, size 0 and the request's session kept."""
    h, _ = Client(FtpServer(fs)).one(Op.NONE, seq=41, session=3)
    assert (h.seq, h.opcode, h.req_opcode, h.size, h.session) == (42, Op.ACK, Op.NONE, 0, 3)


def test_seq_number_wraps_at_16_bits(fs):
    """GIVEN a request with seq 65535 WHEN answered THEN the reply's seq is 0."""
    h, _ = Client(FtpServer(fs)).one(Op.NONE, seq=0xFFFF)
    assert h.seq == 0


def test_list_directory_root_folder_offsets_and_eof(fs):
    """GIVEN / with a folder and a file, metadata/ with two files WHEN they are listed THEN / gives 'Dmetadata'
    and 'Ftop.txt\\t5', metadata/ gives each file with its size, offset 1 skips the first entry, an offset at the end
    is NAK EOF (which ends QGC's and MAVProxy's listing loops), and a missing folder or a file is FileNotFound."""
    c = Client(FtpServer(fs))
    for root in (b"/", b""):
        assert ack_data(c.one(Op.LIST_DIRECTORY, root)).split(b"\0")[:-1] == [b"Dmetadata", b"Ftop.txt\t5"]
    listing = ack_data(c.one(Op.LIST_DIRECTORY, b"/metadata")).split(b"\0")[:-1]
    assert listing == [b"Fa.json\t8", b"Fbig.bin\t20000"]
    assert ack_data(c.one(Op.LIST_DIRECTORY, b"metadata", offset=1)).split(b"\0")[:-1] == [b"Fbig.bin\t20000"]
    assert nak(c.one(Op.LIST_DIRECTORY, b"metadata", offset=2)) == (Err.EOF,)
    assert nak(c.one(Op.LIST_DIRECTORY, b"/nothing")) == (Err.FILE_NOT_FOUND,)
    assert nak(c.one(Op.LIST_DIRECTORY, b"/top.txt")) == (Err.FILE_NOT_FOUND,)


def test_list_of_a_big_folder_is_split_over_replies(fs):
    """GIVEN a folder of 30 files with 40-character names WHEN it is listed from offset 0 on, as clients do THEN
    each reply fits the 239-byte data field, the offsets walk every entry exactly once and the end is NAK EOF."""
    for i in range(30):
        fs.add(f"many/{i:02d}{'x' * 38}", b"")
    c = Client(FtpServer(fs))
    names = []
    for _ in range(40):
        h, data = c.one(Op.LIST_DIRECTORY, b"/many", offset=len(names))
        if h.opcode == Op.NAK:
            assert data[0] == Err.EOF
            break
        assert 0 < h.size <= MAX_DATA
        names += data[:h.size].split(b"\0")[:-1]
    assert [n[1:3] for n in names] == [f"{i:02d}".encode() for i in range(30)]


def test_open_read_and_terminate(fs):
    """GIVEN metadata/a.json (8 bytes) WHEN it is opened in session 5, read at offsets 0 and 3 with size 4, read at
    its end, terminated, and read again THEN the open ACK carries the size (4 bytes, the session echoed), the reads
    give the bytes asked for, the end is NAK EOF, terminate is ACKed and the closed session is InvalidSession."""
    c = Client(FtpServer(fs))
    h, data = c.one(Op.OPEN_FILE_RO, b"/metadata/a.json", session=5)
    assert (h.opcode, h.size, h.session, struct.unpack("<I", data[:4])[0]) == (Op.ACK, 4, 5, 8)
    assert ack_data(c.one(Op.READ_FILE, session=5, offset=0, size=4)) == b'{"x"'
    assert ack_data(c.one(Op.READ_FILE, session=5, offset=3, size=0)) == b'": 1}'  # size 0: as much as fits
    assert nak(c.one(Op.READ_FILE, session=5, offset=8)) == (Err.EOF,)
    assert nak(c.one(Op.READ_FILE, session=5, offset=2**32 - 1)) == (Err.EOF,)
    assert c.one(Op.TERMINATE_SESSION, session=5)[0].opcode == Op.ACK
    assert nak(c.one(Op.READ_FILE, session=5)) == (Err.INVALID_SESSION,)
    assert nak(c.one(Op.TERMINATE_SESSION, session=5)) == (Err.INVALID_SESSION,)
    assert c.server.open_sessions() == 0


def test_open_errors(fs):
    """GIVEN a server WHEN a missing file, a folder, a path with '..' and a path that is not UTF-8 are opened THEN
    they are NAK FileNotFound, FailErrno EISDIR, FileNotFound and FileNotFound, and no session is open."""
    c = Client(FtpServer(fs))
    assert nak(c.one(Op.OPEN_FILE_RO, b"/metadata/none.json")) == (Err.FILE_NOT_FOUND,)
    assert nak(c.one(Op.OPEN_FILE_RO, b"/metadata")) == (Err.FAIL_ERRNO, errno.EISDIR)
    assert nak(c.one(Op.OPEN_FILE_RO, b"/metadata/../top.txt")) == (Err.FILE_NOT_FOUND,)
    assert nak(c.one(Op.OPEN_FILE_RO, b"\xff\xfe")) == (Err.FILE_NOT_FOUND,)
    assert c.server.open_sessions() == 0


def test_path_ends_at_size_or_at_a_nul(fs):
    """GIVEN requests whose data holds 'top.txt' followed by junk WHEN size covers only the path (QGC: size =
    strlen) or the path ends in a NUL inside size (MAVProxy-style) THEN both open top.txt; a size that cuts the
    path short names another file (FileNotFound)."""
    c = Client(FtpServer(fs))
    assert open_ro(c, b"top.txt", session=1) == 5
    assert open_ro(c, b"//metadata//a.json", session=4) == 8  # QGC's URI parsing leaves '//' in front
    assert struct.unpack("<I", ack_data(c.one(Op.OPEN_FILE_RO, b"top.txt\0junk", session=2)))[0] == 5
    assert nak(c.one(Op.OPEN_FILE_RO, b"top.txtjunk", session=3, size=6)) == (Err.FILE_NOT_FOUND,)


def test_sessions_are_bounded_per_server_and_kept_per_client(fs):
    """GIVEN MAX_SESSIONS sessions open by one client WHEN it opens one more THEN NoSessionsAvailable; another
    client's session 0 is a different session from the first client's session 0, and ResetSessions from the first
    client closes only its own sessions."""
    server = FtpServer(fs, max_sessions=MAX_SESSIONS)
    a, b = Client(server, ("a",)), Client(server, ("b",))
    for s in range(MAX_SESSIONS - 1):
        open_ro(a, b"top.txt", session=s)
    open_ro(b, b"metadata/a.json", session=0)
    assert nak(a.one(Op.OPEN_FILE_RO, b"top.txt", session=9)) == (Err.NO_SESSIONS_AVAILABLE,)
    assert ack_data(a.one(Op.READ_FILE, session=0)) == b"hello"
    assert ack_data(b.one(Op.READ_FILE, session=0)) == b'{"x": 1}'
    assert a.one(Op.RESET_SESSIONS)[0].opcode == Op.ACK
    assert server.open_sessions() == 1
    assert nak(a.one(Op.READ_FILE, session=0)) == (Err.INVALID_SESSION,)
    assert ack_data(b.one(Op.READ_FILE, session=0)) == b'{"x": 1}'


def test_reopening_the_same_session_id_replaces_it(fs):
    """GIVEN session 0 open on top.txt WHEN the same client opens metadata/a.json as session 0 THEN it is ACKed and
    session 0 now reads the new file (a client that lost track of its session is not locked out)."""
    c = Client(FtpServer(fs, max_sessions=1))
    open_ro(c, b"top.txt")
    assert open_ro(c, b"metadata/a.json") == 8
    assert ack_data(c.one(Op.READ_FILE)) == b'{"x": 1}'


def test_idle_sessions_expire(fs):
    """GIVEN a session opened at t = 0 on a server with a 10 s session timeout WHEN a request comes at t = 5 s and
    another at 16 s THEN the session is alive at 5 s (which refreshes it) and expired at 16 s (InvalidSession)."""
    c = Client(FtpServer(fs, session_timeout_s=10.0))
    open_ro(c, b"top.txt")
    c.now_s = 5.0
    assert ack_data(c.one(Op.READ_FILE)) == b"hello"
    c.now_s = 16.0
    assert nak(c.one(Op.READ_FILE)) == (Err.INVALID_SESSION,)
    assert c.server.stats.sessions_expired == 1


def test_burst_read_whole_file_in_bounded_bursts(fs):
    """GIVEN a 20,000-byte file WHEN it is read with BurstReadFile as QGC does THEN the bytes are the file's; each
    burst is at most BURST_CHUNKS chunks of 239 bytes with consecutive seq numbers from the request's + 1; a burst
    that stops before the end has burst_complete on its last chunk only; the end is a NAK EOF (req_opcode
    BurstReadFile, the seq after the last chunk) and no chunk of the last burst has burst_complete."""
    c = Client(FtpServer(fs))
    open_ro(c, b"metadata/big.bin")
    data, bursts = burst_download(c)
    assert data == BIG
    assert len(bursts) == -(-len(BIG) // (MAX_DATA * BURST_CHUNKS))
    for k, headers in enumerate(bursts):
        assert len(headers) <= BURST_CHUNKS + 1
        assert [h.seq for h in headers] == list(range(headers[0].seq, headers[0].seq + len(headers)))
        assert all(h.req_opcode == Op.BURST_READ_FILE for h in headers)
        last = k == len(bursts) - 1
        assert [h.burst_complete for h in headers] == [0] * (len(headers) - 1) + [0 if last else 1]
    assert bursts[-1][-1].opcode == Op.NAK and bursts[-1][-1].offset == len(BIG)


def test_burst_honours_a_smaller_chunk_size_and_errors(fs):
    """GIVEN top.txt open WHEN a burst asks for 2-byte chunks THEN the chunks are 'he', 'll', 'o' and NAK EOF; a
    burst at the end of the file is NAK EOF at once; a burst on a session that is not open is InvalidSession."""
    c = Client(FtpServer(fs))
    open_ro(c, b"top.txt")
    replies = c.req(Op.BURST_READ_FILE, size=2)
    assert [d[:h.size] for h, d in replies[:-1]] == [b"he", b"ll", b"o"]
    assert nak(replies[-1]) == (Err.EOF,)
    assert nak(c.one(Op.BURST_READ_FILE, offset=5)) == (Err.EOF,)
    assert nak(c.one(Op.BURST_READ_FILE, session=4)) == (Err.INVALID_SESSION,)


def test_calc_file_crc32(fs):
    """GIVEN the files WHEN CalcFileCRC32 asks for big.bin and for a missing file THEN the first ACK carries
    crc32_px4 of its bytes, the second is FileNotFound."""
    c = Client(FtpServer(fs))
    assert struct.unpack("<I", ack_data(c.one(Op.CALC_FILE_CRC32, b"/metadata/big.bin")))[0] == crc32_px4(BIG)
    assert nak(c.one(Op.CALC_FILE_CRC32, b"/nope")) == (Err.FILE_NOT_FOUND,)


@pytest.mark.parametrize("opcode", [Op.CREATE_FILE, Op.REMOVE_FILE, Op.CREATE_DIRECTORY, Op.REMOVE_DIRECTORY,
                                    Op.OPEN_FILE_WO, Op.TRUNCATE_FILE, Op.RENAME])
def test_writing_path_operations_are_refused_read_only(fs, opcode):
    """GIVEN the read-only vehicle WHEN a create/remove/mkdir/rmdir/open-for-write/truncate/rename arrives THEN it is
    NAK FailErrno with errno EROFS and the file system is unchanged."""
    c = Client(FtpServer(fs))
    assert nak(c.one(opcode, b"/top.txt\0/x.txt")) == (Err.FAIL_ERRNO, errno.EROFS)
    assert fs.paths() == ["metadata/a.json", "metadata/big.bin", "top.txt"] and fs.file("top.txt") == b"hello"


def test_write_file_is_refused(fs):
    """GIVEN no session WHEN WriteFile arrives THEN InvalidSession; with a (read-only) session open THEN FailErrno
    EBADF and the file is unchanged."""
    c = Client(FtpServer(fs))
    assert nak(c.one(Op.WRITE_FILE, b"xx")) == (Err.INVALID_SESSION,)
    open_ro(c, b"top.txt")
    assert nak(c.one(Op.WRITE_FILE, b"xx")) == (Err.FAIL_ERRNO, errno.EBADF)
    assert fs.file("top.txt") == b"hello"


@pytest.mark.parametrize("opcode", [16, 100, Op.ACK, Op.NAK, 255])
def test_unknown_opcodes_are_unknown_command(fs, opcode):
    """GIVEN a server WHEN an opcode it does not serve arrives (MAVProxy's ListDirectoryWithTime 16, a reply
    opcode, junk) THEN NAK UnknownCommand with req_opcode = that opcode."""
    h, data = Client(FtpServer(fs)).one(opcode)
    assert (h.opcode, h.req_opcode, h.size, data[0]) == (Op.NAK, opcode, 1, Err.UNKNOWN_COMMAND)


def test_size_beyond_the_data_field_is_invalid_data_size(fs):
    """GIVEN a request whose size byte says 240..255 WHEN it arrives THEN NAK InvalidDataSize (checked before
    anything reads the data, as PX4 does)."""
    c = Client(FtpServer(fs))
    for size in (240, 255):
        assert nak(c.one(Op.OPEN_FILE_RO, b"top.txt", size=size)) == (Err.INVALID_DATA_SIZE,)


def test_a_repeated_request_gets_the_same_reply(fs):
    """GIVEN an OpenFileRO that was answered WHEN the identical request comes again (its ACK was lost) THEN the
    same ACK comes back from the cache and no second session is opened; a repeated Terminate is ACKed again
    (not InvalidSession); a repeated burst is served again; a new request with another seq is executed."""
    c = Client(FtpServer(fs, max_sessions=1))
    first = c.one(Op.OPEN_FILE_RO, b"top.txt")
    assert c.raw(c.last) == [first]
    assert c.server.stats.resent == 1 and c.server.stats.sessions_opened == 1
    burst = c.req(Op.BURST_READ_FILE)
    assert c.raw(c.last) == burst
    term = c.one(Op.TERMINATE_SESSION)
    assert c.raw(c.last) == [term] and term[0].opcode == Op.ACK
    assert nak(c.one(Op.TERMINATE_SESSION)) == (Err.INVALID_SESSION,)


def test_malformed_payloads_are_dropped_or_padded(fs):
    """GIVEN a server WHEN payloads of 252 bytes, 5 bytes, a non-byte sequence and a list with 300 in it arrive
    THEN no reply, each counted as dropped; a MAVLink-2-trimmed 12-byte None request is padded and ACKed."""
    server = FtpServer(fs)
    for bad in (bytes(252), bytes(5), object(), [300] * 251):
        assert server.handle(bad, ("x",)) == []
    assert server.stats.dropped == 4
    (reply,) = server.handle(pack_payload(7, 0, Op.NONE, 0, 0, 0, 0)[:12], ("x",))
    assert len(reply) == PAYLOAD_LEN and unpack_payload(reply)[0].seq == 8


def test_random_payloads_never_raise_and_every_reply_is_well_formed(fs):
    """GIVEN 20,000 seeded random payloads (random bytes, and headers with real opcodes, sizes, sessions, offsets
    and paths) from 3 clients WHEN handled THEN nothing raises; every reply is 251 bytes, an ACK or NAK with
    req_opcode = the request's opcode and size <= 239; a NAK has an error code 1..10; sessions stay bounded."""
    rng = random.Random(20240614)
    server = FtpServer(fs)
    paths = [b"/", b"/metadata", b"/metadata/a.json", b"metadata/big.bin", b"top.txt", b"/x/../top.txt", b""]
    for _ in range(20_000):
        if rng.random() < 0.3:
            payload = rng.randbytes(rng.choice((PAYLOAD_LEN, rng.randint(0, 260))))
        else:
            data = rng.choice(paths) + rng.choice((b"", b"\0", rng.randbytes(rng.randint(0, 30))))
            payload = pack_payload(rng.randint(0, 0xFFFF), rng.randint(0, 3), rng.randint(0, 17),
                                   rng.choice((len(data), rng.randint(0, 255))), 0, 0,
                                   rng.choice((0, 5, 239, 19_999, 2**32 - 1, rng.randint(0, 30_000))), data)
        replies = server.handle(payload, (rng.randint(0, 2),), rng.uniform(0, 100))
        if len(payload) >= 12:
            opcode = payload[3]
        for r in replies:
            h, data = unpack_payload(r)
            assert len(r) == PAYLOAD_LEN and h.size <= MAX_DATA and h.opcode in (Op.ACK, Op.NAK)
            assert h.req_opcode == opcode
            if h.opcode == Op.NAK:
                assert 1 <= data[0] <= 10
        assert server.open_sessions() <= MAX_SESSIONS
    assert server.stats.acks > 1000 and server.stats.naks > 1000


# ------------------------------------------------------------------------------------------------ metadata


def test_metadata_files_describe_every_parameter():
    """GIVEN the vehicle's parameter table WHEN the metadata file system is built THEN the general file names the
    parameter file by mftp URI with its crc32_px4, and the parameter file (QGC's schema, version 1) has every
    parameter once with PX4's type name, default, min <= default <= max, a unit where the table has one, a short
    and a long description and a group; every controller gain is grouped under its inner loop."""
    fs, general_bytes = metadata_fs()
    assert fs.file(GENERAL_PATH) == general_bytes
    general = json.loads(general_bytes)
    assert general["version"] == 1
    (entry,) = general["metadataTypes"]
    assert entry["type"] == 1 and entry["uri"] == f"mftp://[;comp=1]/{PARAMETERS_PATH}"
    params_bytes = fs.file(PARAMETERS_PATH)
    assert entry["fileCrc"] == crc32_px4(params_bytes)
    doc = json.loads(params_bytes)
    assert doc["version"] == 1
    store = ParamStore()
    by_name = {p["name"]: p for p in doc["parameters"]}
    assert list(by_name) == list(store.names())
    for name in store.names():
        pdef, p = store.definition(name), by_name[name]
        assert p["type"] == ("Int32" if pdef.type is ParamType.INT32 else "Float")
        assert (p["default"], p["min"], p["max"]) == (pdef.default, pdef.minimum, pdef.maximum)
        assert p["min"] <= p["default"] <= p["max"]
        assert p.get("units", "") == pdef.unit
        assert p["shortDesc"] and p["longDesc"] and p["group"]
    assert by_name["PD_KP_X"]["group"] == "PD inner loop" and "seed" in by_name["PD_KP_X"]["longDesc"]
    assert by_name["MPC_XY_CRUISE"]["group"] == "Multicopter Position Control"
    assert parameter_metadata("seed")["parameters"] != doc["parameters"]  # the seed set's gain defaults differ


def test_param_hash_is_px4s_crc_over_names_and_value_bits():
    """GIVEN the default parameters WHEN param_hash runs THEN it equals crc32part chained over every name and its
    4 value bytes in index order (written out here with the bitwise CRC); it changes when a value changes and comes
    back when the value is put back."""
    store = ParamStore()
    crc = 0
    for i, name in enumerate(store.names()):
        pdef = store.def_by_index(i)
        raw = (struct.pack("<i", store.get(name)) if pdef.type is ParamType.INT32
               else struct.pack("<f", store.get(name)))
        assert value_bytes(pdef, store.get(name)) == raw
        crc = bitwise_crc32part(name.encode() + raw, crc)
    h0 = param_hash(store)
    assert h0 == crc
    store.set("MIS_TAKEOFF_ALT", 3.0)
    assert param_hash(store) != h0
    store.set("MIS_TAKEOFF_ALT", 2.5)
    assert param_hash(store) == h0


def test_virtual_fs_refuses_bad_paths():
    """GIVEN a VirtualFs WHEN files with '..', an empty path, a name over 100 chars or a tab, or a file under a
    file are added THEN ValueError; the good file is found and its folder listed."""
    fs = VirtualFs()
    fs.add("a/b", b"1")
    for bad in ("", "/", "a/../c", "x" * 101, "t\tab", "a/b/c"):
        with pytest.raises(ValueError):
            fs.add(bad, b"")
    assert fs.listing("/") == ["Da"] and fs.is_dir("/a") and not fs.is_dir("a/b") and fs.file("/a/b") == b"1"


def test_cli_writes_the_parameter_metadata(tmp_path, capsys):
    """GIVEN the CLI WHEN `flightstack params --metadata FILE --gains seed` runs, and again into a folder that does
    not exist THEN the first exits 0 with the seed set's metadata in FILE, the second exits 2 with one error line."""
    out = tmp_path / "params.json"
    assert flightstack_main(["params", "--metadata", str(out), "--gains", "seed"]) == 0
    assert json.loads(out.read_text()) == parameter_metadata("seed")
    assert flightstack_main(["params", "--metadata", str(tmp_path / "no" / "x.json")]) == 2
    assert capsys.readouterr().err.count("\n") == 1


def test_bursts_of_one_tick_share_a_bounded_budget(fs):
    """GIVEN big.bin open WHEN 10 bursts arrive in one I/O tick (same now_s) THEN together they send at most
    CHUNKS_PER_TICK chunks plus one per request, each shortened burst ends with burst_complete (so the client asks
    again), and in the next tick a burst is full length again."""
    c = Client(FtpServer(fs))
    open_ro(c, b"metadata/big.bin")
    sent = [c.req(Op.BURST_READ_FILE, size=MAX_DATA) for _ in range(10)]
    assert sum(len(r) for r in sent) <= CHUNKS_PER_TICK + 10
    assert all(r[-1][0].burst_complete == 1 for r in sent)
    assert c.server.stats.bursts_shortened >= 10 - CHUNKS_PER_TICK // BURST_CHUNKS
    c.now_s = 0.001
    assert len(c.req(Op.BURST_READ_FILE, size=MAX_DATA)) == BURST_CHUNKS


def test_the_servers_ftp_handler_checks_targets_and_answers_the_sender():
    """GIVEN an in-process vehicle (App, loopback link, replies read from a sink socket) WHEN FTP None requests
    arrive for system 2, for component 5, for network 1, and for (1, 0) and (1, 1) THEN the first two are counted
    wrong_target and the third wrong_network, none answered; the last two are ACKed in FILE_TRANSFER_PROTOCOL
    frames from (1, 1) addressed to network 0 and the sender's (255, 190)."""
    import select
    import socket

    from flightstack.app import App, RunConfig
    from flightstack.mavlink import dialect as dialect_module

    d = dialect_module.load()
    gcs = d.MAVLink(None, srcSystem=255, srcComponent=190)
    app = App(RunConfig(links=[("udpin:127.0.0.1:0", "normal", None)]))
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink.bind(("127.0.0.1", 0))
    try:
        server, ls = app.server, app.server.links[0]
        for seq, (net, sysid, compid) in enumerate(((0, 2, 1), (0, 1, 5), (1, 1, 1), (0, 1, 0), (0, 1, 1))):
            msg = gcs.file_transfer_protocol_encode(net, sysid, compid, pack_payload(seq, 0, Op.NONE, 0, 0, 0, 0))
            (parsed,), _ = ls.link._parse(bytes(msg.pack(gcs)))
            server.dispatch(ls, parsed, sink.getsockname())
        server.io()
        parser = d.MAVLink(None)
        replies = []
        while select.select([sink], [], [], 0.1)[0]:
            replies += [m for m in parser.parse_buffer(sink.recv(65535)) or []
                        if m.get_type() == "FILE_TRANSFER_PROTOCOL"]
        assert [unpack_payload(bytes(m.payload))[0].seq for m in replies] == [4, 5]
        for m in replies:
            assert (m.get_srcSystem(), m.get_srcComponent()) == (1, 1)
            assert (m.target_network, m.target_system, m.target_component) == (0, 255, 190)
        assert server.stats.wrong_target == 2 and server.ftp.stats.wrong_network == 1
        assert server.stats.handler_errors == 0
    finally:
        app.close()
        sink.close()
