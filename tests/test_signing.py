"""MAVLink 2 signing: the receive-side check (pure), and a signed vehicle against forgeries over loopback.

The forgeries are built with pymavlink's generated classes: unsigned frames, frames signed with a wrong key,
replays of frames that were signed with the right key, and MAVLink 1 frames. A signed vehicle must handle none
of them, count each kind, and still serve the signed client, also after a forged frame with a far-future
timestamp (the pymavlink receive-path weakness this guards against: it records the timestamp before checking
the signature).
"""

from __future__ import annotations

import json
import math
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from flightstack.mavlink import dialect as dialect_module
from flightstack.mavlink import signing
from flightstack.mavlink.signing import SignatureChecker, Verdict
from tests.support.mavclient import (
    GCS_COMPID,
    GCS_SYSID,
    PARAM_REAL32,
    VEHICLE_COMPID,
    VEHICLE_SYSID,
    MavClient,
    running_vehicle,
)
from tests.support.mission_gcs import MissionGcs, keys, waypoint
from tests.support.vehicle import ROOT, VehicleProcess, free_udp_port

D = dialect_module.load()
KEY = bytes(range(1, 33))
WRONG_KEY = bytes(range(101, 133))
ONE_MINUTE = int(60 * signing.TIMESTAMP_UNITS_PER_S)
ARM = D.MAV_CMD_COMPONENT_ARM_DISARM


TEN_YEARS = 10 * 365 * 24 * 3600 * signing.TIMESTAMP_UNITS_PER_S


def now_ts() -> int:
    """The signing timestamp of now (wall clock, as a ground station stamps its frames)."""
    return signing.unix_to_timestamp(time.time())


def sender(key: bytes | None, timestamp: int | None = None, link_id: int = 0, sysid: int = GCS_SYSID,
           compid: int = GCS_COMPID):
    """A pymavlink MAVLink object that packs frames signed with `key` (None: unsigned) from `timestamp` on."""
    mav = D.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    signing.configure_outgoing(mav, key, link_id)
    mav.signing.timestamp = now_ts() if timestamp is None else timestamp
    return mav


def parse(frame: bytes):
    """The one message in `frame`, parsed as our links parse (generated parser, no key)."""
    p = D.MAVLink(None)
    p.robust_parsing = True
    (msg,) = p.parse_buffer(frame)
    return msg


def command_frame(mav, v1: bool = False) -> bytes:
    """COMMAND_LONG arm, packed by `mav`."""
    return mav.command_long_encode(VEHICLE_SYSID, VEHICLE_COMPID, ARM, 0, 1, 0, 0, 0, 0, 0, 0).pack(
        mav, force_mavlink1=v1)


def heartbeat_frame(mav) -> bytes:
    """A GCS HEARTBEAT packed by `mav`."""
    return mav.heartbeat_encode(D.MAV_TYPE_GCS, D.MAV_AUTOPILOT_INVALID, 0, 0, 0).pack(mav)


# ----- the check, pure -----

def test_a_frame_signed_with_the_key_is_accepted_and_opens_its_stream():
    """GIVEN a checker with KEY WHEN a frame signed with KEY arrives THEN it is SIGNED and its stream is known."""
    checker = SignatureChecker(KEY, now_ts())
    assert checker.check(parse(command_frame(sender(KEY)))) is Verdict.SIGNED
    assert (0, GCS_SYSID, GCS_COMPID) in checker.streams


def test_wrong_key_is_rejected_and_changes_no_state():
    """GIVEN a checker WHEN a frame signed with another key and a far-future timestamp arrives THEN it is
    rejected, no stream and no local timestamp moves, and the real sender's next frame is accepted."""
    start = now_ts()
    checker = SignatureChecker(KEY, start)
    forged = command_frame(sender(WRONG_KEY, timestamp=start + TEN_YEARS))
    assert checker.check(parse(forged)) is Verdict.BAD_SIGNATURE
    assert checker.streams == {} and checker.local_timestamp == start
    assert checker.check(parse(command_frame(sender(KEY)))) is Verdict.SIGNED


