"""QGroundControl's whole initial connect sequence against a real `flightstack run`, by a pymavlink client that
does what QGC's InitialConnectStateMachine, ComponentInformationManager, FTPManager, ParameterManager and
PlanManager do, in their order, each request sent once (QGC's retries would hide a missing answer):

AUTOPILOT_VERSION (REQUEST_MESSAGE 148), PROTOCOL_VERSION (300), COMPONENT_METADATA (397; COMPONENT_INFORMATION
395 too), the general metadata file over MAVLink FTP (OpenFileRO, BurstReadFile until NAK EOF, ResetSessions),
CRC-checked against COMPONENT_METADATA.file_crc, then the parameter metadata file it names, CRC-checked against
its fileCrc, the full parameter list with PX4's _HASH_CHECK (recomputed here from the values received), mission,
fence and rally downloads (MISSION_REQUEST_LIST with mission_type 0, 1, 2), and the telemetry QGC's map and
toolbar need (GLOBAL_POSITION_INT and HOME_POSITION from component 1, EXTENDED_SYS_STATE).

Every wait is bounded and synchronises on the vehicle's answers; the vehicle is stopped at the end.
Written GIVEN / WHEN / THEN.
"""

from __future__ import annotations

import json
import struct

import pytest
from support.mavclient import HOME, PARAM_INT32, PARAM_REAL32, MavClient, mavlink, raw_msgid, running_vehicle

from flightstack.mavlink import dialect as dialect_module

pytestmark = pytest.mark.timeout(120)

D = dialect_module.load()  # pymavlink's common lacks COMPONENT_METADATA / COMPONENT_INFORMATION
#: How long one request may wait for its answer (wall s); QGC's FTP ack timeout is 1 s, its command timeout ~1 s.
ANSWER_S = 3.0
ACK, NAK, EOF = 128, 129, 6
OPEN_RO, BURST, RESET = 4, 15, 2
MAX_DATA = 239


def crc32part(data: bytes, crc: int = 0) -> int:
    """PX4's / QGC's crc32 (reflected 0xEDB88320, seed 0, no inversion), bit by bit, independent of the vehicle."""
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = (crc >> 1) ^ (0xEDB88320 if crc & 1 else 0)
    return crc


