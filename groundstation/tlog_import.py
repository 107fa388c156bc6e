"""`groundstation import`: a telemetry log (.tlog) of any MAVLink vehicle into the ground station's Rerun layout.

The records are walked and CRC-checked by groundstation.tlog_scan (compiled; it stops at the first damaged record
and this module warns with its byte offset), the frames of one vehicle (`sysid`, default: the system of the first
vehicle HEARTBEAT, not a GCS) are grouped by message id, the kinds the layout uses are decoded with numpy and sent as
columns (`send_columns`) to a FlightRecorder's recording, so the static layout, blueprint and colours are the live
recorder's (groundstation.recorder; entity paths in groundstation.summary).

The track is LOCAL_POSITION_NED; in a log without it, GLOBAL_POSITION_INT projected around the vehicle's
GPS_GLOBAL_ORIGIN (else HOME_POSITION, else its first fix), with GLOBAL_POSITION_INT then setting the clock.

Time: `sim_time` follows the live recorder's rule: LOCAL_POSITION_NED, ATTITUDE, ATTITUDE_QUATERNION,
POSITION_TARGET_LOCAL_NED (time_boot_ms) and ACTUATOR_CONTROL_TARGET (time_usec since boot) set the clock; a message
without a boot time takes the latest one seen; before the first boot time (or in a log with none), the log's
receive time since its first record. `wall_time` is each record's receive time.

Modes by HEARTBEAT.autopilot: PX4 (12) by its custom_mode (recorder.px4_mode_name), ArduPilot (3) by pymavlink's
mode table of the vehicle type, any other autopilot "custom N". Kinds the layout does not use, and frames of other
systems, are named once each on `status/import`.

The helix: a log whose mission (MISSION_ITEM_INT, read back from the vehicle or sent to it) is
groundstation.mission.helix_mission(helix, home, n) of the helix given (the flight's options, as to `fly`) is a
helix flight (via "mission", the helix waypoints as helix_items); so is one whose OFFBOARD setpoints lie on that
helix (via "offboard", the window as fly marks it, see _helix_offboard); any other log has no helix, and
groundstation.summary describes the flight instead.
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import rerun as rr

from flightstack import frames as fr
from flightstack.frames import LocalProjection
from flightstack.reference.helix import Helix
from groundstation import summary
from groundstation.recorder import _LEVELS, FlightRecorder, px4_mode_name  # _LEVELS: its one severity table
from groundstation.summary import (
    E_ATTITUDE,
    E_BATTERY_REMAINING,
    E_BATTERY_VOLTAGE,
    E_HELIX,
    E_IMPORT,
    E_MISSION,
    E_MODE,
    E_PATH,
    E_POSITION,
    E_RATES,
    E_SETPOINT,
    E_SETPOINT_SERIES,
    E_TEXT,
    E_THRUST,
    E_TORQUE,
    E_TRUTH,
    E_TRUTH_PATH,
    E_TRUTH_SERIES,
    E_VEHICLE,
    HELIX_END_TEXT,
    HELIX_START_TEXT,
    MODE_TEXT,
    REACHED_TEXT,
)
from groundstation.tlog_scan import Records, decode, dialect, scan_records

__all__ = ["ImportResult", "import_tlog", "mode_name", "default_out_path"]

# message ids (common.xml)
HEARTBEAT, SYS_STATUS, PARAM_VALUE, ATTITUDE, ATTITUDE_QUATERNION, LOCAL_POSITION_NED = 0, 1, 22, 30, 31, 32
MISSION_ITEM_REACHED, GPS_GLOBAL_ORIGIN, MISSION_ITEM_INT, POSITION_TARGET_LOCAL_NED = 46, 49, 73, 85
GLOBAL_POSITION_INT = 33
HIL_STATE_QUATERNION, ACTUATOR_CONTROL_TARGET, BATTERY_STATUS, HOME_POSITION, STATUSTEXT = 115, 140, 147, 242, 253
#: The kinds the layout logs (the others are named on status/import).
LAYOUT_KINDS = frozenset({HEARTBEAT, SYS_STATUS, ATTITUDE, ATTITUDE_QUATERNION, LOCAL_POSITION_NED,
                          MISSION_ITEM_REACHED, GPS_GLOBAL_ORIGIN, POSITION_TARGET_LOCAL_NED, HIL_STATE_QUATERNION,
                          ACTUATOR_CONTROL_TARGET, BATTERY_STATUS, STATUSTEXT})
MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_AUTOPILOT_INVALID = 8
MAV_AUTOPILOT_PX4 = 12
MAV_TYPE_GCS = 6
GCS_SYSID = 255
MAV_PARAM_TYPE_INT32 = 6
ARMED_FLAG = 128  # MAV_MODE_FLAG_SAFETY_ARMED
MISSION_TYPE_MISSION = 0
#: time_usec values above this (us) are Unix time, not time since boot (as the recorder).
UNIX_US = 10**15
NS_PER_US, NS_PER_MS, US_PER_S = 1000, 1_000_000, 1e6
#: MAVLink integer scales: degrees * 1e7, millimetres, millivolts, battery percent.
DEG_E7, MM_PER_M, MV_PER_V, PERCENT = 1e7, 1000.0, 1000.0, 100.0
UINT16_INVALID = 65535
#: A mission item matches the helix mission when its lat / lon are within this many 1e-7 degrees and z within Z_TOL_M.
LATLON_TOL_E7 = 1
Z_TOL_M = 1e-3
CONTROLLERS = ("pd", "smc", "bsc")  # CTRL_TYPE values of flightstack (groundstation.fly)
#: An offboard helix: at least this many setpoints in the OFFBOARD stretch, this quantile of them within ON_CURVE_M of
#: the helix, the last within OFFBOARD_END_S of its end; helix times looked up on a grid of OFFBOARD_GRID_S.
MIN_OFFBOARD_SETPOINTS = 10
ON_CURVE_QUANTILE = 0.9
ON_CURVE_M = 1e-3
OFFBOARD_END_S = 1.0
OFFBOARD_GRID_S = 1e-4
START_QUANTILE = 0.95
MS_S = 1e-3
SET_POSITION_TARGET_LOCAL_NED = 84
MAV_FRAME_LOCAL_NED = 1
POSITION_IGNORED = 0b111  # type_mask bits 0-2: x, y, z ignored


@dataclass
class ImportResult:
    """What an import converted: frames (vehicle frames converted), records (intact records read), damage (the
    warning, None for a whole file), the vehicle's sysid / autopilot, helix (True for a helix flight) and the kinds not
    in the layout {name: frames}."""

    out: Path
    frames: int
    records: int
    damage: str | None
    sysid: int
    autopilot: int
    helix: bool
    positions: int
    unknown_kinds: dict = field(default_factory=dict)
    other_systems: dict = field(default_factory=dict)
    seconds: float = 0.0


def default_out_path(tlog: str | Path) -> Path:
    """FILE-imported.rrd beside FILE.tlog (never fly's own FILE.rrd)."""
    p = Path(tlog)
    return p.with_name(p.stem + "-imported.rrd")


def mode_name(autopilot: int, mav_type: int, custom_mode: int) -> str:
    """The flight mode of a HEARTBEAT: PX4 by custom_mode, ArduPilot by pymavlink's table for the vehicle type,
    otherwise 'custom N'."""
    if autopilot == MAV_AUTOPILOT_PX4:
        return px4_mode_name(int(custom_mode))
    if autopilot == MAV_AUTOPILOT_ARDUPILOTMEGA:
        from pymavlink import mavutil

        table = mavutil.mode_mapping_bynumber(int(mav_type)) or {}
        name = table.get(int(custom_mode))
        if name:
            return name
    return f"custom {int(custom_mode)}"


class _ImportRecorder(FlightRecorder):
    """The live recorder's layout for an imported log: its metadata says where the data came from; helix None = a
    flight that flew none (no reference drawn)."""

    def __init__(self, path: Path, helix: Helix | None, controller: str, via: str, helix_items, source: dict) -> None:
        self._source = source
        super().__init__(path, helix, controller=controller, via=via, helix_items=helix_items)

    @property
    def meta(self) -> dict:
        if self.helix is not None:
            out = super().meta
        else:
            out = {"format": summary.LOG_FORMAT, "controller": self.controller, "via": self.via, "helix": {},
                   "helix_items": None, "frame": "local NED m (world ViewCoordinates FRD)",
                   "recording_id": self.rec.get_recording_id(), "rerun_sdk": rr.__version__}
        out["source"] = dict(self._source)
        return out


def _check_paths(tlog: Path, out: Path) -> bytes:
    """The tlog's bytes; ValueError (one line) for a missing / unreadable / empty input or an unwritable output."""
    if not tlog.exists():
        raise ValueError(f"{tlog}: no such file")
    if not tlog.is_file():
        raise ValueError(f"{tlog} is not a file")
    try:
        data = tlog.read_bytes()
    except OSError as exc:
        raise ValueError(f"cannot read {tlog}: {exc.strerror}") from None
    if not data:
        raise ValueError(f"{tlog} is empty: no MAVLink frames to import")
    if out.exists() and not out.is_file():
        raise ValueError(f"--out {out} is not a file")
    parent = out.parent if str(out.parent) else Path(".")
    if not parent.is_dir():
        raise ValueError(f"--out {out}: no such directory {parent}")
    if not os.access(parent, os.W_OK) or (out.exists() and not os.access(out, os.W_OK)):
        raise ValueError(f"--out {out}: not writable")
    if out.resolve() == tlog.resolve():
        raise ValueError("--out must not be the .tlog itself")
    return data


def _vehicle(buf, records: Records, sysid: int | None) -> tuple[int, int, int]:
    """(sysid, autopilot, mav_type) of the vehicle to convert; ValueError when there is none."""
    table = dialect()
    idx = np.flatnonzero(records.msgid == HEARTBEAT)
    hb = decode(buf, records, idx, table.classes[HEARTBEAT])
    sys_of = records.sysid[idx]
    vehicle = (sys_of != GCS_SYSID) & (hb["type"] != MAV_TYPE_GCS) & (hb["autopilot"] != MAV_AUTOPILOT_INVALID)
    systems = sorted(set(records.sysid.tolist()))
    if sysid is None:
        first = np.flatnonzero(vehicle)
        if not first.size:
            raise ValueError(f"no vehicle HEARTBEAT in the log (systems seen: {', '.join(map(str, systems))}); "
                             "give --sysid")
        k = int(first[0])
        return int(sys_of[k]), int(hb["autopilot"][k]), int(hb["type"][k])
    if sysid not in systems:
        raise ValueError(f"no frames from system {sysid} in the log (systems seen: {', '.join(map(str, systems))})")
    mine = np.flatnonzero(vehicle & (sys_of == sysid))
    if mine.size:
        return sysid, int(hb["autopilot"][mine[0]]), int(hb["type"][mine[0]])
    return sysid, MAV_AUTOPILOT_INVALID, 0


class _Frames:
    """The vehicle's records grouped by message id, decoded on demand, with the sim-time clock of each record."""

    def __init__(self, buf: np.ndarray, records: Records, sysid: int) -> None:
        self.buf = buf
        self.records = records
        self.table = dialect()
        self.rows = np.flatnonzero(records.sysid == sysid)  # record indices of the vehicle, file order
        ids = records.msgid[self.rows]
        order = np.argsort(ids, kind="stable")
        sorted_ids = ids[order]
        kinds, starts = np.unique(sorted_ids, return_index=True)
        bounds = np.append(starts, sorted_ids.size)
        #: msgid -> positions (into self.rows) of its records, in file order
        self.by_kind = {int(k): order[bounds[i]:bounds[i + 1]] for i, k in enumerate(kinds)}
        self._decoded: dict[int, np.ndarray] = {}
        self.wall_s = records.time_us[self.rows].astype(np.float64) / US_PER_S
        #: the kind the track comes from: LOCAL_POSITION_NED, or GLOBAL_POSITION_INT in a log without it
        self.position_kind = LOCAL_POSITION_NED if LOCAL_POSITION_NED in self.by_kind or \
            GLOBAL_POSITION_INT not in self.by_kind else GLOBAL_POSITION_INT
        self.clock_ns = self._clock()

    def positions(self, msgid: int) -> np.ndarray:
        """Positions (into rows) of the records of msgid, in file order."""
        return self.by_kind.get(msgid, np.zeros(0, dtype=np.int64))

    def get(self, msgid: int) -> np.ndarray:
        """The decoded payloads of msgid, file order."""
        if msgid not in self._decoded:
            self._decoded[msgid] = decode(self.buf, self.records, self.rows[self.positions(msgid)],
                                          self.table.classes[msgid])
        return self._decoded[msgid]

    def _clock(self) -> np.ndarray:
        """sim ns of every vehicle record: its own boot time for the clock kinds, else the latest one before it."""
        n = self.rows.size
        stamp = np.full(n, -1, dtype=np.int64)
        for msgid in (self.position_kind, ATTITUDE, ATTITUDE_QUATERNION, POSITION_TARGET_LOCAL_NED):
            pos = self.positions(msgid)
            if pos.size:
                stamp[pos] = self.get(msgid)["time_boot_ms"].astype(np.int64) * NS_PER_MS
        pos = self.positions(ACTUATOR_CONTROL_TARGET)
        if pos.size:
            us = self.get(ACTUATOR_CONTROL_TARGET)["time_usec"].astype(np.int64)
            ok = (us > 0) & (us < UNIX_US)
            stamp[pos[ok]] = us[ok] * NS_PER_US
        have = stamp >= 0
        last = np.maximum.accumulate(np.where(have, np.arange(n), -1)) if n else np.zeros(0, dtype=np.int64)
        t0 = self.records.time_us[0] if len(self.records) else 0
        fallback = (self.records.time_us[self.rows].astype(np.int64) - np.int64(t0)) * NS_PER_US
        return np.where(last >= 0, stamp[np.maximum(last, 0)], fallback)

    def latest_before(self, msgid: int, at: np.ndarray) -> np.ndarray:
        """Index (into get(msgid)) of the latest msgid record at or before each position `at`, -1 if none."""
        pos = self.positions(msgid)
        if not pos.size:
            return np.full(at.shape, -1, dtype=np.int64)
        return np.searchsorted(pos, at, side="right") - 1


def _helix_match(frames: _Frames, sysid: int, helix: Helix) -> tuple[int, int] | None:
    """(first, last) mission seq of the helix waypoints when the log's mission is helix_mission(helix, home, n)."""
    from groundstation.mission import DO_CHANGE_SPEED, helix_mission

    records, buf, table = frames.records, frames.buf, frames.table
    idx = np.flatnonzero(records.msgid == MISSION_ITEM_INT)
    home_pos = frames.positions(HOME_POSITION)
    if not idx.size or not home_pos.size:
        return None
    items = decode(buf, records, idx, table.classes[MISSION_ITEM_INT])
    from_vehicle = records.sysid[idx] == sysid
    to_vehicle = items["target_system"] == sysid
    use = from_vehicle if from_vehicle.any() else to_vehicle
    use &= items["mission_type"] == MISSION_TYPE_MISSION
    by_seq = {int(it["seq"]): it for it in items[use]}  # the last of each seq
    if not by_seq or sorted(by_seq) != list(range(len(by_seq))):
        return None
    mission = [by_seq[s] for s in range(len(by_seq))]
    speed = next((k for k, it in enumerate(mission) if int(it["command"]) == DO_CHANGE_SPEED), None)
    if speed is None or speed < 1:
        return None
    home = frames.get(HOME_POSITION)[-1]
    points = len(mission) - speed - 2
    if points < 2:
        return None
    expected = helix_mission(helix, (home["latitude"] / DEG_E7, home["longitude"] / DEG_E7,
                                     home["altitude"] / MM_PER_M), points)
    for it, want in zip(mission[speed - 1:], expected, strict=True):
        if (int(it["command"]) != want.command or abs(int(it["x"]) - want.x) > LATLON_TOL_E7
                or abs(int(it["y"]) - want.y) > LATLON_TOL_E7 or abs(float(it["z"]) - want.z) > Z_TOL_M):
            return None
    return speed + 1, speed + points


def _helix_offboard(frames: _Frames, helix: Helix, modes: list[tuple[int, str, bool]]) -> tuple[float, float] | None:
    """(t_start_s, t_end_s) sim s of the helix flown in the first armed OFFBOARD stretch, when the vehicle's
    setpoints (POSITION_TARGET_LOCAL_NED) there lie on the helix and reach its end; None otherwise.

    Each setpoint's helix time tau is that of the nearest point of the reference sampled every OFFBOARD_GRID_S, and
    the start follows from (stamp - tau) over the setpoints past the ramp: with the ground station's own
    SET_POSITION_TARGET_LOCAL_NED in the log (fly's .tlog), their largest value (1 ms more when all are alike: their
    stamps are helix times truncated to ms); from the vehicle's echo alone (another GCS's log), its START_QUANTILE
    (an echo shows the setpoint the ground station sent up to one period ahead, so the values spread below the
    start; within one period). Rounded to the vehicle's ms clock."""
    stretch = next(((k, p) for k, (p, mode, armed) in enumerate(modes) if armed and mode == "OFFBOARD"), None)
    pos = frames.positions(POSITION_TARGET_LOCAL_NED)
    if stretch is None or not pos.size:
        return None
    k, begin = stretch
    end = modes[k + 1][0] if k + 1 < len(modes) else frames.rows.size
    inside = (pos >= begin) & (pos < end)
    if inside.sum() < MIN_OFFBOARD_SETPOINTS:
        return None
    sp = frames.get(POSITION_TARGET_LOCAL_NED)[inside]
    p = np.column_stack([sp["x"], sp["y"], sp["z"]]).astype(np.float64)
    if np.quantile(summary.cross_track_m(p, helix), ON_CURVE_QUANTILE) > ON_CURVE_M:
        return None
    tau = _helix_times(helix, p)
    if tau.max() < helix.duration_s - OFFBOARD_END_S:
        return None
    t = sp["time_boot_ms"].astype(np.float64) / 1e3
    past_ramp = (tau > helix.ramp_s) & (tau < helix.duration_s - OFFBOARD_END_S)
    if not past_ramp.any():
        return None
    t0 = float(np.quantile(t[past_ramp] - tau[past_ramp], START_QUANTILE))
    sent = _sent_setpoints(frames)
    if sent is not None:
        t_sent, p_sent = sent
        tau_sent = _helix_times(helix, p_sent)
        ok = (tau_sent > helix.ramp_s) & (tau_sent < helix.duration_s - OFFBOARD_END_S)
        ok &= (t_sent > t0 - OFFBOARD_END_S) & (t_sent < t0 + helix.duration_s)
        if ok.any():
            # fly stamps each setpoint with int(helix time in ms) of a start on the vehicle's ms clock give or take a
            # float's rounding: stamp - tau is the start when a stamp came out exact, 1 ms less when truncated; all
            # alike is taken as all truncated
            starts = t_sent[ok] - tau_sent[ok]
            alike = float(starts.max() - starts.min()) < MS_S / 2
            return _on_ms(float(starts.max()) + (MS_S if alike else 0.0), helix)
    return _on_ms(t0, helix)


def _on_ms(t0_s: float, helix: Helix) -> tuple[float, float]:
    """The helix window from a start rounded to the vehicle's ms clock."""
    t0 = round(t0_s / MS_S) * MS_S
    return t0, t0 + helix.duration_s


def _helix_times(helix: Helix, positions_ned_m: np.ndarray) -> np.ndarray:
    """Helix time (s) of the reference point nearest each NED position, on a grid of OFFBOARD_GRID_S."""
    from scipy.spatial import cKDTree

    from flightstack import frames as fr
    from flightstack.reference.layout import R_POS

    grid = np.arange(0.0, helix.duration_s + OFFBOARD_GRID_S / 2, OFFBOARD_GRID_S)
    ref = fr.enu_to_ned(helix.sample(grid)[:, R_POS:R_POS + 3])
    _, nearest = cKDTree(ref).query(positions_ned_m)
    return grid[nearest]


def _sent_setpoints(frames: _Frames) -> tuple[np.ndarray, np.ndarray] | None:
    """(stamps s, NED positions m) of the SET_POSITION_TARGET_LOCAL_NED sent to the vehicle in LOCAL_NED (full
    position setpoints), None if the log has none."""
    records = frames.records
    idx = np.flatnonzero(records.msgid == SET_POSITION_TARGET_LOCAL_NED)
    if not idx.size:
        return None
    msg = decode(frames.buf, records, idx, frames.table.classes[SET_POSITION_TARGET_LOCAL_NED])
    vehicle = int(records.sysid[frames.rows[0]]) if frames.rows.size else -1
    keep = (msg["target_system"] == vehicle) & (msg["coordinate_frame"] == MAV_FRAME_LOCAL_NED)
    keep &= (msg["type_mask"] & POSITION_IGNORED) == 0
    if not keep.any():
        return None
    m = msg[keep]
    return m["time_boot_ms"].astype(np.float64) / 1e3, np.column_stack([m["x"], m["y"], m["z"]]).astype(np.float64)


def _controller(frames: _Frames, autopilot: int) -> str:
    """flightstack's inner loop from a PARAM_VALUE CTRL_TYPE in the log ('' if none)."""
    if autopilot != MAV_AUTOPILOT_PX4 or not frames.positions(PARAM_VALUE).size:
        return ""
    pv = frames.get(PARAM_VALUE)
    hit = np.flatnonzero(pv["param_id"] == b"CTRL_TYPE")
    if not hit.size:
        return ""
    row = pv[hit[-1]]
    value = int(np.float32(row["param_value"]).view(np.int32)) if row["param_type"] == MAV_PARAM_TYPE_INT32 else \
        int(row["param_value"])
    return CONTROLLERS[value] if 0 <= value < len(CONTROLLERS) else f"ctrl{value}"


class _Writer:
    """Columns into the recorder's RecordingStream on both timelines."""

    def __init__(self, rec: rr.RecordingStream, frames: _Frames) -> None:
        self.rec = rec
        self.frames = frames

    def columns(self, path: str, pos: np.ndarray, columns, t_ns: np.ndarray | None = None) -> None:
        if not pos.size:
            return
        t = self.frames.clock_ns[pos] if t_ns is None else t_ns
        self.rec.send_columns(path, [rr.TimeColumn("sim_time", duration=t.astype("timedelta64[ns]")),
                                     rr.TimeColumn("wall_time", timestamp=self.frames.wall_s[pos])], columns)

    def texts(self, path: str, rows: list[tuple[int, str, object]]) -> None:
        """rows (position into frames.rows, text, level) as TextLog on path."""
        if not rows:
            return
        pos = np.array([r[0] for r in rows], dtype=np.int64)
        self.columns(path, pos, rr.TextLog.columns(text=[r[1] for r in rows], level=[str(r[2]) for r in rows]))

    def markers(self, rows: list[tuple[float, str]]) -> None:
        """(sim s, text) rows on the helix marker entity, each with the receive time of the record nearest in sim
        time."""
        t_ns = np.array([round(r[0] * 1e9) for r in rows], dtype=np.int64)
        pos = np.clip(np.searchsorted(self.frames.clock_ns, t_ns), 0, max(0, self.frames.rows.size - 1))
        self.columns(E_HELIX, pos, rr.TextLog.columns(text=[r[1] for r in rows],
                                                      level=[str(rr.TextLogLevel.INFO)] * len(rows)), t_ns=t_ns)


def _log_telemetry(w: _Writer, frames: _Frames) -> int:
    """The pose, trail and series kinds as columns; the number of positions logged."""
    f = frames
    scalars = rr.Scalars.columns
    pos = f.positions(f.position_kind)
    if pos.size:
        xyz = _track_ned(f)
        quat = np.tile([0.0, 0.0, 0.0, 1.0], (pos.size, 1))
        k = f.latest_before(ATTITUDE_QUATERNION, pos)
        if (k >= 0).any():
            aq = f.get(ATTITUDE_QUATERNION)[k[k >= 0]]
            quat[k >= 0] = np.column_stack([aq["q2"], aq["q3"], aq["q4"], aq["q1"]])  # w,x,y,z -> x,y,z,w
        else:  # no quaternion (ArduPilot sends ATTITUDE): the same attitude from its angles
            k = f.latest_before(ATTITUDE, pos)
            if (k >= 0).any():
                att = f.get(ATTITUDE)[k[k >= 0]]
                wxyz = fr.quat_from_euler_ned(att["roll"], att["pitch"], att["yaw"]).reshape(-1, 4)
                quat[k >= 0] = wxyz[:, [1, 2, 3, 0]]
        w.columns(E_VEHICLE, pos, rr.Transform3D.columns(translation=xyz, quaternion=quat))
        w.columns(E_PATH, pos, rr.Points3D.columns(positions=xyz))
        w.columns(E_POSITION, pos, scalars(scalars=xyz))
    pos = f.positions(ATTITUDE)
    if pos.size:
        att = f.get(ATTITUDE)
        for name, path in (("roll", E_ATTITUDE + "/roll"), ("pitch", E_ATTITUDE + "/pitch"),
                           ("yaw", E_ATTITUDE + "/yaw"), ("rollspeed", E_RATES + "/p"),
                           ("pitchspeed", E_RATES + "/q"), ("yawspeed", E_RATES + "/r")):
            w.columns(path, pos, scalars(scalars=att[name].astype(np.float64)))
    pos = f.positions(POSITION_TARGET_LOCAL_NED)
    if pos.size:
        sp = f.get(POSITION_TARGET_LOCAL_NED)
        xyz = np.column_stack([sp["x"], sp["y"], sp["z"]]).astype(np.float64)
        w.columns(E_SETPOINT, pos, rr.Points3D.columns(positions=xyz))
        w.columns(E_SETPOINT_SERIES, pos, scalars(scalars=xyz))
    pos = f.positions(ACTUATOR_CONTROL_TARGET)
    if pos.size:
        act = f.get(ACTUATOR_CONTROL_TARGET)
        keep = act["group_mlx"] == 0
        c = act["controls"][keep].astype(np.float64)
        w.columns(E_THRUST, pos[keep], scalars(scalars=c[:, 3]))
        w.columns(E_TORQUE, pos[keep], scalars(scalars=c[:, 0:3]))
    _log_battery(w, f)
    _log_truth(w, f)
    return int(f.positions(f.position_kind).size)


def _track_ned(f: _Frames) -> np.ndarray:
    """The track (N x 3, local NED m): LOCAL_POSITION_NED, or GLOBAL_POSITION_INT projected around the vehicle's
    GPS_GLOBAL_ORIGIN (else its first HOME_POSITION, else its first fix) as PX4 projects its local frame."""
    if f.position_kind == LOCAL_POSITION_NED:
        lp = f.get(LOCAL_POSITION_NED)
        return np.column_stack([lp["x"], lp["y"], lp["z"]]).astype(np.float64)
    gp = f.get(GLOBAL_POSITION_INT)
    origin = None
    for kind, lat, lon, alt in ((GPS_GLOBAL_ORIGIN, "latitude", "longitude", "altitude"),
                                (HOME_POSITION, "latitude", "longitude", "altitude")):
        if f.positions(kind).size:
            row = f.get(kind)[0]
            origin = (int(row[lat]), int(row[lon]), int(row[alt]))
            break
    if origin is None:
        origin = (int(gp["lat"][0]), int(gp["lon"][0]), int(gp["alt"][0]))
    proj = LocalProjection(origin[0] / DEG_E7, origin[1] / DEG_E7, origin[2] / MM_PER_M)
    n, e, d = proj.to_local(gp["lat"] / DEG_E7, gp["lon"] / DEG_E7, gp["alt"] / MM_PER_M)
    return np.column_stack([np.atleast_1d(n), np.atleast_1d(e), np.atleast_1d(d)]).astype(np.float32).astype(
        np.float64)


def _log_battery(w: _Writer, f: _Frames) -> None:
    parts = []
    pos = f.positions(BATTERY_STATUS)
    if pos.size:
        bs = f.get(BATTERY_STATUS)
        cells = bs["voltages"].astype(np.float64)
        valid = cells != UINT16_INVALID
        volts = np.where(valid.any(axis=1), np.where(valid, cells, 0.0).sum(axis=1) / MV_PER_V, math.nan)
        rem = bs["battery_remaining"].astype(np.float64)
        parts.append((pos, volts, np.where(rem >= 0, rem / PERCENT, math.nan)))
    pos = f.positions(SYS_STATUS)
    if pos.size:
        ss = f.get(SYS_STATUS)
        mv = ss["voltage_battery"].astype(np.float64)
        rem = ss["battery_remaining"].astype(np.float64)
        parts.append((pos, np.where(mv != UINT16_INVALID, mv / MV_PER_V, math.nan),
                      np.where(rem >= 0, rem / PERCENT, math.nan)))
    if not parts:
        return
    pos = np.concatenate([p[0] for p in parts])
    order = np.argsort(pos, kind="stable")
    volts = np.concatenate([p[1] for p in parts])[order]
    rem = np.concatenate([p[2] for p in parts])[order]
    w.columns(E_BATTERY_VOLTAGE, pos[order], rr.Scalars.columns(scalars=volts))
    w.columns(E_BATTERY_REMAINING, pos[order], rr.Scalars.columns(scalars=rem))


def _log_truth(w: _Writer, f: _Frames) -> None:
    """HIL_STATE_QUATERNION in the local NED frame of the latest GPS_GLOBAL_ORIGIN before it (none before one)."""
    pos = f.positions(HIL_STATE_QUATERNION)
    if not pos.size:
        return
    hil = f.get(HIL_STATE_QUATERNION)
    k = f.latest_before(GPS_GLOBAL_ORIGIN, pos)
    if not (k >= 0).any():
        return
    origins = f.get(GPS_GLOBAL_ORIGIN)
    us = hil["time_usec"].astype(np.int64)
    t = np.where((us > 0) & (us < UNIX_US), us * NS_PER_US, f.clock_ns[pos])
    ned = np.full((pos.size, 3), np.nan)
    keys = np.column_stack([origins["latitude"], origins["longitude"], origins["altitude"]]).astype(np.int64)
    placed = k >= 0
    for key in np.unique(keys[k[placed]], axis=0):
        same = placed & np.all(keys[np.maximum(k, 0)] == key, axis=1)
        proj = LocalProjection(key[0] / DEG_E7, key[1] / DEG_E7, key[2] / MM_PER_M)
        n, e, d = proj.to_local(hil["lat"][same] / DEG_E7, hil["lon"][same] / DEG_E7, hil["alt"][same] / MM_PER_M)
        ned[same] = np.column_stack([n, e, d])
    q = hil["attitude_quaternion"][placed].astype(np.float64)
    xyzw = np.column_stack([q[:, 1], q[:, 2], q[:, 3], q[:, 0]])
    xyz = ned[placed]
    w.columns(E_TRUTH, pos[placed], rr.Transform3D.columns(translation=xyz, quaternion=xyzw), t_ns=t[placed])
    w.columns(E_TRUTH_PATH, pos[placed], rr.Points3D.columns(positions=xyz), t_ns=t[placed])
    w.columns(E_TRUTH_SERIES, pos[placed], rr.Scalars.columns(scalars=xyz), t_ns=t[placed])


def _mode_changes(f: _Frames) -> list[tuple[int, str, bool]]:
    """(position into rows, mode, armed) of each change in the autopilot's HEARTBEAT (as the live recorder)."""
    pos = f.positions(HEARTBEAT)
    modes, state = [], None
    if pos.size:
        hb = f.get(HEARTBEAT)
        for p, row in zip(pos.tolist(), hb, strict=True):
            if row["autopilot"] == MAV_AUTOPILOT_INVALID:
                continue
            now = (mode_name(int(row["autopilot"]), int(row["type"]), int(row["custom_mode"])),
                   bool(row["base_mode"] & ARMED_FLAG))
            if now != state:
                state = now
                modes.append((p, *now))
    return modes


def _log_events(w: _Writer, f: _Frames, records: Records, sysid: int,
                modes: list[tuple[int, str, bool]]) -> tuple[dict, dict]:
    """Mode changes, STATUSTEXT, MISSION_ITEM_REACHED, and the kinds not converted; ({kind: n}, {sysid: n})."""
    info = rr.TextLogLevel.INFO
    w.texts(E_MODE, [(p, MODE_TEXT.format(mode=mode, state="armed" if armed else "disarmed"), info)
                     for p, mode, armed in modes])
    pos = f.positions(STATUSTEXT)
    if pos.size:
        st = f.get(STATUSTEXT)
        w.texts(E_TEXT, [(p, bytes(row["text"]).split(b"\x00", 1)[0].decode("utf-8", errors="replace"),
                          _LEVELS.get(int(row["severity"]), info)) for p, row in zip(pos.tolist(), st, strict=True)])
    pos = f.positions(MISSION_ITEM_REACHED)
    if pos.size:
        w.texts(E_MISSION, [(p, REACHED_TEXT.format(seq=int(s)), info)
                            for p, s in zip(pos.tolist(), f.get(MISSION_ITEM_REACHED)["seq"], strict=True)])
    unknown, notes = {}, []
    for msgid, p in sorted(f.by_kind.items(), key=lambda kv: int(kv[1][0])):
        if msgid in LAYOUT_KINDS or msgid == f.position_kind:
            continue
        cls = f.table.classes.get(msgid)
        name = cls.msgname if cls is not None else f"UNKNOWN_{msgid}"
        unknown[name] = int(p.size)
        notes.append((int(p[0]), f"{name} (id {msgid}): {p.size} frames, not in the layout (not converted)",
                      rr.TextLogLevel.DEBUG))
    others = {}
    other_sys = records.sysid != sysid
    if other_sys.any():
        ids, counts = np.unique(records.sysid[other_sys], return_counts=True)
        others = {int(s): int(c) for s, c in zip(ids, counts, strict=True)}
        for s, c in others.items():
            notes.append((0, f"system {s}: {c} frames of another system (not converted)", rr.TextLogLevel.DEBUG))
    w.texts(E_IMPORT, sorted(notes, key=lambda r: r[0]))
    return unknown, others


def import_tlog(tlog: str | Path, out: str | Path | None = None, sysid: int | None = None,
                helix: Helix | None = None) -> ImportResult:
    """Convert tlog into a ground-station .rrd at out (default default_out_path); ValueError (one line, nothing
    written) for bad input; a damaged tail is converted up to the damage and named in ImportResult.damage.

    sysid: the vehicle (default: the first vehicle HEARTBEAT's); helix: the helix the flight may have flown (default
    Helix(), as `fly`)."""
    started = time.perf_counter()
    tlog = Path(tlog)
    out = default_out_path(tlog) if out is None else Path(out)
    data = _check_paths(tlog, out)
    buf = np.frombuffer(data, dtype=np.uint8)
    records = scan_records(buf)
    if not len(records):
        raise ValueError(f"{tlog} is not a telemetry log: no intact MAVLink record at its start ({records.damage})")
    vehicle, autopilot, mav_type = _vehicle(buf, records, sysid)
    frames = _Frames(buf, records, vehicle)
    helix = Helix() if helix is None else helix
    items = _helix_match(frames, vehicle, helix)
    modes = _mode_changes(frames)
    window = None if items else _helix_offboard(frames, helix, modes)
    via = "mission" if items else "offboard" if window else "import"
    source = {"tlog": str(tlog), "sysid": vehicle, "autopilot": autopilot, "mav_type": mav_type,
              "records": len(records), "damage": records.damage}
    recorder = _ImportRecorder(out, helix if (items or window) else None, _controller(frames, autopilot), via, items,
                               source)
    try:
        recorder.rec.send_recording_name(f"imported {tlog.name}")
        w = _Writer(recorder.rec, frames)
        positions = _log_telemetry(w, frames)
        if frames.position_kind == GLOBAL_POSITION_INT:
            w.texts(E_IMPORT, [(int(frames.positions(GLOBAL_POSITION_INT)[0]), "the track is GLOBAL_POSITION_INT in "
                                "local NED (the log has no LOCAL_POSITION_NED)", rr.TextLogLevel.INFO)])
        unknown, others = _log_events(w, frames, records, vehicle, modes)
        if window is not None:  # the helix window as fly marks it
            w.markers([(window[0], HELIX_START_TEXT), (window[1], HELIX_END_TEXT)])
        if records.damage:
            last = frames.rows.size - 1
            if last >= 0:
                w.texts(E_IMPORT, [(last, f"the log is damaged at {records.damage}; converted up to there",
                                    rr.TextLogLevel.WARN)])
    finally:
        recorder.close()
    return ImportResult(out, int(frames.rows.size), len(records), records.damage, vehicle, autopilot,
                        items is not None or window is not None, positions, unknown, others,
                        time.perf_counter() - started)