def test_pymavlink_own_check_is_locked_out_by_the_same_forgery():
    """GIVEN pymavlink's own receive path with KEY WHEN the far-future forgery arrives first THEN the real
    sender's frame is refused there (the weakness our checker exists for; if pymavlink fixes it, this test
    tells us the workaround may go)."""
    victim = D.MAVLink(None)
    victim.signing.secret_key = KEY
    victim.signing.timestamp = now_ts()
    forged = command_frame(sender(WRONG_KEY, timestamp=now_ts() + TEN_YEARS))
    assert not victim.check_signature(bytearray(forged), GCS_SYSID, GCS_COMPID)
    assert not victim.check_signature(bytearray(command_frame(sender(KEY))), GCS_SYSID, GCS_COMPID)


def test_a_replayed_frame_is_rejected():
    """GIVEN a frame that was accepted WHEN the same bytes come again THEN REPLAYED."""
    checker = SignatureChecker(KEY, now_ts())
    frame = command_frame(sender(KEY))
    assert checker.check(parse(frame)) is Verdict.SIGNED
    assert checker.check(parse(frame)) is Verdict.REPLAYED


def test_a_new_stream_more_than_a_minute_behind_is_too_old():
    """GIVEN local time NOW WHEN a new stream starts 61 s in the past THEN TOO_OLD; 59 s in the past is fine."""
    start = now_ts()
    checker = SignatureChecker(KEY, start)
    assert checker.check(parse(command_frame(sender(KEY, start - ONE_MINUTE - 100_000)))) is Verdict.TOO_OLD
    assert checker.check(parse(command_frame(sender(KEY, start - ONE_MINUTE + 100_000)))) is Verdict.SIGNED


def test_unsigned_only_what_px4_accepts_unsigned():
    """GIVEN signing on WHEN unsigned HEARTBEAT, unsigned COMMAND_LONG and a MAVLink 1 COMMAND_LONG arrive
    THEN the HEARTBEAT is accepted (not authenticated), the others are rejected by kind."""
    checker = SignatureChecker(KEY, now_ts())
    hb = checker.check(parse(heartbeat_frame(sender(None))))
    assert hb is Verdict.UNSIGNED_ALLOWED and hb.accepted and not hb.authenticated
    assert checker.check(parse(command_frame(sender(None)))) is Verdict.UNSIGNED
    assert checker.check(parse(command_frame(sender(None), v1=True))) is Verdict.MAVLINK1


def test_the_all_zero_key_switches_signing_off():
    """GIVEN the all-zero key THEN the checker is disabled and accepts unsigned frames."""
    checker = SignatureChecker(bytes(32), now_ts())
    assert not checker.enabled
    assert checker.check(parse(command_frame(sender(None)))).accepted


def test_key_files_hex_or_raw_and_clear_errors(tmp_path):
    """GIVEN key files WHEN loaded THEN 64 hex digits and 32 raw bytes work; anything else is a clear error."""
    hexfile, rawfile, bad = tmp_path / "k.hex", tmp_path / "k.bin", tmp_path / "bad"
    hexfile.write_text(KEY.hex() + "\n")
    rawfile.write_bytes(KEY)
    bad.write_text("not a key")
    assert signing.load_key_file(hexfile) == KEY == signing.load_key_file(rawfile)
    with pytest.raises(signing.SigningKeyError, match="64 hexadecimal digits"):
        signing.load_key_file(bad)
    with pytest.raises(signing.SigningKeyError, match="cannot read"):
        signing.load_key_file(tmp_path / "missing")


# ----- a signed vehicle over loopback -----

@pytest.fixture
def key_file(tmp_path):
    path = tmp_path / "signing.key"
    signing.write_key_file(path, KEY)
    return path


def signed_client(port: int) -> MavClient:
    client = MavClient(port)
    client.enable_signing(KEY)
    client.heartbeat()
    client.connect()
    return client


