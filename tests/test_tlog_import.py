"""`groundstation import`: .tlog framing and decode (against pymavlink), damaged and bad input, the non-helix summary,
and one flight end to end (a real vehicle, MAVProxy logging it, `groundstation fly` flying through MAVProxy).

The unit tests build their .tlog files with pymavlink's own encoder (MAVLink 2, signed and unsigned, truncated
payloads, MAVLink 1), so the fast path is checked against an independent implementation, field by field.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav2

from groundstation import tlog_scan
from groundstation.cli import main
from groundstation.summary import read_log, summarize
from groundstation.tlog import STAMP
from groundstation.tlog_import import mode_name

sys.path.insert(0, str(Path(__file__).parent))
from support.mavproxy_process import MavproxyProcess  # noqa: E402
from support.vehicle import ROOT, VehicleProcess, free_udp_port  # noqa: E402

T0_US = 1_766_000_000_000_000  # a receive time (us since the epoch)
PX4_MISSION = (4 << 16) | (4 << 24)  # custom_mode of AUTO.MISSION
PX4_LOITER = (4 << 16) | (3 << 24)
KEY = bytes(range(32))


def encoder(sysid: int = 1, compid: int = 1, signed: bool = False) -> mav2.MAVLink:
    m = mav2.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    m.robust_parsing = True
    if signed:
        m.signing.secret_key = KEY
        m.signing.sign_outgoing = True
        m.signing.timestamp = 1
    return m


def flight_frames(n_pos: int = 200, signed: bool = False, autopilot: int = 12, custom_mode: int = PX4_MISSION,
                  circle_m: float = 5.0) -> list[bytes]:
    """A small flight as pymavlink encodes it: heartbeats (a GCS's too), positions on a circle climbing to 10 m,
    attitude, setpoints, a STATUSTEXT and a kind the layout does not use (GLOBAL_POSITION_INT)."""
    v, gcs = encoder(signed=signed), encoder(255, 190)
    out = [gcs.heartbeat_encode(6, 8, 0, 0, 4).pack(gcs)]
    for k in range(n_pos):
        t_ms = 1000 + 20 * k
        if k % 50 == 0:
            mode = custom_mode if k < n_pos // 2 else PX4_LOITER
            out.append(v.heartbeat_encode(2, autopilot, 128 | 1, mode, 4).pack(v))
        a = 2 * math.pi * k / n_pos
        out.append(v.local_position_ned_encode(t_ms, circle_m * math.cos(a), circle_m * math.sin(a),
                                               -10.0 * k / (n_pos - 1), 0.0, 0.0, 0.0).pack(v))
        out.append(v.attitude_quaternion_encode(t_ms, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0).pack(v))
        out.append(v.attitude_encode(t_ms, 0.01 * k, -0.01 * k, 0.5, 0.1, 0.2, 0.3).pack(v))
        out.append(v.position_target_local_ned_encode(t_ms, 1, 0, 1.0, 2.0, 0.0, 0, 0, 0, 0, 0, 0, 0, 0).pack(v))
        out.append(v.global_position_int_encode(t_ms, 473977420, 85455940, 488000, 1000, 0, 0, 0, 0).pack(v))
        if k == 10:
            out.append(v.statustext_encode(6, b"takeoff").pack(v))
    return out


def write_tlog(path: Path, frames: list[bytes]) -> list[int]:
    """Write frames as .tlog records (stamps 1 ms apart); the byte offset of each record."""
    offsets, at = [], 0
    with open(path, "wb") as f:
        for k, frame in enumerate(frames):
            offsets.append(at)
            rec = STAMP.pack(T0_US + 1000 * k) + frame
            f.write(rec)
            at += len(rec)
    return offsets


def pymavlink_messages(frames: list[bytes]) -> list:
    m = mav2.MAVLink(None)
    m.robust_parsing = True
    if any(len(f) > 2 and f[0] == 0xFD and f[2] & 1 for f in frames):
        m.signing.secret_key = KEY
        m.signing.allow_unsigned_callback = lambda _mav, _msgid: True  # the GCS's heartbeat is unsigned
    out = []
    for frame in frames:
        out.extend(m.parse_buffer(frame) or [])
    return out


# ---------------------------------------------------------------------------------------------------------------
# framing and decode
# ---------------------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("signed", [False, True])
def test_fast_path_decode_equals_pymavlink_field_by_field(signed):
    """Every record is framed (signed ones with their 13-byte signature), and every decoded field equals what
    pymavlink's parser returns for the same frame, MAVLink 2 truncated payloads and MAVLink 1 frames included."""
    frames = flight_frames(60, signed=signed)
    v1 = mav2.MAVLink(None, srcSystem=1, srcComponent=1)
    v1.WIRE_PROTOCOL_VERSION = "1.0"
    frames.append(v1.attitude_encode(5000, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0).pack(v1, force_mavlink1=True))
    assert frames[-1][0] == 0xFE
    assert any(len(f) - 12 - (13 if signed else 0) < 28 for f in frames if f[7] == 32)  # zeros truncated
    data = b"".join(STAMP.pack(T0_US + k) + f for k, f in enumerate(frames))
    records = tlog_scan.scan_records(data)
    assert records.damage is None and len(records) == len(frames)
    assert records.time_us[0] == T0_US and records.end_offset == len(data)
    buf = np.frombuffer(data, np.uint8)
    table = tlog_scan.dialect()
    ref = pymavlink_messages(frames)
    assert len(ref) == len(frames)
    compared = 0
    for msgid in np.unique(records.msgid).tolist():
        idx = np.flatnonzero(records.msgid == msgid)
        cls = table.classes[msgid]
        got = tlog_scan.decode(buf, records, idx, cls)
        want = [m for m in ref if m.get_msgId() == msgid]
        assert len(want) == len(got)
        for row, m in zip(got, want, strict=True):
            for name in cls.ordered_fieldnames:
                value, mine = getattr(m, name), row[name]
                if isinstance(value, str | bytes):
                    value = value.encode("latin-1") if isinstance(value, str) else value
                    assert bytes(mine).rstrip(b"\0") == value.rstrip(b"\0"), (cls.msgname, name)
                else:
                    assert np.array_equal(np.asarray(value, dtype=mine.dtype), mine), (cls.msgname, name)
                compared += 1
    assert compared > 1000


def test_a_real_fly_tlog_decodes_as_pymavlink_reads_it(tmp_path):
    """Decode == pymavlink on a .tlog written by groundstation.tlog.TlogWriter from pymavlink-encoded frames of a
    flight (every kind, both directions)."""
    from groundstation.tlog import TlogWriter

    frames = flight_frames(100)
    writer = TlogWriter()
    for k, f in enumerate(frames):
        writer.record(f, (T0_US + k * 1000) / 1e6)
    writer.open(tmp_path / "w.tlog")
    writer.close()
    data = (tmp_path / "w.tlog").read_bytes()
    records = tlog_scan.scan_records(data)
    assert records.damage is None and len(records) == len(frames)
    idx = np.flatnonzero(records.msgid == 32)
    lp = tlog_scan.decode(np.frombuffer(data, np.uint8), records, idx, tlog_scan.dialect().classes[32])
    ref = [m for m in pymavlink_messages(frames) if m.get_type() == "LOCAL_POSITION_NED"]
    assert np.array_equal(lp["x"], np.array([m.x for m in ref], dtype=np.float32))
    assert np.array_equal(lp["time_boot_ms"], [m.time_boot_ms for m in ref])


# ---------------------------------------------------------------------------------------------------------------
# damaged and bad input
# ---------------------------------------------------------------------------------------------------------------


def mutate(data: bytes, rng: np.random.Generator) -> tuple[bytes, int, str]:
    """(mutated bytes, offset of the first changed byte, kind) of one seeded mutation."""
    kind = ("truncate", "flip", "garbage", "flips")[int(rng.integers(4))]
    at = int(rng.integers(1, len(data) - 1))
    b = bytearray(data)
    if kind == "truncate":
        return bytes(b[:at]), at, kind
    if kind == "flip":
        b[at] ^= 1 << int(rng.integers(8))
        return bytes(b), at, kind
    if kind == "garbage":
        junk = rng.integers(0, 256, int(rng.integers(1, 40)), dtype=np.uint8).tobytes()
        return bytes(b[:at]) + junk + bytes(b[at:]), at, kind
    for k in sorted(rng.choice(len(b), 5, replace=False)):
        b[k] ^= 0xFF
    return bytes(b), int(min(i for i in range(len(b)) if b[i] != data[i])), kind


@pytest.mark.parametrize("signed", [False, True])
def test_fuzzed_tlogs_convert_every_intact_frame_before_the_damage(tmp_path, capsys, signed):
    """300 seeded mutations of a log with unsigned, resp. signed, vehicle frames (truncation, bit flips, garbage
    between frames, several flips): the scan never raises,
    keeps every record that ends before the first damaged byte exactly as it was, and accepts nothing that is not a
    valid frame (each frame accepted parses in pymavlink with a good CRC); when it stops early, the warning names a
    byte offset at or after the start of the damaged record. The import of each of a few mutants finishes."""
    frames = flight_frames(40, signed=signed)
    path = tmp_path / "clean.tlog"
    offsets = write_tlog(path, frames)
    data = path.read_bytes()
    ends = [o + 8 + len(f) for o, f in zip(offsets, frames, strict=True)]
    originals = set(frames)
    rng = np.random.default_rng(20261218 + signed)
    stopped = 0
    for trial in range(300):
        bad, at, kind = mutate(data, rng)
        records = tlog_scan.scan_records(bad)
        intact = sum(1 for e in ends if e <= at)
        assert len(records) >= intact, (trial, kind, at)
        for k in range(intact):
            assert records.record_offset[k] == offsets[k] and records.msgid[k] == frames[k][7], (trial, kind)
        for k in range(len(records)):  # nothing accepted that pymavlink would reject
            start = int(records.record_offset[k]) + 8
            stop = int(records.record_offset[k + 1]) if k + 1 < len(records) else records.end_offset
            frame = bad[start:stop]
            if frame in originals:
                continue
            parser = mav2.MAVLink(None)
            parser.robust_parsing = True
            msgs = parser.parse_buffer(frame) or []
            assert len(msgs) == 1 and msgs[0].get_type() != "BAD_DATA", (trial, kind, k)
        if records.damage is not None:
            stopped += 1
            start_of_damaged = max([o for o in offsets if o <= at], default=0)
            assert records.end_offset >= start_of_damaged and f"byte {records.end_offset}" in records.damage
        if trial % 60 == 0:
            (tmp_path / "bad.tlog").write_bytes(bad)
            done = cli(capsys, "import", str(tmp_path / "bad.tlog"), "--out", str(tmp_path / f"bad{trial}.rrd"))
            assert "Traceback" not in done.stderr and done.returncode in (0, 2), done.stderr
            if done.returncode == 0 and records.damage:
                assert f"byte {records.end_offset}" in done.stderr
    assert stopped > 150  # most mutations are detected, not silently converted


def test_a_truncated_tlog_imports_up_to_the_damage_with_a_warning(tmp_path, capsys):
    """The last record cut in half: the import warns naming the byte offset, exits 0, converts the frames before."""
    frames = flight_frames(50)
    offsets = write_tlog(tmp_path / "f.tlog", frames)
    data = (tmp_path / "f.tlog").read_bytes()
    cut = offsets[-1] + 10
    (tmp_path / "f.tlog").write_bytes(data[:cut])
    done = cli(capsys, "import", str(tmp_path / "f.tlog"), "--out", str(tmp_path / "f.rrd"), "--json")
    assert done.returncode == 0, done.stderr
    assert f"byte {offsets[-1]}" in done.stderr and "truncated" in done.stderr and "Traceback" not in done.stderr
    out = json.loads(done.stdout)
    assert out["records"] == len(frames) - 1 and out["damage"].startswith(f"byte {offsets[-1]}")
    assert read_log(tmp_path / "f.rrd")["times_s"].size == 50


def run_cli(*args: str) -> subprocess.CompletedProcess:
    """`groundstation ARGS` as a process (exit code, stdout, stderr)."""
    return subprocess.run([sys.executable, "-m", "groundstation", *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=120, env=dict(os.environ, MAVLINK20="1"))


def cli(capsys, *args: str) -> subprocess.CompletedProcess:
    """`groundstation ARGS` in this process (an exception escaping main() is the traceback a user would see)."""
    capsys.readouterr()
    code = main(list(args))
    out, err = capsys.readouterr()
    return subprocess.CompletedProcess(list(args), code, out, err)


def test_bad_input_is_one_line_exit_2_and_nothing_written(tmp_path, capsys):
    """A missing file, a directory, an empty file, a file that is not a tlog, an unwritable --out, a --sysid not in
    the log: one error line, exit 2, no .rrd."""
    good = tmp_path / "good.tlog"
    write_tlog(good, flight_frames(10))
    (tmp_path / "empty.tlog").write_bytes(b"")
    (tmp_path / "text.tlog").write_text("this is not a telemetry log\n" * 10)
    locked = tmp_path / "locked"
    locked.mkdir()
    cases = [
        ([str(tmp_path / "missing.tlog")], "no such file"),
        ([str(tmp_path)], "not a file"),
        ([str(tmp_path / "empty.tlog")], "empty"),
        ([str(tmp_path / "text.tlog")], "not a telemetry log"),
        ([str(good), "--out", str(tmp_path / "nodir" / "x.rrd")], "no such directory"),
        ([str(good), "--out", str(locked)], "not a file"),
        ([str(good), "--sysid", "7"], "no frames from system 7"),
        ([str(good), "--sysid", "0"], "--sysid"),
    ]
    for args, words in cases:
        done = cli(capsys, "import", *args)
        assert done.returncode == 2, (args, done.stderr)
        lines = done.stderr.strip().splitlines()
        assert len(lines) == 1 and words in lines[0] and lines[0].startswith("groundstation: error:"), (args, lines)
    assert not list(tmp_path.rglob("*.rrd"))


# ---------------------------------------------------------------------------------------------------------------
# modes, layout, the flight summary
# ---------------------------------------------------------------------------------------------------------------


def test_a_log_without_local_position_tracks_global_position(tmp_path, capsys):
    """An ArduPilot-like log with GLOBAL_POSITION_INT and ATTITUDE only: the track is the fixes in local NED around
    HOME_POSITION (within the 1e-7 degree quantum), stamped with their boot times, posed with ATTITUDE's angles."""
    from flightstack.frames import LocalProjection

    home = (47.397742, 8.545594, 488.0)
    proj = LocalProjection(*home)
    v = encoder()
    recs = [v.heartbeat_encode(2, 3, 129, 3, 4).pack(v),
            v.home_position_encode(int(home[0] * 1e7), int(home[1] * 1e7), int(home[2] * 1e3), 0, 0, 0,
                                   [1, 0, 0, 0], 0, 0, 0).pack(v)]
    want = []
    for k in range(100):
        north, east, down = 4.0 * math.cos(k / 20), 4.0 * math.sin(k / 20), -0.1 * k
        lat, lon, alt = proj.to_global_int(north, east, down)
        want.append((north, east, down))
        recs.append(v.global_position_int_encode(500 + 100 * k, lat, lon, alt, 0, 0, 0, 0, 0).pack(v))
        recs.append(v.attitude_encode(500 + 100 * k, 0.0, 0.0, 0.5, 0.0, 0.0, 0.0).pack(v))
    write_tlog(tmp_path / "g.tlog", recs)
    done = cli(capsys, "import", str(tmp_path / "g.tlog"), "--out", str(tmp_path / "g.rrd"), "--json")
    assert done.returncode == 0 and "GLOBAL_POSITION_INT" not in json.loads(done.stdout)["unknown_kinds"]
    log = read_log(tmp_path / "g.rrd")
    assert np.allclose(log["times_s"], 0.5 + 0.1 * np.arange(100))
    assert np.abs(log["positions_ned_m"] - np.array(want)).max() < 0.02  # 1e-7 deg ~ 1.1 cm, alt mm
    assert any("GLOBAL_POSITION_INT" in t for _, t, _ in log["texts"]["status/import"])
    s = summarize(tmp_path / "g.rrd")
    assert s["max_altitude_m"] == pytest.approx(9.9, abs=0.002) and s["modes"] == ["AUTO"]


def test_a_helix_mission_uploaded_by_mavproxy_is_a_helix_flight(tmp_path, capsys):
    """`groundstation mission` as a QGC WPL file uploaded by MAVProxy (`wp load`: row 0 is home, lat / lon truncated
    to 1e-7 deg) is found as the helix mission, its waypoints shifted by the home row; another helix is not."""
    from flightstack import frames as fr
    from flightstack.reference.helix import Helix
    from groundstation.mission import helix_mission, to_qgc_wpl

    helix, home, points = Helix(duration_s=10.0), (47.397742, 8.545594, 488.0), 12
    rows = [line.split("\t") for line in to_qgc_wpl(helix_mission(helix, home, points), home).splitlines()[1:]]
    v, gcs = encoder(), encoder(255, 230)
    recs = [v.heartbeat_encode(2, 12, 129, PX4_MISSION, 4).pack(v),
            v.home_position_encode(int(home[0] * 1e7), int(home[1] * 1e7), int(home[2] * 1e3), 0, 0, 0,
                                   [1, 0, 0, 0], 0, 0, 0).pack(v)]
    for r in rows:
        command = int(r[3])
        x, y = (int(float(r[8])), int(float(r[9]))) if command == 178 else (int(float(r[8]) * 1e7),
                                                                            int(float(r[9]) * 1e7))
        recs.append(gcs.mission_item_int_encode(1, 1, int(r[0]), int(r[2]), command, int(r[0]) == 0, 1,
                                                *(float(p) for p in r[4:8]), x, y, float(r[10])).pack(gcs))
    curve = fr.enu_to_ned(helix.curve(200))
    for k, p in enumerate(curve):
        recs.append(v.local_position_ned_encode(1000 + 50 * k, *(p + [0.0, 0.0, -0.003]), 0, 0, 0).pack(v))
        if k in (0, len(curve) - 1):
            recs.append(v.mission_item_reached_encode(3 if k == 0 else points + 2).pack(v))
    write_tlog(tmp_path / "wp.tlog", recs)
    done = cli(capsys, "import", str(tmp_path / "wp.tlog"), "--out", str(tmp_path / "wp.rrd"), "--json",
               "--duration", "10")
    assert done.returncode == 0 and json.loads(done.stdout)["helix"], done.stderr
    s = summarize(tmp_path / "wp.rrd")
    assert s["via"] == "mission" and s["window_rule"] == "mission items" and s["samples"] == 200
    assert s["max_cross_track_m"] == pytest.approx(0.003, abs=1e-4)
    done = cli(capsys, "import", str(tmp_path / "wp.tlog"), "--out", str(tmp_path / "wp2.rrd"), "--json",
               "--duration", "10", "--radius", "2.5")
    assert not json.loads(done.stdout)["helix"]


def test_sysid_picks_the_vehicle(tmp_path, capsys):
    """Two vehicles in one log: the default is the first vehicle HEARTBEAT's system (not the GCS's, which comes
    first), --sysid N converts the other one."""
    first = flight_frames(20, circle_m=5.0)
    second = [mav2.MAVLink(None).parse_buffer(f)[0] for f in flight_frames(30, circle_m=3.0)[1:]]  # no GCS
    v2 = encoder(2, 1)
    frames = first + [m.pack(v2) for m in second]
    write_tlog(tmp_path / "two.tlog", frames)
    for args, sysid, n, radius in (([], 1, 20, 5.0), (["--sysid", "2"], 2, 30, 3.0)):
        out = tmp_path / f"s{sysid}.rrd"
        done = cli(capsys, "import", str(tmp_path / "two.tlog"), "--out", str(out), "--json", *args)
        assert done.returncode == 0, done.stderr
        assert json.loads(done.stdout)["sysid"] == sysid
        log = read_log(out)
        assert log["times_s"].size == n and np.allclose(log["positions_ned_m"][0], [radius, 0.0, 0.0])


def test_an_offboard_helix_is_found_from_its_setpoints(tmp_path, capsys):
    """An OFFBOARD flight whose setpoints are the helix (the vehicle's echo one period late, as fly streams them ahead;
    fly's own SET_POSITION_TARGET_LOCAL_NED stamped with the helix time truncated to ms) imports as a helix flight:
    the window starts at the helix start (ms) and the cross-track is the 5 mm the track was offset by. Without the
    ground station's setpoints (another GCS's log) the start comes from the echo alone, within 20 ms."""
    from flightstack import frames as fr
    from flightstack.reference.helix import Helix
    from flightstack.reference.layout import R_POS

    helix = Helix(duration_s=8.0, ramp_s=2.0)
    t0 = 12.28 + 0.1  # fly's start: the link's time + 0.1 s, a float a little below 12.38
    t0_ms = round(t0 * 1e3)
    v, gcs = encoder(), encoder(255, 190)
    offboard = 6 << 16
    recs = [v.heartbeat_encode(2, 12, 129, PX4_LOITER, 4).pack(v)]
    next_send = t0
    for k in range(0, int((helix.duration_s + 2.0) * 50)):
        t_ms = 11380 + 20 * k
        if k == 10:
            recs.append(v.heartbeat_encode(2, 12, 129, offboard, 4).pack(v))
        tau = min(max(0.0, (t_ms + 20 - t0_ms) / 1e3), helix.duration_s)  # the setpoint sent one period ahead
        sp = fr.enu_to_ned(helix.sample(np.array([tau]))[0, R_POS:R_POS + 3])
        if t_ms >= t0_ms and next_send <= t0 + helix.duration_s:  # as fly streams: stamps truncated to ms
            sent = fr.enu_to_ned(helix.sample(np.array([next_send - t0]))[0, R_POS:R_POS + 3])
            recs.append(gcs.set_position_target_local_ned_encode(int(next_send * 1000), 1, 1, 1, 0b110000000000,
                                                                 *sent, 0, 0, 0, 0, 0, 0, 0, 0).pack(gcs))
            next_send += 0.02
        recs.append(v.position_target_local_ned_encode(t_ms, 1, 0, *sp, 0, 0, 0, 0, 0, 0, 0, 0).pack(v))
        radial = np.array([sp[0], sp[1], 0.0]) / max(1e-9, math.hypot(sp[0], sp[1]))
        pos = sp + 0.005 * radial
        recs.append(v.local_position_ned_encode(t_ms, *pos, 0, 0, 0).pack(v))
    recs.append(v.heartbeat_encode(2, 12, 129, (4 << 16) | (6 << 24), 4).pack(v))
    write_tlog(tmp_path / "off.tlog", recs)
    write_tlog(tmp_path / "echo.tlog", [r for r in recs if r[5] != 255 and r[7] != 84])
    helix_args = ["--duration", "8", "--ramp", "2"]
    for name, tolerance_s in (("off", 1e-9), ("echo", 0.021)):
        out = tmp_path / f"{name}.rrd"
        done = cli(capsys, "import", str(tmp_path / f"{name}.tlog"), "--out", str(out), "--json", *helix_args)
        assert done.returncode == 0 and json.loads(done.stdout)["helix"], done.stderr
        s = summarize(out)
        assert s["via"] == "offboard" and s["window_rule"] == "markers"
        assert abs(s["helix_window_s"][0] - t0_ms / 1e3) <= tolerance_s, (name, s["helix_window_s"])
        assert s["max_cross_track_m"] == pytest.approx(0.005, abs=2e-4)
    done = cli(capsys, "import", str(tmp_path / "off.tlog"), "--out", str(tmp_path / "other.rrd"), "--json",
               "--duration", "30")
    assert not json.loads(done.stdout)["helix"]  # another helix: not this flight's


def test_mode_names_by_autopilot():
    assert mode_name(12, 2, PX4_MISSION) == "AUTO.MISSION"
    assert mode_name(3, 2, 3) == "AUTO" and mode_name(3, 2, 5) == "LOITER" and mode_name(3, 13, 6) == "RTL"
    assert mode_name(3, 2, 999) == "custom 999"
    assert mode_name(0, 2, 7) == "custom 7"


def test_a_flight_without_a_helix_summarizes_what_it_was(tmp_path, capsys):
    """An ArduPilot copter circling 5 m, climbing to 10 m: the imported log has its positions, ArduPilot mode names,
    the unused kind named once; the summary gives duration, distance, max altitude and modes, no cross-track."""
    frames = flight_frames(200, autopilot=3, custom_mode=3)  # AUTO, then (PX4_LOITER's number) not a copter mode
    write_tlog(tmp_path / "ap.tlog", frames)
    done = cli(capsys, "import", str(tmp_path / "ap.tlog"), "--json")
    assert done.returncode == 0, done.stderr
    out = json.loads(done.stdout)
    rrd = tmp_path / "ap-imported.rrd"
    assert out["out"] == str(rrd) and not out["helix"] and out["sysid"] == 1 and out["autopilot"] == 3
    assert out["other_systems"] == {"255": 1} and out["unknown_kinds"] == {"GLOBAL_POSITION_INT": 200}
    log = read_log(rrd)
    assert log["times_s"].size == 200 and log["times_s"][0] == 1.0 and log["times_s"][-1] == pytest.approx(4.98)
    assert np.allclose(log["positions_ned_m"][0], [5.0, 0.0, 0.0])
    assert [m[1] for m in log["mode_changes"]] == ["AUTO", f"custom {PX4_LOITER}"]
    notes = [text for _, text, _ in log["texts"]["status/import"]]
    assert sum("GLOBAL_POSITION_INT" in t for t in notes) == 1
    assert [t for _, t, _ in log["texts"]["status/text"]] == ["takeoff"]
    s = summarize(rrd)
    assert s["helix"] is False and s["max_cross_track_m"] is None
    assert s["duration_s"] == pytest.approx(3.98) and s["max_altitude_m"] == pytest.approx(10.0)
    chord = 2 * 5.0 * math.sin(math.pi / 200)
    assert s["distance_m"] == pytest.approx(199 * math.hypot(chord, 10.0 / 199), rel=1e-5)
    assert s["modes"] == ["AUTO", f"custom {PX4_LOITER}"]
    text = cli(capsys, "summary", str(rrd))
    assert text.returncode == 0 and "no helix in this log: a flight of 4.0 s" in text.stdout
    assert "max altitude 10.0 m" in text.stdout and "cross-track" not in text.stdout


# ---------------------------------------------------------------------------------------------------------------
# end to end
# ---------------------------------------------------------------------------------------------------------------


#: MAVProxy's modules for the test (its default list runs ~20 idle tasks per received datagram, and a loaded machine
#: then drops the 10x telemetry, mission items included)
MAVPROXY_MODULES = "--default-modules=param,wp,mode"


def wait_for_item(tlog: Path, seq: int, timeout_s: float) -> bool:
    """True once the vehicle's MISSION_ITEM_INT seq is in the .tlog (MAVProxy writes its log behind), bounded."""
    import time

    deadline = time.monotonic() + timeout_s
    cls = tlog_scan.dialect().classes[73]
    while time.monotonic() < deadline:
        data = np.frombuffer(tlog.read_bytes(), np.uint8)
        records = tlog_scan.scan_records(data)
        idx = np.flatnonzero((records.msgid == 73) & (records.sysid == 1))
        if seq in tlog_scan.decode(data, records, idx, cls)["seq"]:
            return True
        time.sleep(0.2)
    return False


@pytest.mark.timeout(180)
def test_mavproxy_and_fly_tlogs_import_to_the_flights_own_summary(tmp_path):
    """A real vehicle at 10x with two GCS links: MAVProxy on one (--master, --logfile), `groundstation fly` flying the
    helix mission on the other; then MAVProxy downloads the mission (`wp list`, as a GCS does). Both .tlogs
    (MAVProxy's and fly's own) import to .rrd files whose summaries agree with fly's own .rrd within 1 mm of max
    cross-track, with the vehicle's positions and modes; pymavlink reads fly's .tlog to its last frame."""
    mavproxy_port, gcs_port = free_udp_port(), free_udp_port()
    mav_tlog = tmp_path / "mavproxy.tlog"
    helix_args = ["--duration", "15"]
    with VehicleProcess("--mavlink", f"udpout:127.0.0.1:{mavproxy_port}", "--mavlink", f"udpout:127.0.0.1:{gcs_port}",
                        "--speedup", "10", "--duration", "900"), \
            MavproxyProcess(mavproxy_port, tmp_path, f"--logfile={mav_tlog}", MAVPROXY_MODULES) as mp:
        # 20 waypoints: a short mission download for MAVProxy, which drops frames of the 10x telemetry when the
        # machine is loaded and re-requests items one by one
        done = run_cli("fly", "--connect", f"udpin:127.0.0.1:{gcs_port}", "--log-dir", str(tmp_path), "--json",
                       "--points", "20", *helix_args)
        assert done.returncode == 0, (done.stdout, done.stderr)
        mp.send("set wp_use_mission_int 1")
        mp.send("wp list")
        count = int(mp.expect(r"Requesting (\d+) waypoints", 30, "wp list").group(1))
        assert int(mp.expect(r"Saved (\d+) waypoints", 60, "the whole mission downloaded").group(1)) == count
        assert wait_for_item(mav_tlog, count - 1, 20.0), "MAVProxy's log never got the mission's last item"
    live = json.loads(done.stdout)
    own = summarize(live["log"])
    for name, tlog in (("mavproxy", mav_tlog), ("fly", Path(live["tlog"]))):
        out = tmp_path / f"{name}.rrd"
        imp = run_cli("import", str(tlog), "--out", str(out), "--json", *helix_args)
        assert imp.returncode == 0 and "Traceback" not in imp.stderr, imp.stderr
        assert json.loads(imp.stdout)["helix"] is True
        s = summarize(out)
        assert s["helix"] and s["via"] == "mission" and s["controller"] == "pd"
        assert abs(s["max_cross_track_m"] - own["max_cross_track_m"]) <= 1e-3, (name, s, own)
        assert abs(s["duration_s"] - own["duration_s"]) <= 0.1
        log = read_log(out)
        assert log["times_s"].size > 500 and "AUTO.MISSION" in [m for _, m, _ in log["mode_changes"]]
    from pymavlink import mavutil  # fly's own tlog, read to its last frame by pymavlink

    records = tlog_scan.scan_records(Path(live["tlog"]).read_bytes())
    conn = mavutil.mavlink_connection(live["tlog"], dialect="ardupilotmega")
    read = 0
    while (m := conn.recv_match()) is not None:
        read += m.get_type() != "BAD_DATA"
    conn.close()
    assert records.damage is None and read == len(records)
