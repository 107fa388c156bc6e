"""The ground station's Rerun log: vehicle telemetry (pymavlink messages) into a .rrd file, optionally teed live.

`FlightRecorder` owns one `rr.RecordingStream` (no global Rerun state). Telemetry is buffered per entity in
Python lists and sent in batches with `send_columns` (every FLUSH_ROWS rows, every FLUSH_WALL_S of wall time,
on `flush()` / `poll()` and on `close()`), because a per-message `log()` tops out at a few thousand frames per
second. Every row carries two timelines: `sim_time` (duration, from the message's time_boot_ms / time_usec; a
message without a stamp takes the latest stamp seen) and `wall_time` (timestamp, the caller's `wall_time_s` or
time.time()). sim_time never depends on the wall clock.

Entity layout (local NED metres, `world` is ViewCoordinates FRD, i.e. NED):

    meta                        static TextDocument: JSON metadata (format, controller, via, helix, helix_items)
    world                       static ViewCoordinates.FRD
    world/reference             static LineStrips3D: the analytic helix (ENU helix centred on home -> NED)
    world/vehicle               Transform3D: LOCAL_POSITION_NED translation + latest ATTITUDE_QUATERNION
    world/vehicle/body          static Arrows3D: body axes (FRD: x red, y green, z blue)
    world/vehicle/quad          static LineStrips3D: the + quadrotor (arms and rotor discs on the body x and y axes at
                                the airframe's arm length; the front rotor, body +x, in QUAD_FRONT_COLOUR)
    world/path                  Points3D, one point per LOCAL_POSITION_NED (the flown trail; read by the summary)
    world/path_line             LineStrips3D, one segment per LOCAL_POSITION_NED (from the previous position), coloured
                                by its cross-track error to the helix (PATH_ERROR_COLOURS); the 3D view draws this
    world/setpoint              Points3D, POSITION_TARGET_LOCAL_NED position
    world/truth                 Transform3D: the ground truth's pose (HIL_STATE_QUATERNION), as world/vehicle
    world/truth/body            static Arrows3D: the truth's body axes (lighter colours)
    world/truth_path            Points3D, one point per HIL_STATE_QUATERNION (green; the flown trail is orange)
    truth/ned                   Scalars x3 (north, east, down) of the truth
    position/ned                Scalars x3 (north, east, down)
    setpoint/ned                Scalars x3
    attitude/{roll,pitch,yaw}   Scalars, rad (ATTITUDE)
    rates/{p,q,r}               Scalars, rad/s FRD (ATTITUDE)
    control/thrust_n            Scalars, N (ACTUATOR_CONTROL_TARGET controls[3])
    control/torque_n_m          Scalars x3, N m FRD (controls[0..2])
    battery/voltage_v           Scalars, V (BATTERY_STATUS sum of valid cells, SYS_STATUS voltage_battery)
    battery/remaining           Scalars, fraction 0..1
    errors/cross_track_m        Scalars (log_error)
    errors/time_indexed_m       Scalars (log_error)
    errors/truth/cross_track_m  Scalars (log_truth_error): the truth's distance to the helix
    status/mode                 TextLog "<MODE> armed|disarmed", only on a change (HEARTBEAT)
    status/text                 TextLog, STATUSTEXT with its severity as level
    status/mission              TextLog "mission item N reached" (MISSION_ITEM_REACHED)
    status/helix                TextLog "helix start" / "helix end" (mark_helix_start / mark_helix_end)
    status/truth                TextLog: whether the ground truth is logged and why not (note_truth)

The default blueprint opens on the sim_time timeline (TimePanel), following the latest data: a 3D view of /world
(every entity but the world/path points, which the line draws), the time series beside it, and the status log docked
along the bottom.

Ground truth: a realistic vehicle profile flies on an estimate, and every telemetry stream is that estimate; the
simulated truth comes only as HIL_STATE_QUATERNION (global lat / lon / alt), when asked for. The recorder
converts it to the local NED frame of LOCAL_POSITION_NED with the vehicle's GPS_GLOBAL_ORIGIN (the origin of that
frame; truth messages before the first origin are not logged, `truth_dropped` counts them), and logs it with
the same pose conversion as world/vehicle.

Read it back with groundstation.summary.read_log / summarize.
"""

from __future__ import annotations

import dataclasses
import json
import math
import threading
import time
import warnings
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from flightstack import frames
from flightstack.frames import LocalProjection
from flightstack.reference.helix import Helix
from groundstation import summary
from groundstation.summary import (
    E_ERRORS,
    E_HELIX,
    E_META,
    E_MISSION,
    E_MODE,
    E_PATH,
    E_REFERENCE,
    E_TEXT,
    E_THRUST,
    E_TORQUE,
    E_TRUTH,
    E_TRUTH_ERRORS,
    E_TRUTH_PATH,
    E_TRUTH_STATUS,
    HELIX_END_TEXT,
    HELIX_START_TEXT,
    LOG_FORMAT,
    REACHED_TEXT,
    swarm_entity,
)
from sitl.airframe import N_ROTORS, Airframe

__all__ = ["E_PATH_LINE", "E_QUAD", "FLUSH_ROWS", "FLUSH_WALL_S", "FlightRecorder", "default_blueprint",
           "path_colours", "px4_mode_name", "quad_strips_frd"]

#: Buffered rows (all entities together) that trigger a send.
FLUSH_ROWS = 4096
#: Wall seconds after which buffered rows are sent even if fewer than FLUSH_ROWS.
FLUSH_WALL_S = 0.5
#: Points of the logged reference strip.
REFERENCE_POINTS = 2000
#: time_usec values above this (us) are Unix time, not time since boot, and are not used as sim time.
_UNIX_US = 10**15