def wait_counters(proc, want: dict[str, int], timeout_s: float = 30.0) -> dict:
    """The vehicle's link counters once every `want` counter reached its value (bounded). Each counters() call
    waits for the vehicle's own answer (its next I/O tick), so the loop is paced by the vehicle, not a sleep."""
    deadline = time.monotonic() + timeout_s
    while True:
        (link,) = proc.counters()["links"].values()
        if all(link[k] >= v for k, v in want.items()) or time.monotonic() > deadline:
            return link


def forgery_burst(proc, sock, port: int, frames: list[bytes], copies: int, counter: str,
                  per_datagram: int = 20, chunk_copies: int = 100) -> None:
    """Send `copies` of every frame, `per_datagram` frames to a datagram, in chunks; after each chunk wait
    until the vehicle counted it under `counter` (flow control, so no socket buffer overflows)."""
    start = wait_counters(proc, {})[counter]
    sent = 0
    for _ in range(0, copies, chunk_copies):
        chunk = [f for _ in range(chunk_copies) for f in frames]
        for i in range(0, len(chunk), per_datagram):
            sock.sendto(b"".join(chunk[i:i + per_datagram]), ("127.0.0.1", port))
        sent += len(chunk)
        got = wait_counters(proc, {counter: start + sent})[counter]
        assert got == start + sent, (counter, got - start, sent)


def test_signed_vehicle_ignores_1000_of_each_forgery_and_counts_them(key_file):
    """1,000 each of unsigned, wrong-key, replayed and MAVLink 1 copies of COMMAND_LONG (arm), PARAM_SET,
    MISSION_COUNT + MISSION_ITEM_INT and SET_POSITION_TARGET_LOCAL_NED change nothing and are counted."""
    with running_vehicle("--signing-key-file", str(key_file), speedup=5) as (proc, port):
        client = signed_client(port)
        gcs = MissionGcs(client)
        mission = [waypoint(0, 0, 5), waypoint(10, 0, 5)]
        assert gcs.upload(mission).ack.type == 0
        client.set_param_real("MPC_XY_CRUISE", 4.0)

        def messages(mav):
            return [
                mav.command_long_encode(VEHICLE_SYSID, VEHICLE_COMPID, ARM, 0, 1, 0, 0, 0, 0, 0, 0),
                mav.param_set_encode(VEHICLE_SYSID, VEHICLE_COMPID, b"MPC_XY_CRUISE", 9.0, PARAM_REAL32),
                mav.mission_count_encode(VEHICLE_SYSID, VEHICLE_COMPID, 1, 0),
                mav.mission_item_int_encode(VEHICLE_SYSID, VEHICLE_COMPID, 0, 6, 16, 0, 1, 0, 0, 0, 0,
                                            473977420, 85455940, 50.0, 0),
                mav.set_position_target_local_ned_encode(0, VEHICLE_SYSID, VEHICLE_COMPID, 1, 0b110111111000,
                                                         5, 5, -5, 0, 0, 0, 0, 0, 0, 0, 0),
            ]

        unsigned = sender(None)
        wrong = sender(WRONG_KEY)
        v1 = sender(None)
        kinds = {
            "rejected_unsigned": [m.pack(unsigned) for m in messages(unsigned)],
            "rejected_bad_signature": [m.pack(wrong) for m in messages(wrong)],
            "rejected_mavlink1": [m.pack(v1, force_mavlink1=True) for m in messages(v1)],
        }
        sock = client.m.port  # from the signed client's own address: being a peer must not help a forgery
        for counter, frames in kinds.items():
            forgery_burst(proc, sock, port, frames, 1000, counter)
        # replays: frames signed with the right key on a stream the vehicle has already seen a newer frame of
        # (what a recording of the real ground station's traffic is once it has sent anything after it)
        replay_mav = sender(KEY, link_id=7)
        old = [m.pack(replay_mav) for m in messages(replay_mav)]
        signed_before = wait_counters(proc, {})["signed_ok"]
        sock.sendto(heartbeat_frame(replay_mav), ("127.0.0.1", port))  # newest on stream 7
        wait_counters(proc, {"signed_ok": signed_before + 1})
        forgery_burst(proc, sock, port, old, 1000, "rejected_replayed")

        hb = client.heartbeat_msg()
        assert not hb.base_mode & D.MAV_MODE_FLAG_SAFETY_ARMED
        assert hb.custom_mode != (6 << 16), "offboard entered from forged setpoints"
        assert math.isclose(client.param_read("MPC_XY_CRUISE").param_value, 4.0)
        assert [k[1:] for k in gcs.keys()] == [k[1:] for k in keys(mission)]
        server = proc.counters()["server"]
        assert server["handler_errors"] == 0


