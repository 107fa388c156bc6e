"""MAVLink FTP against a real `flightstack run` over loopback when the requests are wrong: corrupted, out of
sequence, for sessions never opened, for paths outside the file system, for another network, and thousands
of them at once. Each well-formed one gets its NAK with the protocol's error code, a corrupted frame is dropped
by the link, and the vehicle keeps streaming (HEARTBEAT gaps bounded) with no handler error.
Every wait is bounded; the vehicle is stopped at the end. GIVEN / WHEN / THEN.
"""

from __future__ import annotations

import random
import struct

import pytest
from support.mavclient import MavClient, running_vehicle

from flightstack.mavlink.ftp import Err, Op, pack_payload, unpack_payload

pytestmark = pytest.mark.timeout(120)

ANSWER_S = 3.0


def send_ftp(client: MavClient, payload: bytes, target_network: int = 0) -> None:
    client.mav.file_transfer_protocol_send(target_network, 1, 1, list(payload))


def reply_to(client: MavClient, seq: int, timeout_s: float = ANSWER_S):
    """(header, data) of the vehicle's FTP reply with seq number seq + 1."""
    want = (seq + 1) & 0xFFFF
    msg = client.wait(lambda m: m.get_type() == "FILE_TRANSFER_PROTOCOL"
                      and struct.unpack_from("<H", bytes(m.payload))[0] == want, timeout_s, f"FTP reply {want}")
    return unpack_payload(bytes(msg.payload))


def test_wrong_ftp_requests_get_their_naks():
    """GIVEN a vehicle WHEN it gets a read and a burst for sessions never opened, a size past the data field, an
    unknown opcode, a path with '..', a write, a request for network 1, and an open followed by reads whose seq
    numbers go backwards THEN the answers are NAK InvalidSession, InvalidSession, InvalidDataSize, UnknownCommand,
    FileNotFound, FailErrno, none for network 1 (counted), and the out-of-sequence reads are answered (the server
    keeps no order, the client does); handler_errors stays 0."""
    with running_vehicle(speedup=1) as (proc, port):
        client = MavClient(port)
        try:
            client.connect()
            cases = [
                (pack_payload(10, 9, Op.READ_FILE, 0, 0, 0, 0), Err.INVALID_SESSION),
                (pack_payload(20, 9, Op.BURST_READ_FILE, 239, 0, 0, 0), Err.INVALID_SESSION),
                (pack_payload(30, 0, Op.OPEN_FILE_RO, 250, 0, 0, 0, b"/metadata/general.json"),
                 Err.INVALID_DATA_SIZE),
                (pack_payload(40, 0, 99, 0, 0, 0, 0), Err.UNKNOWN_COMMAND),
                (pack_payload(50, 0, Op.OPEN_FILE_RO, 17, 0, 0, 0, b"/metadata/../../x"), Err.FILE_NOT_FOUND),
                (pack_payload(60, 0, Op.CREATE_FILE, 6, 0, 0, 0, b"/x.txt"), Err.FAIL_ERRNO),
            ]
            for payload, err in cases:
                client.drain()
                send_ftp(client, payload)
                h, data = reply_to(client, unpack_payload(payload)[0].seq)
                assert (h.opcode, data[0], h.req_opcode) == (Op.NAK, err, payload[3]), (h, data[:2])
            send_ftp(client, pack_payload(70, 0, Op.NONE, 0, 0, 0, 0), target_network=1)
            path = b"/metadata/general.json"
            send_ftp(client, pack_payload(80, 3, Op.OPEN_FILE_RO, len(path), 0, 0, 0, path))
            h, data = reply_to(client, 80)
            size = struct.unpack("<I", data[:4])[0]
            assert h.opcode == Op.ACK and h.session == 3 and size > 20
            for seq, offset in ((90, 10), (85, 0), (81, 5)):  # backwards
                send_ftp(client, pack_payload(seq, 3, Op.READ_FILE, 5, 0, 0, offset))
                h, data = reply_to(client, seq)
                assert h.opcode == Op.ACK and h.offset == offset and h.size == 5
            counters = proc.counters()
            assert counters["ftp"]["wrong_network"] == 1
            assert counters["server"]["handler_errors"] == 0
        finally:
            client.close()


def test_a_flood_of_corrupted_ftp_requests_does_not_stall_the_vehicle():
    """GIVEN a vehicle at speedup 1 WHEN 3,000 FTP requests (seeded: random payloads, plausible headers with wrong
    fields, bursts of the whole parameter file, 1 in 4 frames with a flipped bit) are sent in 15 batches while
    HEARTBEATs are watched THEN the HEARTBEAT gaps stay <= 1.5 s of vehicle time, the link drops the corrupted
    frames as bad, the FTP server answered the others (replies arrive), and handler_errors is 0."""
    rng = random.Random(20261217)
    with running_vehicle(speedup=1) as (proc, port):
        client = MavClient(port)
        try:
            client.connect()
            path = b"/metadata/parameters.json"
            send_ftp(client, pack_payload(0, 0, Op.OPEN_FILE_RO, len(path), 0, 0, 0, path))
            reply_to(client, 0)
            beats, replies, corrupted = [], 0, 0
            for _batch in range(15):
                for _ in range(200):
                    kind = rng.random()
                    if kind < 0.3:
                        payload = rng.randbytes(251)
                    elif kind < 0.4:
                        payload = pack_payload(rng.randint(0, 0xFFFF), 0, Op.BURST_READ_FILE, 239, 0, 0,
                                               rng.randint(0, 40_000))
                    else:
                        payload = pack_payload(rng.randint(0, 0xFFFF), rng.randint(0, 4), rng.randint(0, 20),
                                               rng.randint(0, 255), 0, 0, rng.randint(0, 2**32 - 1),
                                               rng.randbytes(rng.randint(0, 60)))
                    frame = bytearray(client.frame(client.mav.file_transfer_protocol_encode(0, 1, 1, list(payload))))
                    if rng.random() < 0.25:
                        bit = rng.randrange(8, len(frame) * 8)  # not the magic byte
                        frame[bit // 8] ^= 1 << (bit % 8)
                        corrupted += 1
                    client.send_raw(bytes(frame))
                for msg in client.messages(0.3):  # read what came back meanwhile (bounded)
                    if msg.get_type() == "HEARTBEAT" and msg.get_srcComponent() == 1:
                        beats.append(client.sim_ms)
                    elif msg.get_type() == "FILE_TRANSFER_PROTOCOL":
                        replies += 1
            for msg in client.messages(2.5):
                if msg.get_type() == "HEARTBEAT" and msg.get_srcComponent() == 1:
                    beats.append(client.sim_ms)
            beats = [b for b in beats if b is not None]
            gaps = [b - a for a, b in zip(beats, beats[1:], strict=False)]
            assert len(beats) >= 4 and max(gaps) <= 1500, f"HEARTBEAT times (sim ms) {beats}"
            assert replies > 1000, replies
            counters = proc.counters()
            link = next(iter(counters["links"].values()))
            assert link["dropped_bad"] + link["dropped_unknown"] + link["dropped_incomplete"] > corrupted / 2
            assert counters["ftp"]["requests"] > 1500 and counters["server"]["handler_errors"] == 0
            assert proc.alive()
        finally:
            client.close()