PX4_MODES = {
    (1, 0): "MANUAL", (2, 0): "ALTCTL", (3, 0): "POSCTL", (3, 1): "POSCTL.ORBIT", (4, 1): "AUTO.READY",
    (4, 2): "AUTO.TAKEOFF", (4, 3): "AUTO.LOITER", (4, 4): "AUTO.MISSION", (4, 5): "AUTO.RTL", (4, 6): "AUTO.LAND",
    (4, 8): "AUTO.FOLLOW_TARGET", (4, 9): "AUTO.PRECLAND", (5, 0): "ACRO", (6, 0): "OFFBOARD", (7, 0): "STABILIZED",
    (8, 0): "RATTITUDE",
}
_ARMED = 128  # MAV_MODE_FLAG_SAFETY_ARMED
_AUTOPILOT_INVALID = 8  # MAV_AUTOPILOT_INVALID: a GCS or companion heartbeat, not the autopilot's
_LEVELS = {0: rr.TextLogLevel.CRITICAL, 1: rr.TextLogLevel.CRITICAL, 2: rr.TextLogLevel.CRITICAL,
           3: rr.TextLogLevel.ERROR, 4: rr.TextLogLevel.WARN, 5: rr.TextLogLevel.INFO, 6: rr.TextLogLevel.INFO,
           7: rr.TextLogLevel.DEBUG}
_INFO = rr.TextLogLevel.INFO
#: Colours (RGB) of the flown trail (the estimate) and of the ground truth's trail.
ESTIMATE_COLOUR = (255, 140, 0)
TRUTH_COLOUR = (0, 200, 80)
#: The reference helix: grey, thinner than the flown line.
REFERENCE_COLOUR = (150, 150, 150)
REFERENCE_RADIUS_M = 0.008
#: The flown line's colour by cross-track error: (error m, RGB) stops, linear in between, the last colour beyond
#: (cyan on the helix, yellow at 5 cm, red from 15 cm: the seed's PD tracks within ~7.5 cm, Table 4.3).
PATH_ERROR_COLOURS = ((0.0, (0, 200, 255)), (0.05, (255, 210, 0)), (0.15, (255, 0, 60)))
PATH_LINE_RADIUS_M = 0.02
#: The commanded setpoints' points: thinner than the flown line, which they would hide.
SETPOINT_COLOUR = (0, 160, 255)
SETPOINT_RADIUS_M = 0.006
#: The 3D view's camera: from the helix's centre along this NED direction (south-west and up), this many diagonals
#: of the helix's bounding box away.
EYE_DIRECTION_NED = (-0.6, -0.6, -0.5)
EYE_DISTANCE_SPANS = 1.2
#: The quadrotor drawing: rotor disc radius as a fraction of the arm length (a drawing choice: the airframe table has
#: no propeller size), segments per disc, line radius in screen points (drawn true to scale, the 17 cm vehicle stays
#: visible beside a metres-wide helix), colours (front rotor = body +x).
QUAD_ROTOR_RADIUS_FRACTION = 0.45
QUAD_RING_SEGMENTS = 24
QUAD_LINE_RADIUS_UI = 1.0
QUAD_COLOUR = (40, 40, 40)
QUAD_FRONT_COLOUR = (230, 30, 30)
#: New entities (beside summary's E_*, which the summary reads back).
E_PATH_LINE = "world/path_line"
E_QUAD = "world/vehicle/quad"
#: MAVLink integer scales: degrees * 1e7 (lat / lon), millimetres (altitude).
_DEG_E7 = 1e7
_MM_PER_M = 1000.0


def _quat_xyzw(w: float, x: float, y: float, z: float) -> tuple[float, float, float, float]:
    """A MAVLink attitude quaternion (w, x, y, z; FRD body to NED) in Rerun's order (x, y, z, w), same frame."""
    return x, y, z, w


def px4_mode_name(custom_mode: int) -> str:
    """PX4 mode name of HEARTBEAT.custom_mode (main = bits 16-23, sub = bits 24-31), e.g. 'AUTO.MISSION'."""
    main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
    name = PX4_MODES.get((main, sub))
    if name is None and main != 4:
        name = PX4_MODES.get((main, 0))
    return name or f"MODE({main}/{sub})"


def path_colours(cross_track_m: np.ndarray) -> np.ndarray:
    """RGB (N x 3, uint8) of the flown line for cross-track errors (N,) in m, by PATH_ERROR_COLOURS."""
    d = np.asarray(cross_track_m, dtype=np.float64).reshape(-1)
    stops = np.array([s[0] for s in PATH_ERROR_COLOURS])
    rgb = np.array([s[1] for s in PATH_ERROR_COLOURS], dtype=np.float64)
    out = np.stack([np.interp(d, stops, rgb[:, k]) for k in range(3)], axis=1)
    return np.rint(out).astype(np.uint8)


def quad_strips_frd(arm_length_m: float) -> list[np.ndarray]:
    """Line strips (each K x 3, body FRD m) of the seed's + quadrotor: the two arms, then one disc per rotor.

    Rotor i sits on the body x / y axes at the arm length (sitl/rotors.py: 1 on +x, 2 on +y, 3 on -x, 4 on -y, body
    FLU), converted to FRD by flightstack.frames; the first disc is the front rotor (+x)."""
    angles = np.arange(N_ROTORS) * (2.0 * np.pi / N_ROTORS)
    rotors_flu = arm_length_m * np.stack([np.cos(angles), np.sin(angles), np.zeros(N_ROTORS)], axis=1)
    rotors = frames.flu_to_frd(np.round(rotors_flu, 12))
    ring = np.linspace(0.0, 2.0 * np.pi, QUAD_RING_SEGMENTS + 1)
    disc = QUAD_ROTOR_RADIUS_FRACTION * arm_length_m * np.stack([np.cos(ring), np.sin(ring), np.zeros(ring.size)],
                                                                 axis=1)
    arms = [np.stack([rotors[0], rotors[2]]), np.stack([rotors[1], rotors[3]])]
    return arms + [r + disc for r in rotors]