class QgcLikeClient:
    """The requests of QGC's connect sequence over a MavClient; `steps` records each completed step."""

    def __init__(self, client: MavClient) -> None:
        self.c = client
        self.steps: list[str] = []
        self.ftp_seq = 0
        self.parser = D.MAVLink(None)
        self.parser.robust_parsing = True

    def typed(self, msg):
        """A message pymavlink's common does not know, decoded with the vehicle's dialect."""
        got = [m for m in self.parser.parse_buffer(bytes(msg.get_msgbuf())) or [] if not m.get_type().startswith(
            ("BAD", "UNKNOWN"))]
        return got[0] if got else None

    def request_message(self, msg_id: int, name: str):
        """REQUEST_MESSAGE msg_id once; (the message, its COMMAND_ACK), both within ANSWER_S."""
        c = self.c
        c.drain()
        c.command_long(mavlink.MAV_CMD_REQUEST_MESSAGE, msg_id)
        found = ack = None
        for msg in c.messages(ANSWER_S):
            if msg.get_type() == "COMMAND_ACK" and msg.command == mavlink.MAV_CMD_REQUEST_MESSAGE:
                ack = msg
            elif found is None and raw_msgid(msg) == msg_id:
                found = msg if msg.get_type() == name else self.typed(msg)
            if found is not None and ack is not None:
                self.steps.append(name)
                return found, ack
        raise AssertionError(f"REQUEST_MESSAGE {msg_id}: {name} {found}, ACK {ack} within {ANSWER_S} s")

    # ----- FTP
    def ftp_send(self, opcode: int, session: int = 0, offset: int = 0, data: bytes = b"", size: int | None = None):
        seq = self.ftp_seq
        self.ftp_seq = (self.ftp_seq + 1) & 0xFFFF
        payload = struct.pack("<HBBBBBBI", seq, session, opcode, len(data) if size is None else size, 0, 0, 0,
                              offset) + data
        self.c.mav.file_transfer_protocol_send(0, 1, 1, list(payload + bytes(251 - len(payload))))
        return seq

    def ftp_replies(self, seq: int):
        """The FTP replies to request seq (seq + 1, + 2, ... for a burst), from the vehicle's component 1 and
        addressed to us; AssertionError if none comes within ANSWER_S."""
        want = (seq + 1) & 0xFFFF
        while True:
            for msg in self.c.messages(ANSWER_S):
                if msg.get_type() != "FILE_TRANSFER_PROTOCOL" or msg.get_srcComponent() != 1:
                    continue
                assert (msg.target_network, msg.target_system, msg.target_component) == (0, 255, 190), msg
                raw = bytes(msg.payload)
                h = struct.unpack_from("<HBBBBBBI", raw)  # seq session opcode size req_opcode burst pad offset
                if h[0] != want:
                    continue  # an older reply (QGC ignores them too)
                yield h, raw[12:12 + h[3]]
                want = (want + 1) & 0xFFFF
                break
            else:
                raise AssertionError(f"no FTP reply seq {want} within {ANSWER_S} s")

    def ftp_download(self, uri: str) -> bytes:
        """FTPManager::download of an mftp:// URI: open, bursts from the expected offset until NAK EOF, reset.
        The path is made as QGC's _parseURI makes it: 'mftp:/' cut off, '[;comp=N]' removed (leaving '//')."""
        assert uri.startswith("mftp://[;comp=1]/"), uri
        path = uri[len("mftp:/"):].replace("[;comp=1]", "").encode()
        assert path.startswith(b"//")
        seq = self.ftp_send(OPEN_RO, data=path)
        h, data = next(self.ftp_replies(seq))
        assert (h[2], h[4], h[3]) == (ACK, OPEN_RO, 4), f"open {path}: {h} {data}"
        session, size = h[1], struct.unpack("<I", data)[0]
        out = bytearray()
        for _ in range(1000):  # bursts
            seq = self.ftp_send(BURST, session=session, offset=len(out), size=MAX_DATA)
            for h, data in self.ftp_replies(seq):
                assert h[4] == BURST and h[1] == session, h
                if h[2] == NAK:
                    assert data[0] == EOF and len(out) == size, f"burst ended {h} {data} at {len(out)} of {size}"
                    seq = self.ftp_send(RESET)
                    h, _ = next(self.ftp_replies(seq))
                    assert (h[2], h[4]) == (ACK, RESET), h
                    self.steps.append(f"ftp {uri}")
                    return bytes(out)
                assert h[2] == ACK and h[7] == len(out), f"chunk {h} at {len(out)}"
                out += data
                if h[5]:  # burst_complete: ask for the next burst
                    break
        raise AssertionError("download did not end")

    # ----- parameters, plans, telemetry
    def parameters(self) -> tuple[dict, object]:
        """PARAM_REQUEST_LIST once: ({name: PARAM_VALUE}, the _HASH_CHECK PARAM_VALUE)."""
        c = self.c
        c.drain()
        c.mav.param_request_list_send(1, 1)
        by_index, hash_msg, count = {}, None, None
        for msg in c.messages(15.0):
            if msg.get_type() != "PARAM_VALUE":
                continue
            if msg.param_id == "_HASH_CHECK":
                assert hash_msg is None and not by_index, "PX4 sends the hash once, before the parameters"
                hash_msg = msg
                continue
            count = msg.param_count
            by_index.setdefault(msg.param_index, msg)
            if len(by_index) == count:
                self.steps.append("parameters")
                return {m.param_id: m for _, m in sorted(by_index.items())}, hash_msg
        raise AssertionError(f"parameter list incomplete: {len(by_index)} of {count}")

    def plan_count(self, mission_type: int) -> int:
        """MISSION_REQUEST_LIST of mission_type once; the MISSION_COUNT's count (of that type)."""
        c = self.c
        c.drain()
        c.mav.mission_request_list_send(1, 1, mission_type)
        msg = c.wait(lambda m: m.get_type() == "MISSION_COUNT" and m.mission_type == mission_type, ANSWER_S,
                     f"MISSION_COUNT type {mission_type}")
        self.steps.append(f"plan {mission_type}")
        return msg.count


def value_bits(msg) -> bytes:
    """The 4 bytes a PARAM_VALUE's float carries (INT32 bit for bit)."""
    return struct.pack("<f", msg.param_value)