def test_forged_future_timestamp_does_not_lock_out_the_signed_client(key_file):
    """A wrong-key frame with the client's own ids, link id and a timestamp ten years ahead: the signed
    client's next PARAM_SET still works and the forgery is counted."""
    with running_vehicle("--signing-key-file", str(key_file), speedup=5) as (proc, port):
        client = signed_client(port)
        future = now_ts() + TEN_YEARS
        forged = sender(WRONG_KEY, timestamp=future)
        client.send_raw(forged.param_set_encode(VEHICLE_SYSID, VEHICLE_COMPID, b"MPC_XY_CRUISE", 7.0,
                                                PARAM_REAL32).pack(forged))
        wait_counters(proc, {"rejected_bad_signature": 1})
        client.set_param_real("MPC_XY_CRUISE", 3.5)
        assert math.isclose(client.param_read("MPC_XY_CRUISE").param_value, 3.5)


def test_unsigned_client_gets_no_telemetry_and_no_answers(key_file):
    """An unsigned GCS on a signed vehicle: its HEARTBEAT is accepted (as PX4 does) but never makes it a
    telemetry destination, and its requests are rejected."""
    with running_vehicle("--signing-key-file", str(key_file), speedup=5) as (proc, port):
        plain = MavClient(port)
        plain.mav.param_request_read_send(VEHICLE_SYSID, VEHICLE_COMPID, b"MPC_XY_CRUISE", -1)
        assert plain.recv(1.0) is None
        link = wait_counters(proc, {"rejected_unsigned": 1, "unsigned_accepted": 1})
        assert link["rejected_unsigned"] >= 1 and link["unsigned_accepted"] >= 1


def test_setup_signing_first_key_then_only_with_the_current_key_and_never_armed(tmp_path):
    """SETUP_SIGNING as PX4: the first key is taken unsigned; changing it needs a frame signed with the current
    key; it is refused while armed; the key appears in no parameter and nowhere in the process's output."""
    new_key = bytes(range(201, 233))
    with running_vehicle(speedup=5) as (proc, port):
        client = MavClient(port)
        client.connect()
        client.mav.setup_signing_send(VEHICLE_SYSID, VEHICLE_COMPID, list(KEY), now_ts())
        client.wait(lambda m: m.get_type() == "HEARTBEAT" and bytes(m.get_msgbuf())[2] & 1, 5.0,
                    "a signed vehicle HEARTBEAT")
        # from now on only signed frames count: an unsigned attempt to replace the key is rejected
        client.mav.setup_signing_send(VEHICLE_SYSID, VEHICLE_COMPID, list(WRONG_KEY), now_ts())
        wait_counters(proc, {"rejected_unsigned": 1})
        client.enable_signing(KEY)
        client.heartbeat()
        client.set_param_real("MPC_XY_CRUISE", 6.0)  # the first key is in force
        names = set()
        for index in range(3):
            names.add(client.param_read(index=index).param_id)
        assert not any("SIG" in n or "KEY" in n for n in names)
        # armed: refused
        assert client.command(ARM, 1, 21196).result == D.MAV_RESULT_ACCEPTED
        client.mav.setup_signing_send(VEHICLE_SYSID, VEHICLE_COMPID, list(new_key), now_ts())
        client.wait(lambda m: m.get_type() == "STATUSTEXT" and "refused" in m.text, 5.0, "the refusal STATUSTEXT")
        assert proc.counters()["server"]["signing_refused"] == 1
        assert client.command(ARM, 0, 21196).result == D.MAV_RESULT_ACCEPTED
        # disarmed, signed with the current key: the change is taken, the old key stops working
        client.mav.setup_signing_send(VEHICLE_SYSID, VEHICLE_COMPID, list(new_key), now_ts())
        client.enable_signing(new_key)  # what the vehicle says next is signed with the new key
        client.wait(lambda m: m.get_type() == "STATUSTEXT" and "key updated" in m.text, 5.0, "key updated")
        client.set_param_real("MPC_XY_CRUISE", 6.5)