def helix_eye(helix: Helix) -> rrb.EyeControls3D:
    """An orbit camera on the helix's bounding box centre (NED m), from above and to the south-west, NED up = -z."""
    ref = summary.helix_reference_ned(helix, REFERENCE_POINTS)
    low, high = ref.min(axis=0), ref.max(axis=0)
    centre = (low + high) / 2.0
    span = float(np.linalg.norm(high - low))
    return rrb.EyeControls3D(position=centre + EYE_DISTANCE_SPANS * span * np.asarray(EYE_DIRECTION_NED),
                             look_target=centre, eye_up=[0.0, 0.0, -1.0])


def default_blueprint(helix: Helix | None = None) -> rrb.Blueprint:
    """Opens on sim_time: 3D view of /world (flown line, reference, quad) beside the time series, status log docked.

    helix: frame the 3D view on it (helix_eye); None = the viewer's own framing of the scene."""
    trail = rrb.VisibleTimeRange("sim_time", start=rrb.TimeRangeBoundary.infinite(),
                                 end=rrb.TimeRangeBoundary.cursor_relative())
    plots = rrb.Vertical(
        rrb.TimeSeriesView(origin="/errors", name="tracking error (m)"),
        rrb.Tabs(
            rrb.TimeSeriesView(origin="/attitude", name="attitude (rad)"),
            rrb.TimeSeriesView(origin="/rates", name="body rates (rad/s)"),
            rrb.TimeSeriesView(origin="/position", contents=["/position/**", "/setpoint/**", "/truth/**"],
                               name="position / setpoint / truth (m)"),
        ),
        rrb.Tabs(
            rrb.TimeSeriesView(origin="/control", name="inner loop: thrust (N), torques (N m)"),
            rrb.TimeSeriesView(origin="/battery", name="battery"),
        ),
    )
    return rrb.Blueprint(
        rrb.Vertical(
            rrb.Horizontal(
                rrb.Spatial3DView(origin="/world", name="flight (NED)", time_ranges=trail,
                                  contents=["+ /world/**", f"- /{E_PATH}"],
                                  eye_controls=None if helix is None else helix_eye(helix)),
                plots,
                column_shares=[3, 2],
            ),
            rrb.TextLogView(origin="/status", name="status"),
            row_shares=[4, 1],
        ),
        rrb.TimePanel(timeline="sim_time", state="collapsed", play_state="following"),
        collapse_panels=True,
    )