def test_qgroundcontrols_initial_connect_sequence_completes_without_retries():
    """GIVEN a vehicle on the ground (speedup 1, as QGC sees a real one)
    WHEN a QGC-like client runs the initial connect sequence, each request once
    THEN AUTOPILOT_VERSION, PROTOCOL_VERSION (max 200), COMPONENT_METADATA and COMPONENT_INFORMATION are answered and
    ACCEPTED; the general metadata downloads over FTP with the advertised CRC and names the parameter metadata by an
    mftp URI with a CRC that the download matches; the parameter list is complete and PX4's _HASH_CHECK (UINT32,
    before the parameters, index 65535, not counted) equals the hash recomputed from the values received, and a
    PARAM_REQUEST_READ of _HASH_CHECK gives it again; the metadata parses as JSON and names exactly the vehicle's
    parameters with their type and a range holding the value; mission, fence and rally counts come back; and
    GLOBAL_POSITION_INT (home's lat/lon) and HOME_POSITION from component 1 and EXTENDED_SYS_STATE arrive."""
    with running_vehicle(speedup=1) as (proc, port):
        client = MavClient(port)
        try:
            client.connect()
            q = QgcLikeClient(client)
            av, ack = q.request_message(mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION, "AUTOPILOT_VERSION")
            assert ack.result == mavlink.MAV_RESULT_ACCEPTED and av.flight_sw_version >= 0x01040100
            pv, ack = q.request_message(300, "PROTOCOL_VERSION")
            assert ack.result == mavlink.MAV_RESULT_ACCEPTED and pv is not None and pv.max_version == 200

            cm, ack = q.request_message(397, "COMPONENT_METADATA")
            assert ack.result == mavlink.MAV_RESULT_ACCEPTED and cm is not None, cm
            ci, ack = q.request_message(395, "COMPONENT_INFORMATION")
            assert ack.result == mavlink.MAV_RESULT_ACCEPTED
            assert (ci.general_metadata_uri, ci.general_metadata_file_crc) == (cm.uri, cm.file_crc)

            general_bytes = q.ftp_download(cm.uri)
            assert crc32part(general_bytes) == cm.file_crc
            general = json.loads(general_bytes)
            (entry,) = [e for e in general["metadataTypes"] if e["type"] == 1]  # COMP_METADATA_TYPE_PARAMETER
            params_bytes = q.ftp_download(entry["uri"])
            assert crc32part(params_bytes) == entry["fileCrc"]
            metadata = json.loads(params_bytes)
            assert metadata["version"] == 1

            values, hash_msg = q.parameters()
            assert hash_msg is not None, "no _HASH_CHECK"
            assert (hash_msg.param_type, hash_msg.param_index) == (mavlink.MAV_PARAM_TYPE_UINT32, 65535)
            assert hash_msg.param_count == len(values)
            crc = 0
            for name, msg in values.items():  # index order
                crc = crc32part(name.encode() + value_bits(msg), crc)
            assert struct.unpack("<I", value_bits(hash_msg))[0] == crc, "the hash is not PX4's CRC of the values"
            again = client.param_read("_HASH_CHECK", timeout_s=ANSWER_S)
            assert value_bits(again) == value_bits(hash_msg)

            meta = {p["name"]: p for p in metadata["parameters"]}
            assert set(meta) == set(values)
            for name, msg in values.items():
                p = meta[name]
                if msg.param_type == PARAM_INT32:
                    assert p["type"] == "Int32", name
                    value = struct.unpack("<i", value_bits(msg))[0]
                else:
                    assert msg.param_type == PARAM_REAL32 and p["type"] == "Float", name
                    value = msg.param_value
                assert p["min"] - 1e-6 * abs(p["min"]) <= value <= p["max"] + 1e-6 * abs(p["max"]), (name, value, p)
                assert p["shortDesc"] and p["group"]

            assert [q.plan_count(t) for t in (0, 1, 2)] == [0, 0, 0]

            client.wait_ready(timeout_s=ANSWER_S + 10)  # home is set with the simulated GPS fix
            seen = client.collect(["GLOBAL_POSITION_INT", "HOME_POSITION", "EXTENDED_SYS_STATE"], 2.5, timeout_s=15,
                                  head=True)
            gpi = [m for m in seen["GLOBAL_POSITION_INT"] if m.get_srcComponent() == 1]
            assert gpi and abs(gpi[-1].lat - HOME[0] * 1e7) < 100 and abs(gpi[-1].lon - HOME[1] * 1e7) < 100
            assert [m for m in seen["HOME_POSITION"] if m.get_srcComponent() == 1]
            assert seen["EXTENDED_SYS_STATE"]
            q.steps.append("telemetry")
            assert q.steps == ["AUTOPILOT_VERSION", "PROTOCOL_VERSION", "COMPONENT_METADATA", "COMPONENT_INFORMATION",
                               f"ftp {cm.uri}", f"ftp {entry['uri']}", "parameters", "plan 0", "plan 1", "plan 2",
                               "telemetry"], "connect sequence not complete"
            counters = proc.counters()
            assert counters["server"]["handler_errors"] == 0
            assert counters["ftp"]["sessions_opened"] == 2 and counters["ftp"]["resent"] == 0
        finally:
            client.close()