def test_key_never_appears_in_the_vehicle_output(key_file):
    """The signing key is printed nowhere: not in the ready line, the counters, stdout or stderr."""
    port_proc = subprocess.run(
        [sys.executable, "-m", "flightstack", "run", "--mavlink", "udpin:127.0.0.1:0", "--duration", "0.5",
         "--speedup", "50", "--signing-key-file", str(key_file)],
        cwd=ROOT, capture_output=True, text=True, timeout=60, env=dict(os.environ, PYTHONUNBUFFERED="1"))
    assert port_proc.returncode == 0, port_proc.stderr
    assert "signing on" in port_proc.stdout
    text = port_proc.stdout + port_proc.stderr
    assert KEY.hex() not in text and KEY.hex().upper() not in text and str(list(KEY)) not in text


@pytest.mark.parametrize("content,reason", [(b"short", "64 hexadecimal digits"), (bytes(32).hex().encode(),
                                                                                  "all-zero key")])
def test_bad_key_file_is_a_clear_error(tmp_path, content, reason):
    """A key file that cannot be used: exit 2 with one clear line, no traceback."""
    path = tmp_path / "k"
    path.write_bytes(content)
    done = subprocess.run([sys.executable, "-m", "flightstack", "run", "--signing-key-file", str(path)],
                          cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert done.returncode == 2 and reason in done.stderr and "Traceback" not in done.stderr, done.stderr


def vehicle_local_port(ready: str) -> int:
    """The vehicle's own UDP port from its ready line ('... (local N)')."""
    return int(ready.rsplit("(local ", 1)[1].split(")")[0])


@pytest.mark.timeout(180)
def test_signed_ground_station_flies_the_helix_after_forged_future_frames(tmp_path, key_file):
    """`groundstation fly --signing-key-file` against a signed vehicle flies the helix mission to the end, after
    wrong-key frames with far-future timestamps were sent to both sides (with the ground station's and the
    vehicle's ids); an unsigned ground station against the same vehicle fails with a clear error instead."""
    gs_port = free_udp_port()
    # --duration is only a safety net for an orphaned vehicle: 3600 sim s is the test's 180 s timeout at 20x (600
    # was 30 s of wall time, which two ground-station start-ups and the unsigned run's 5 s used up on a loaded
    # machine: the vehicle stopped mid-flight and the flight read 2.2 m off)
    with VehicleProcess("--mavlink", f"udpout:127.0.0.1:{gs_port}", "--speedup", "20", "--duration", "3600",
                        "--signing-key-file", str(key_file)) as proc:
        vehicle_port = vehicle_local_port(proc.ready)
        forger = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        with forger:
            as_gcs = sender(WRONG_KEY, timestamp=now_ts() + TEN_YEARS)
            forger.sendto(command_frame(as_gcs), ("127.0.0.1", vehicle_port))
            as_vehicle = sender(WRONG_KEY, timestamp=now_ts() + TEN_YEARS, sysid=VEHICLE_SYSID,
                                compid=VEHICLE_COMPID)
            forger.sendto(heartbeat_frame(as_vehicle), ("127.0.0.1", gs_port))
        wait_counters(proc, {"rejected_bad_signature": 1})
        unsigned = fly_gs(gs_port, tmp_path, "--timeout", "5")
        assert unsigned.returncode == 1 and "Traceback" not in unsigned.stderr
        assert not json.loads(unsigned.stdout)["ok"]
        done = fly_gs(gs_port, tmp_path, "--signing-key-file", str(key_file))
    assert done.returncode == 0, done.stderr
    summary = json.loads(done.stdout)
    assert summary["ok"] and summary["max_cross_track_m"] <= 0.05
    assert KEY.hex() not in done.stdout + done.stderr
    assert KEY.hex().encode() not in Path(summary["log"]).read_bytes()


def fly_gs(port: int, log_dir, *extra: str) -> subprocess.CompletedProcess:
    """`groundstation fly` of a 15 s helix mission on udpin:127.0.0.1:port, JSON summary."""
    return subprocess.run([sys.executable, "-m", "groundstation", "fly", "--connect", f"udpin:127.0.0.1:{port}",
                           "--log-dir", str(log_dir), "--json", "--duration", "15", *extra], cwd=ROOT,
                          capture_output=True, text=True, timeout=150)


def test_a_key_from_setup_signing_survives_a_restart_in_the_state_dir(tmp_path):
    """With --state-dir, the key a SETUP_SIGNING sets is kept (0600, in no other state file) and enforced after a
    restart: the unsigned client is ignored, the signed one answered."""
    state = tmp_path / "state"
    with running_vehicle("--state-dir", str(state), speedup=5) as (proc, port):
        client = MavClient(port)
        client.connect()
        client.mav.setup_signing_send(VEHICLE_SYSID, VEHICLE_COMPID, list(KEY), now_ts())
        client.wait(lambda m: m.get_type() == "HEARTBEAT" and bytes(m.get_msgbuf())[2] & 1, 5.0,
                    "a signed vehicle HEARTBEAT")
        client.close()
    key_file = state / "signing.key"
    assert key_file.stat().st_mode & 0o777 == 0o600
    assert signing.load_key_file(key_file) == KEY
    for other in state.iterdir():
        if other != key_file:
            assert KEY.hex().encode() not in other.read_bytes()
    with running_vehicle("--state-dir", str(state), speedup=5) as (proc, port):
        assert "signing on" in proc.ready
        plain = MavClient(port)
        plain.mav.param_request_read_send(VEHICLE_SYSID, VEHICLE_COMPID, b"MPC_XY_CRUISE", -1)
        assert plain.recv(1.0) is None
        plain.close()
        client = signed_client(port)
        assert client.param_read("MPC_XY_CRUISE").param_id == "MPC_XY_CRUISE"


def test_regression_setup_signing_with_a_64_bit_initial_timestamp_is_refused():
    """Regression (found by the fuzz test): SETUP_SIGNING with initial_timestamp 2**64 - 1 lifted the signer's
    timestamp past 64 bits and the next telemetry frame raised in pymavlink's signer, out of the I/O loop.
    GIVEN an in-process vehicle WHEN that SETUP_SIGNING arrives THEN it is refused, signing stays off, and the
    I/O tick still sends."""
    from flightstack.app import App, RunConfig

    app = App(RunConfig(links=[("udpin:127.0.0.1:0", "normal", None)]))
    peer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        peer.bind(("127.0.0.1", 0))
        gcs = sender(None)
        peer.sendto(heartbeat_frame(gcs), ("127.0.0.1", app.links[0].local_port))
        app.server.io()  # the GCS is now a telemetry peer: what the vehicle sends gets packed (and signed)
        assert app.links[0].peers
        msg = parse(gcs.setup_signing_encode(VEHICLE_SYSID, VEHICLE_COMPID, list(KEY), (1 << 64) - 1).pack(gcs))
        ls = app.server.links[0]
        app.server.dispatch(ls, msg, peer.getsockname())
        assert app.server.stats.signing_refused == 1 and not app.server.signing.enabled
        app.vehicle.step(10)
        app.server.io()
        assert app.server.stats.handler_errors == 0
    finally:
        app.close()
        peer.close()