def _open_stream(path: Path, app_id: str, rerun_url: str | None, blueprint: rrb.Blueprint) -> rr.RecordingStream:
    """A recording stream into the file at path (directories created), teed to rerun_url if given; ValueError."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ValueError(f"cannot create the directory of {path}: {exc.strerror}") from None
    rec = rr.RecordingStream(app_id)
    try:
        sinks = [rr.FileSink(str(path))]
        if rerun_url:
            sinks.append(rr.GrpcSink(rerun_url))
    except (RuntimeError, ValueError) as exc:
        raise ValueError(f"cannot open the Rerun sinks for {path}: {exc}") from None
    try:
        rec.set_sinks(*sinks, default_blueprint=blueprint)
    except RuntimeError as exc:  # e.g. the path is a directory
        raise ValueError(f"cannot open the Rerun log {path}: {exc}") from None
    return rec


def swarm_blueprint(system_ids: list[int]) -> rrb.Blueprint:
    """Opens on sim_time: every vehicle in one 3D view, one tab per vehicle of its errors and attitude, the status."""
    trail = rrb.VisibleTimeRange("sim_time", start=rrb.TimeRangeBoundary.infinite(),
                                 end=rrb.TimeRangeBoundary.cursor_relative())
    hidden = [f"- /{swarm_entity(s, E_PATH)}" for s in system_ids]
    per_vehicle = rrb.Tabs(*[rrb.Vertical(
        rrb.TimeSeriesView(origin=f"/vehicles/{s}/errors", name=f"sysid {s}: tracking error (m)"),
        rrb.TimeSeriesView(origin=f"/vehicles/{s}/attitude", name=f"sysid {s}: attitude (rad)"),
        name=f"sysid {s}") for s in system_ids])
    return rrb.Blueprint(
        rrb.Vertical(
            rrb.Horizontal(rrb.Spatial3DView(origin="/world", name="swarm (NED)", time_ranges=trail,
                                             contents=["+ /world/**", *hidden]),
                           per_vehicle, column_shares=[3, 2]),
            rrb.TextLogView(origin="/vehicles", name="status"),
            row_shares=[4, 1],
        ),
        rrb.TimePanel(timeline="sim_time", state="collapsed", play_state="following"),
        collapse_panels=True,
    )


class SwarmRecording:
    """One .rrd for a swarm (groundstation fly --vehicles): each vehicle's FlightRecorder logs into it through a
    view that puts its entities under its system id (swarm_entity), and each vehicle's local NED frame is placed
    at its origin's offset from the first vehicle's (a static Transform3D on world/vehicles/<id>)."""

    def __init__(self, path: str | Path, system_ids: list[int], app_id: str = "flightstack",
                 rerun_url: str | None = None) -> None:
        self.path = Path(path)
        self.system_ids = list(system_ids)
        self.rec = _open_stream(self.path, app_id, rerun_url, swarm_blueprint(self.system_ids))
        self.rec.send_recording_name(f"swarm of {len(self.system_ids)}")
        self.rec.log("world", rr.ViewCoordinates.FRD, static=True)
        self.rec.log("meta", rr.TextDocument(json.dumps({"format": LOG_FORMAT, "swarm": self.system_ids}),
                                             media_type=rr.MediaType.TEXT), static=True)
        self._origins: dict[int, LocalProjection] = {}
        self._lock = threading.Lock()
        self._closed = False

    def view(self, system_id: int) -> _VehicleView:
        """The stream a vehicle's recorder logs into."""
        return _VehicleView(self, int(system_id))

    def place(self, system_id: int, projection: LocalProjection) -> None:
        """Put vehicle system_id's local NED frame (its origin `projection`) into the swarm's 3D scene, at its
        offset from the first vehicle's (the lowest system id; the others wait for it)."""
        with self._lock:
            self._origins[system_id] = projection
            reference = self._origins.get(self.system_ids[0])
            if reference is None:
                return
            todo = list(self._origins.items()) if system_id == self.system_ids[0] else [(system_id, projection)]
        for sysid, origin in todo:
            offset = reference.to_local(*origin.home)
            self.rec.log(f"world/vehicles/{sysid}", rr.Transform3D(translation=[float(v) for v in offset]),
                         static=True)

    def close(self) -> None:
        """Flush and close the file (after every vehicle's recorder closed)."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
        self.rec.flush()
        self.rec.disconnect()


class _VehicleView:
    """A RecordingStream look-alike for one vehicle of a SwarmRecording (log, send_columns, flush)."""

    def __init__(self, swarm: SwarmRecording, system_id: int) -> None:
        self.swarm = swarm
        self.system_id = system_id

    def log(self, path: str, *args, **kwargs) -> None:
        if path.lstrip("/") == "world":
            return  # the swarm's own
        self.swarm.rec.log(swarm_entity(self.system_id, path), *args, **kwargs)

    def send_columns(self, path: str, *args, **kwargs) -> None:
        self.swarm.rec.send_columns(swarm_entity(self.system_id, path), *args, **kwargs)

    def place(self, projection: LocalProjection) -> None:
        self.swarm.place(self.system_id, projection)

    def get_recording_id(self) -> str:
        return self.swarm.rec.get_recording_id()

    def send_recording_name(self, _name: str) -> None:
        """The swarm's recording has its own name."""

    def send_property(self, name: str, values) -> None:
        self.swarm.rec.send_property(f"{name}_{self.system_id}", values)

    def flush(self) -> None:
        self.swarm.rec.flush()

    def disconnect(self) -> None:
        """The swarm's file stays open for the other vehicles (SwarmRecording.close closes it)."""


def _scalar_columns(values: np.ndarray):
    return rr.Scalars.columns(scalars=values)


class FlightRecorder:
    """Vehicle telemetry into a Rerun .rrd (and optionally a live viewer); see the module docstring.

    Thread-safe (one lock). After `close()` further messages are ignored.
    """

    def __init__(self, path: str | Path, helix: Helix, controller: str = "", via: str = "",
                 rerun_url: str | None = None, app_id: str = "flightstack", *,
                 helix_items: tuple[int, int] | None = None, flush_rows: int = FLUSH_ROWS,
                 flush_wall_s: float = FLUSH_WALL_S, arm_length_m: float | None = None,
                 swarm: SwarmRecording | None = None, system_id: int = 0) -> None:
        """Open the recording at `path` (parent directories created; an existing file is replaced).

        helix: the reference flown (logged as world/reference and in the metadata); controller, via: free text
        for the metadata (via "mission" / "offboard" selects the mode of the helix window, see summary);
        rerun_url: also stream to a viewer, e.g. "rerun+http://127.0.0.1:9876/proxy" (with nobody listening,
        opening blocks ~5 s, data is buffered in memory and close() warns); helix_items: (first, last) mission seq
        of the helix waypoints (summary.mission_helix_items), for the helix window; arm_length_m: of the quadrotor
        drawn at the vehicle's pose (default: sitl.airframe.Airframe's). ValueError if the file cannot be opened.
        swarm, system_id: log into the swarm's one recording (its file; `path` is ignored), this vehicle's
        entities under world/vehicles/<system_id>/ and vehicles/<system_id>/ (SwarmRecording).
        """
        self.path = Path(path)
        self.helix = helix
        self.controller = controller
        self.via = via
        self.rerun_url = rerun_url
        self.live_error: str | None = None
        self.helix_items = None if helix_items is None else (int(helix_items[0]), int(helix_items[1]))
        self.arm_length_m = Airframe().arm_length_m if arm_length_m is None else float(arm_length_m)
        if not (math.isfinite(self.arm_length_m) and self.arm_length_m > 0):
            raise ValueError(f"arm_length_m must be a positive number of metres, got {arm_length_m!r}")
        self._flush_rows = max(1, int(flush_rows))
        self._flush_wall_s = float(flush_wall_s)
        self._lock = threading.RLock()
        self._closed = False
        if swarm is not None:
            self.path = swarm.path
            self.rec = swarm.view(system_id)
        else:
            self.rec = _open_stream(self.path, app_id, rerun_url, default_blueprint(helix))

        # latest state
        self._t_ns = 0
        self._quat_xyzw = (0.0, 0.0, 0.0, 1.0)
        self._mode: tuple[str, bool] | None = None
        # buffers: rows (t_ns, wall_s, values...)
        self._pos: list[tuple] = []
        self._att: list[tuple] = []
        self._sp: list[tuple] = []
        self._act: list[tuple] = []
        self._bat: list[tuple] = []
        self._err: list[tuple] = []
        self._err_ti: list[tuple] = []
        self._truth: list[tuple] = []
        self._err_truth: list[tuple] = []
        self._projection: LocalProjection | None = None  # from GPS_GLOBAL_ORIGIN: local NED of the telemetry
        self._origin_int: tuple[int, int, int] | None = None
        self._texts: dict[str, list[tuple]] = {E_MODE: [], E_TEXT: [], E_MISSION: [], E_HELIX: [], E_TRUTH_STATUS: []}
        self._pending = 0
        self._last_flush = time.monotonic()
        # live data (same precision as the file: positions float32, times integer ns)
        self._track: list[tuple[int, float, float, float]] = []
        self._truth_track: list[tuple[int, float, float, float]] = []
        self._line_end: np.ndarray | None = None  # the last position of world/path_line (NED m)
        #: (sim s, (north, east, down) m) of the latest truth sample logged, None if the latest was not logged.
        self.last_truth: tuple[float, tuple[float, float, float]] | None = None
        self.truth_dropped = 0  # HIL_STATE_QUATERNION before GPS_GLOBAL_ORIGIN: not logged
        self.truth_status: str | None = None
        self.mode_changes: list[tuple[float, str, bool]] = []
        self.reached: list[tuple[float, int]] = []
        self.helix_markers: list[tuple[float, str]] = []
        self.messages = 0  # messages of a recorded type taken so far

        self._handlers = {
            "LOCAL_POSITION_NED": self._on_local_position,
            "ATTITUDE_QUATERNION": self._on_attitude_quaternion,
            "ATTITUDE": self._on_attitude,
            "POSITION_TARGET_LOCAL_NED": self._on_position_target,
            "ACTUATOR_CONTROL_TARGET": self._on_actuator_control,
            "BATTERY_STATUS": self._on_battery_status,
            "SYS_STATUS": self._on_sys_status,
            "HEARTBEAT": self._on_heartbeat,
            "STATUSTEXT": self._on_statustext,
            "MISSION_ITEM_REACHED": self._on_mission_item_reached,
            "GPS_GLOBAL_ORIGIN": self._on_gps_global_origin,
            "HIL_STATE_QUATERNION": self._on_hil_state_quaternion,
        }
        self._log_static()
        # the flown line's colours need the helix's KD-tree (~0.5 s to build): build it now, not in the first send
        # of a flight (a stall there delays the offboard setpoints)
        if helix is not None:
            summary.cross_track_m(np.zeros((1, 3)), helix)

    # -----------------------------------------------------------------------------------------------------------
    # static content
    # -----------------------------------------------------------------------------------------------------------

    @property
    def meta(self) -> dict:
        """The metadata document logged on `meta` (JSON)."""
        return {
            "format": LOG_FORMAT,
            "controller": self.controller,
            "via": self.via,
            "helix": dataclasses.asdict(self.helix),
            "helix_items": None if self.helix_items is None else list(self.helix_items),
            "frame": "local NED m (world ViewCoordinates FRD); helix in ENU centred on home, converted to NED",
            "recording_id": self.rec.get_recording_id(),
            "rerun_sdk": rr.__version__,
        }

    def _log_static(self) -> None:
        rec = self.rec
        meta = self.meta
        rec.send_recording_name(f"helix {self.controller or '?'} via {self.via or '?'}")
        rec.send_property("flightstack", rr.AnyValues(
            controller=self.controller, via=self.via,
            **{f"helix_{k}": float(v) for k, v in meta["helix"].items()}))
        rec.log(E_META, rr.TextDocument(json.dumps(meta, indent=2), media_type=rr.MediaType.TEXT), static=True)
        rec.log("world", rr.ViewCoordinates.FRD, static=True)
        if self.helix is not None:  # an imported flight that flew no helix has no reference
            ref = summary.helix_reference_ned(self.helix, REFERENCE_POINTS)
            rec.log(E_REFERENCE, rr.LineStrips3D([ref], colors=[REFERENCE_COLOUR], radii=[REFERENCE_RADIUS_M]),
                    static=True)
        rec.log("world/vehicle/body", rr.Arrows3D(vectors=np.eye(3) * 0.3, colors=[[255, 0, 0], [0, 200, 0],
                                                                                   [0, 0, 255]]), static=True)
        quad = quad_strips_frd(self.arm_length_m)
        quad_colours = [QUAD_COLOUR] * len(quad)
        quad_colours[2] = QUAD_FRONT_COLOUR  # the first disc: the front rotor
        rec.log(E_QUAD, rr.LineStrips3D(quad, colors=quad_colours, radii=rr.Radius.ui_points([QUAD_LINE_RADIUS_UI])),
                static=True)
        rec.log(E_PATH_LINE, rr.LineStrips3D.from_fields(radii=[PATH_LINE_RADIUS_M]), static=True)
        rec.log(E_PATH, rr.Points3D.from_fields(radii=[0.015], colors=[ESTIMATE_COLOUR]), static=True)
        rec.log(E_TRUTH_PATH, rr.Points3D.from_fields(radii=[0.015], colors=[TRUTH_COLOUR]), static=True)
        rec.log(E_TRUTH + "/body", rr.Arrows3D(vectors=np.eye(3) * 0.2, colors=[[255, 150, 150], [150, 230, 150],
                                                                                [150, 150, 255]]), static=True)
        rec.log("world/setpoint", rr.Points3D.from_fields(radii=[SETPOINT_RADIUS_M], colors=[SETPOINT_COLOUR]),
                static=True)
        rec.log(E_TRUTH_ERRORS, rr.SeriesLines(names=["truth cross-track"], colors=[TRUTH_COLOUR]), static=True)
        for path, names in (("position/ned", ["north", "east", "down"]), ("setpoint/ned", ["north", "east", "down"]),
                            ("truth/ned", ["truth north", "truth east", "truth down"]),
                            (E_TORQUE, ["x (roll)", "y (pitch)", "z (yaw)"]), (E_THRUST, ["thrust"])):
            rec.log(path, rr.SeriesLines(names=names), static=True)

    # -----------------------------------------------------------------------------------------------------------
    # messages
    # -----------------------------------------------------------------------------------------------------------

    def on_message(self, msg, wall_time_s: float | None = None) -> None:
        """Log one pymavlink message from the vehicle (unknown types are ignored)."""
        handler = self._handlers.get(msg.get_type())
        if handler is None:
            return
        w = time.time() if wall_time_s is None else wall_time_s
        with self._lock:
            if self._closed:
                return
            self.messages += 1
            if handler(msg, w):
                self._pending += 1
                if self._pending >= self._flush_rows or time.monotonic() - self._last_flush >= self._flush_wall_s:
                    self._send()

    def _stamp_ms(self, msg) -> int:
        t = msg.time_boot_ms * 1_000_000
        self._t_ns = t
        return t

    def _stamp_us(self, msg) -> int:
        us = msg.time_usec
        if 0 < us < _UNIX_US:
            self._t_ns = us * 1000
        return self._t_ns

    def _on_local_position(self, msg, w):
        t = self._stamp_ms(msg)
        x, y, z = msg.x, msg.y, msg.z
        self._pos.append((t, w, x, y, z, *self._quat_xyzw))
        self._track.append((t, x, y, z))
        return True

    def _on_attitude_quaternion(self, msg, w):
        self._stamp_ms(msg)
        self._quat_xyzw = _quat_xyzw(msg.q1, msg.q2, msg.q3, msg.q4)
        return False

    def _on_gps_global_origin(self, msg, w):
        origin = (int(msg.latitude), int(msg.longitude), int(msg.altitude))
        if origin != self._origin_int:
            self._origin_int = origin
            self._projection = LocalProjection(origin[0] / _DEG_E7, origin[1] / _DEG_E7, origin[2] / _MM_PER_M)
            if isinstance(self.rec, _VehicleView):
                self.rec.place(self._projection)
        return False

    def _on_hil_state_quaternion(self, msg, w):
        # its own time_usec, without moving the latest stamp the unstamped telemetry takes: logging the truth
        # changes nothing of what the estimate's log holds
        us = msg.time_usec
        t = us * 1000 if 0 < us < _UNIX_US else self._t_ns
        if self._projection is None:
            self.truth_dropped += 1
            self.last_truth = None
            return False
        n, e, d = (float(c) for c in self._projection.to_local_int(msg.lat, msg.lon, msg.alt))
        self._truth.append((t, w, n, e, d, *_quat_xyzw(*msg.attitude_quaternion)))
        self._truth_track.append((t, n, e, d))
        self.last_truth = (t / 1e9, (n, e, d))
        return True

    def _on_attitude(self, msg, w):
        self._att.append((self._stamp_ms(msg), w, msg.roll, msg.pitch, msg.yaw, msg.rollspeed, msg.pitchspeed,
                          msg.yawspeed))
        return True

    def _on_position_target(self, msg, w):
        self._sp.append((self._stamp_ms(msg), w, msg.x, msg.y, msg.z))
        return True

    def _on_actuator_control(self, msg, w):
        if msg.group_mlx != 0:
            return False
        c = msg.controls
        self._act.append((self._stamp_us(msg), w, c[3], c[0], c[1], c[2]))
        return True

    def _on_battery_status(self, msg, w):
        cells = [v for v in msg.voltages if v != 65535]
        volts = sum(cells) / 1000.0 if cells else math.nan
        remaining = msg.battery_remaining / 100.0 if msg.battery_remaining >= 0 else math.nan
        self._bat.append((self._t_ns, w, volts, remaining))
        return True

    def _on_sys_status(self, msg, w):
        volts = msg.voltage_battery / 1000.0 if msg.voltage_battery != 65535 else math.nan
        remaining = msg.battery_remaining / 100.0 if msg.battery_remaining >= 0 else math.nan
        self._bat.append((self._t_ns, w, volts, remaining))
        return True

    def _on_heartbeat(self, msg, w):
        if msg.autopilot == _AUTOPILOT_INVALID:
            return False
        state = (px4_mode_name(msg.custom_mode), bool(msg.base_mode & _ARMED))
        if state == self._mode:
            return False
        self._mode = state
        self.mode_changes.append((self._t_ns / 1e9, state[0], state[1]))
        text = summary.MODE_TEXT.format(mode=state[0], state="armed" if state[1] else "disarmed")
        self._texts[E_MODE].append((self._t_ns, w, text, _INFO))
        return True

    def _on_statustext(self, msg, w):
        text = msg.text
        if isinstance(text, bytes | bytearray):
            text = text.decode("utf-8", errors="replace")
        text = text.split("\x00", 1)[0]
        self._texts[E_TEXT].append((self._t_ns, w, text, _LEVELS.get(msg.severity, _INFO)))
        return True

    def _on_mission_item_reached(self, msg, w):
        self.reached.append((self._t_ns / 1e9, int(msg.seq)))
        self._texts[E_MISSION].append((self._t_ns, w, REACHED_TEXT.format(seq=int(msg.seq)), _INFO))
        return True

    def log_error(self, sim_time_s: float, cross_track_m: float, time_indexed_m: float | None = None,
                  wall_time_s: float | None = None) -> None:
        """Log tracking errors (m) computed by the caller at sim_time_s on errors/cross_track_m (/time_indexed_m)."""
        t = int(round(sim_time_s * 1e9))
        w = time.time() if wall_time_s is None else wall_time_s
        with self._lock:
            if self._closed:
                return
            self._err.append((t, w, cross_track_m))
            if time_indexed_m is not None:
                self._err_ti.append((t, w, time_indexed_m))
            self._pending += 1
            if self._pending >= self._flush_rows:
                self._send()

    def log_truth_error(self, sim_time_s: float, cross_track_m: float, wall_time_s: float | None = None) -> None:
        """Log the ground truth's cross-track error (m) at sim_time_s on errors/truth/cross_track_m."""
        w = time.time() if wall_time_s is None else wall_time_s
        with self._lock:
            if self._closed:
                return
            self._err_truth.append((int(round(sim_time_s * 1e9)), w, cross_track_m))
            self._pending += 1
            if self._pending >= self._flush_rows:
                self._send()

    def note_truth(self, text: str, level: str = "INFO", wall_time_s: float | None = None) -> None:
        """Say on status/truth whether the ground truth is logged (and why not), at the latest sim time."""
        w = time.time() if wall_time_s is None else wall_time_s
        with self._lock:
            if self._closed:
                return
            self.truth_status = text
            self._texts[E_TRUTH_STATUS].append((self._t_ns, w, text, getattr(rr.TextLogLevel, level, _INFO)))
            self._pending += 1

    def log_text(self, text: str, level: str = "ERROR", wall_time_s: float | None = None) -> None:
        """A ground-station message (e.g. why the flight failed) on status/text at the latest sim time."""
        w = time.time() if wall_time_s is None else wall_time_s
        with self._lock:
            if self._closed:
                return
            self._texts[E_TEXT].append((self._t_ns, w, text, getattr(rr.TextLogLevel, level, _INFO)))
            self._pending += 1

    def mark_helix_start(self, sim_time_s: float | None = None, wall_time_s: float | None = None) -> None:
        """Mark the start of the helix (default: the latest sim time seen); the summary's first window rule."""
        self._marker("start", HELIX_START_TEXT, sim_time_s, wall_time_s)

    def mark_helix_end(self, sim_time_s: float | None = None, wall_time_s: float | None = None) -> None:
        """Mark the end of the helix (default: the latest sim time seen)."""
        self._marker("end", HELIX_END_TEXT, sim_time_s, wall_time_s)

    def _marker(self, kind: str, text: str, sim_time_s, wall_time_s) -> None:
        w = time.time() if wall_time_s is None else wall_time_s
        with self._lock:
            if self._closed:
                return
            t = self._t_ns if sim_time_s is None else int(round(sim_time_s * 1e9))
            self.helix_markers.append((t / 1e9, kind))
            self._texts[E_HELIX].append((t, w, text, _INFO))
            self._pending += 1

    # -----------------------------------------------------------------------------------------------------------
    # live data
    # -----------------------------------------------------------------------------------------------------------

    @property
    def sim_time_s(self) -> float:
        """The latest sim time seen (s)."""
        return self._t_ns / 1e9

    def track(self) -> tuple[np.ndarray, np.ndarray]:
        """(times_s (N,), positions_ned_m (N x 3)) of every LOCAL_POSITION_NED so far, as the file stores them."""
        with self._lock:
            rows = list(self._track)
        return self._as_track(rows)

    def truth_track(self) -> tuple[np.ndarray, np.ndarray]:
        """(times_s (M,), positions_ned_m (M x 3), local NED) of every truth sample logged so far, as stored."""
        with self._lock:
            rows = list(self._truth_track)
        return self._as_track(rows)

    @staticmethod
    def _as_track(rows: list[tuple[int, float, float, float]]) -> tuple[np.ndarray, np.ndarray]:
        if not rows:
            return np.zeros(0), np.zeros((0, 3))
        t = np.array([r[0] for r in rows], dtype=np.int64) / 1e9
        p = np.array([r[1:] for r in rows], dtype=np.float32).astype(np.float64)
        return t, p

    def helix_window(self) -> tuple[tuple[float | None, float | None] | None, str]:
        """(window, rule) from the events so far, by summary.helix_window_from_events."""
        with self._lock:
            return summary.helix_window_from_events(list(self.mode_changes), list(self.reached),
                                                    list(self.helix_markers), self.helix_items, self.via)

    def metrics(self, helix_window=...) -> dict:
        """summary.flight_metrics of the live tracks, estimate and truth (window: the logged rule unless given;
        None = all)."""
        rule = "given"
        if helix_window is ...:
            helix_window, rule = self.helix_window()
        t, p = self.track()
        truth_t, truth_p = self.truth_track()
        out = summary.flight_metrics(t, p, truth_t, truth_p, self.helix, helix_window, self.via, self.truth_status)
        out["window_rule"] = rule
        return out

    # -----------------------------------------------------------------------------------------------------------
    # sending
    # -----------------------------------------------------------------------------------------------------------

    def poll(self) -> None:
        """Send buffered rows if FLUSH_WALL_S has passed since the last send (call it when idle)."""
        with self._lock:
            if not self._closed and self._pending and time.monotonic() - self._last_flush >= self._flush_wall_s:
                self._send()

    def flush(self) -> None:
        """Send all buffered rows to the recording stream now (does not wait for the file)."""
        with self._lock:
            if not self._closed:
                self._send()

    def _columns(self, path: str, t: np.ndarray, w: np.ndarray, columns) -> None:
        self.rec.send_columns(path, [rr.TimeColumn("sim_time", duration=t.astype("timedelta64[ns]")),
                                     rr.TimeColumn("wall_time", timestamp=w)], columns)

    @staticmethod
    def _take(rows: list[tuple]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        a = np.array(rows, dtype=np.float64)
        return a[:, 0].astype(np.int64), a[:, 1], a[:, 2:]

    def _send_poses(self, pose: str, trail: str, series: str, t: np.ndarray, w: np.ndarray, v: np.ndarray) -> None:
        """Rows (local NED m, quaternion x, y, z, w) as a pose on `pose`, a trail on `trail` and Scalars x3."""
        xyz = v[:, 0:3]
        self._columns(pose, t, w, rr.Transform3D.columns(translation=xyz, quaternion=v[:, 3:7]))
        self._columns(trail, t, w, rr.Points3D.columns(positions=xyz))
        self._columns(series, t, w, _scalar_columns(xyz))

    def _send_line(self, t: np.ndarray, w: np.ndarray, xyz: np.ndarray) -> None:
        """Positions (N x 3 NED m) as segments from the previous position on world/path_line, coloured by error."""
        starts = np.empty_like(xyz)
        starts[0] = xyz[0] if self._line_end is None else self._line_end
        starts[1:] = xyz[:-1]
        self._line_end = xyz[-1].copy()
        if self.helix is None:  # no reference to measure against: the flown line in one colour
            colours = np.tile(np.asarray(ESTIMATE_COLOUR, dtype=np.uint8), (xyz.shape[0], 1))
        else:
            colours = path_colours(summary.cross_track_m(xyz, self.helix))
        self._columns(E_PATH_LINE, t, w, rr.LineStrips3D.columns(strips=np.stack([starts, xyz], axis=1),
                                                                 colors=colours))

    def _send(self) -> None:
        self._pending = 0
        self._last_flush = time.monotonic()
        col = self._columns
        if self._pos:
            rows, self._pos = self._pos, []
            t, w, v = self._take(rows)
            self._send_poses("world/vehicle", E_PATH, "position/ned", t, w, v)
            self._send_line(t, w, v[:, 0:3])
        if self._truth:
            rows, self._truth = self._truth, []
            self._send_poses(E_TRUTH, E_TRUTH_PATH, "truth/ned", *self._take(rows))
        if self._att:
            rows, self._att = self._att, []
            t, w, v = self._take(rows)
            for k, name in enumerate(("attitude/roll", "attitude/pitch", "attitude/yaw", "rates/p", "rates/q",
                                      "rates/r")):
                col(name, t, w, _scalar_columns(v[:, k]))
        if self._sp:
            rows, self._sp = self._sp, []
            t, w, v = self._take(rows)
            col("world/setpoint", t, w, rr.Points3D.columns(positions=v))
            col("setpoint/ned", t, w, _scalar_columns(v))
        if self._act:
            rows, self._act = self._act, []
            t, w, v = self._take(rows)
            col(E_THRUST, t, w, _scalar_columns(v[:, 0]))
            col(E_TORQUE, t, w, _scalar_columns(v[:, 1:4]))
        if self._bat:
            rows, self._bat = self._bat, []
            t, w, v = self._take(rows)
            col("battery/voltage_v", t, w, _scalar_columns(v[:, 0]))
            col("battery/remaining", t, w, _scalar_columns(v[:, 1]))
        if self._err:
            rows, self._err = self._err, []
            t, w, v = self._take(rows)
            col(E_ERRORS, t, w, _scalar_columns(v[:, 0]))
        if self._err_ti:
            rows, self._err_ti = self._err_ti, []
            t, w, v = self._take(rows)
            col("errors/time_indexed_m", t, w, _scalar_columns(v[:, 0]))
        if self._err_truth:
            rows, self._err_truth = self._err_truth, []
            t, w, v = self._take(rows)
            col(E_TRUTH_ERRORS, t, w, _scalar_columns(v[:, 0]))
        for path, rows in self._texts.items():
            if rows:
                self._texts[path] = []
                t = np.array([r[0] for r in rows], dtype=np.int64)
                w = np.array([r[1] for r in rows], dtype=np.float64)
                col(path, t, w, rr.TextLog.columns(text=[r[2] for r in rows], level=[str(r[3]) for r in rows]))

    def close(self) -> None:
        """Send the buffers, flush the stream and close the file (footer written: `rerun rrd verify` passes).

        Idempotent. A live sink that fails (no viewer at rerun_url) gives a RuntimeWarning and `live_error`, not an
        exception: the file is complete anyway."""
        with self._lock:
            if self._closed:
                return
            try:
                self._send()
                self.rec.flush()
            except RuntimeError as exc:
                if not self.rerun_url:
                    raise
                # the file sink is complete; only the live viewer missed data (it never connected or went away)
                self.live_error = str(exc)
                warnings.warn(f"Rerun live sink {self.rerun_url}: {exc}", RuntimeWarning, stacklevel=2)
            finally:
                self._closed = True
                self.rec.disconnect()

    @property
    def closed(self) -> bool:
        return self._closed

    def __enter__(self) -> FlightRecorder:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
