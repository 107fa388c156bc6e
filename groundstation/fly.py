"""`groundstation fly`: the helix flown by a PX4-compatible vehicle, as a mission or as offboard setpoints,
recorded to Rerun and summarised (cross-track error to the analytic helix)."""

from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from flightstack import frames
from flightstack.reference.helix import Helix
from flightstack.reference.layout import R_ACC, R_POS, R_VEL
from groundstation.link import FlightError, VehicleLink
from groundstation.mission import helix_mission
from groundstation.tlog import TlogWriter

CONTROLLERS = ("pd", "smc", "bsc")
PX4_MODES = {(4, 3): "AUTO.LOITER", (4, 2): "AUTO.TAKEOFF", (4, 4): "AUTO.MISSION", (4, 5): "AUTO.RTL",
             (4, 6): "AUTO.LAND", (3, 0): "POSCTL", (6, 0): "OFFBOARD"}
PREARM_BIT = 1 << 28
GPS_BIT = 1 << 5
#: Offboard setpoints are sent at this rate of vehicle time.
OFFBOARD_RATE_HZ = 25.0
#: How long (s of vehicle time) to wait for the vehicle to be ready to arm (GPS fix, home set) after connecting:
#: PX4 SITL gets there in seconds; a real vehicle waiting for satellites may take a minute.
READY_TIMEOUT_SIM_S = 120.0
#: A mission whose helix waypoints were reached in less than this fraction of the helix's duration did not fly it
#: (the vehicle's path between them is timed by the helix): `fly` says so instead of summarizing a degenerate window.
MIN_HELIX_FRACTION = 0.5
#: The ground truth (HIL_STATE_QUATERNION) is asked for at this rate of vehicle time: that of the positions logged
#: (LOCAL_POSITION_NED on a GCS link, PX4 SITL's 50 Hz).
TRUTH_RATE_HZ = 50.0
US_PER_S = 1_000_000
#: Wall seconds to wait for each try of a stream-rate command (a swarm's ground station is busiest right then).
STREAM_RATE_TIMEOUT_S = 1.5


@dataclass
class FlightConfig:
    """What `groundstation fly` was asked to do."""

    connect: str = "udpin:0.0.0.0:14550"
    via: str = "mission"
    helix: Helix = field(default_factory=Helix)
    log_dir: Path = Path("logs")
    rerun_url: str | None = None
    timeout_s: float = 30.0
    points: int | None = None
    signing_key: bytes | None = field(default=None, repr=False)  # MAVLink 2 signing key (never logged)
    log_stem: str | None = None  # the log's file name without suffix (default <UTC stamp>-<controller>-<via>)
    #: stream rates (Hz of vehicle time, by message name) asked for with SET_MESSAGE_INTERVAL before the flight;
    #: None: the link's defaults (a swarm asks for fewer: groundstation.swarm.SWARM_STREAM_RATES_HZ)
    stream_rates_hz: dict[str, float] | None = None
    quiet: bool = False  # no status line on the terminal (a swarm's flights share it)


def mode_name(hb) -> str:
    """PX4 mode of a HEARTBEAT."""
    main = (hb.custom_mode >> 16) & 0xFF
    sub = (hb.custom_mode >> 24) & 0xFF
    return PX4_MODES.get((main, sub if main == 4 else 0), f"{main}/{sub}")


class Progress:
    """One status line on a terminal (nothing when not on a terminal)."""

    def __init__(self, quiet: bool = False) -> None:
        self.tty = sys.stderr.isatty() and not quiet
        self._last = 0.0

    def show(self, text: str) -> None:
        if not self.tty or time.monotonic() - self._last < 0.2:
            return
        self._last = time.monotonic()
        sys.stderr.write("\r" + text[:110].ljust(110))
        sys.stderr.flush()

    def done(self) -> None:
        if self.tty:
            sys.stderr.write("\n")

    def note(self, text: str) -> None:
        """One line on stderr (terminal or not), clear of the status line."""
        sys.stderr.write(("\r" + " " * 110 + "\r" if self.tty else "") + text + "\n")
        sys.stderr.flush()


class Flight:
    """One helix flight: connect, check, upload or stream, arm, fly, land, summarise."""

    def __init__(self, config: FlightConfig, recorder_factory, link: VehicleLink | None = None,
                 before_arm=None) -> None:
        """A flight on a link of its own (config.connect), or on `link` (a swarm's view of its shared socket,
        whose on_message this flight takes over); before_arm(link), if given, is called once the flight is ready
        to arm (a swarm starts its vehicles together)."""
        self.config = config
        self.helix = config.helix
        self.recorder = None
        self._recorder_factory = recorder_factory
        if link is None:
            link = VehicleLink(config.connect, on_message=self._on_message, signing_key=config.signing_key,
                               tlog=TlogWriter())
        else:
            link.on_message = self._on_message
        self.link = link
        self._before_arm = before_arm
        self.progress = Progress(config.quiet)
        self.track_t: list[float] = []
        self.track_ned: list[tuple[float, float, float]] = []
        self.window: tuple[float, float] | None = None
        self.time_errors: list[float] = []
        self.mode = ""
        self.armed = False
        self.ready = False  # the last SYS_STATUS said ready to arm: pre-arm checks and GPS healthy
        self._curve = cKDTree(frames.enu_to_ned(self.helix.curve(40000)))
        self._helix_t0: float | None = None
        self.last_error_m = float("nan")
        self.truth_accepted = False  # the vehicle accepted the ground-truth stream (HIL_STATE_QUATERNION)

    # ----- telemetry -----
    def _on_message(self, msg) -> None:
        if self.recorder is not None:
            self.recorder.on_message(msg, time.time())
        kind = msg.get_type()
        if kind == "HEARTBEAT":
            self.mode = mode_name(msg)
            self.armed = bool(msg.base_mode & 128)
        elif kind == "SYS_STATUS":
            health = msg.onboard_control_sensors_health
            # ready to arm: pre-arm checks pass, and the GPS is healthy if the vehicle has one (a motion-capture
            # lab's vehicle has none)
            gps_ok = bool(health & GPS_BIT) or not msg.onboard_control_sensors_present & GPS_BIT
            self.ready = bool(health & PREARM_BIT) and gps_ok
        elif kind == "LOCAL_POSITION_NED":
            t = msg.time_boot_ms / 1000.0
            self.track_t.append(t)
            self.track_ned.append((msg.x, msg.y, msg.z))
            if self._in_helix(t):
                d, _ = self._curve.query((msg.x, msg.y, msg.z))
                self.last_error_m = float(d)
                if self.recorder is not None:
                    self.recorder.log_error(t, float(d), self._time_error(t, msg))
        elif kind == "HIL_STATE_QUATERNION" and self.recorder is not None:
            truth = self.recorder.last_truth  # this message in local NED, as logged (None if it was not)
            if truth is not None and self._in_helix(truth[0]):
                d, _ = self._curve.query(truth[1])
                self.recorder.log_truth_error(truth[0], float(d))

    def _in_helix(self, t: float) -> bool:
        start = self.window[0] if self.window else self._helix_t0
        end = self.window[1] if self.window else None
        return start is not None and t >= start and (end is None or t <= end)

    def _time_nearest(self, point_ned: np.ndarray, after_s: float) -> float:
        """Sim time (s) of the tracked position nearest point_ned (NED, m) from after_s on."""
        times = np.asarray(self.track_t)
        keep = times >= after_s
        if not keep.any():
            return self.link.sim_time_s
        d = np.linalg.norm(np.asarray(self.track_ned)[keep] - point_ned, axis=1)
        return float(times[keep][int(np.argmin(d))])

    def _time_error(self, t: float, msg):
        if self.config.via != "offboard" or self._helix_t0 is None:
            return None
        ref = self.helix.evaluate(t - self._helix_t0)
        ned = frames.enu_to_ned(ref[R_POS:R_POS + 3])
        e = float(np.linalg.norm(ned - np.array([msg.x, msg.y, msg.z])))
        self.time_errors.append(e)
        return e

    # ----- steps -----
    def _open_log(self) -> None:
        stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())
        stem = self.config.log_stem or f"{stamp}-{self.controller}-{self.config.via}"
        path = self.config.log_dir / f"{stem}.rrd"
        self.recorder = self._recorder_factory(path, self.helix, self.controller, self.config.via,
                                               self.config.rerun_url)
        self.log_path = path
        tlog = getattr(self.link, "tlog", None)  # every frame received and sent, beside the .rrd
        if tlog is not None:
            tlog.open(path.with_suffix(".tlog"))

    def run(self) -> dict:
        """Fly; FlightError with the reason (written to the log too, which is always left readable)."""
        try:
            return self._run()
        except FlightError as exc:
            if self.recorder is None:
                self.controller = getattr(self, "controller", "unknown")
                self._open_log()
            self.recorder.log_text(f"flight failed: {exc}")
            raise

    def _run(self) -> dict:
        cfg = self.config
        link = self.link
        self.controller = "unknown"
        link.wait_heartbeat(cfg.timeout_s)
        refused = self._set_stream_rates()
        self.controller = self._controller()
        self._open_log()
        if refused:
            self.recorder.log_text(f"stream rates kept at the link's defaults: {', '.join(refused)}", "WARN")
        self._request_truth()
        self._wait_ready()
        home = self._home()
        if cfg.via == "mission":
            self._fly_mission(home)
        else:
            self._fly_offboard(home)
        self.progress.done()
        return self.summary()

    def _controller(self) -> str:
        try:
            value = int(self.link.param("CTRL_TYPE"))
            return CONTROLLERS[value] if 0 <= value < len(CONTROLLERS) else f"ctrl{value}"
        except FlightError:
            return "unknown"

    def _set_stream_rates(self) -> list[str]:
        """Ask for config.stream_rates_hz on this link (SET_MESSAGE_INTERVAL, as soon as the vehicle is heard: a
        swarm's full-rate telemetry is what delays the answers); the streams not set (refused or unanswered),
        which keep the link's rates and only cost the ground station more."""
        d = self.link.dialect
        refused = []
        for name, hz in (self.config.stream_rates_hz or {}).items():
            msgid = getattr(d, f"MAVLINK_MSG_ID_{name}")
            try:
                result = self.link.command(d.MAV_CMD_SET_MESSAGE_INTERVAL, [msgid, US_PER_S / hz if hz > 0 else -1],
                                           timeout_s=STREAM_RATE_TIMEOUT_S)
            except FlightError:
                result = None
            if result != d.MAV_RESULT_ACCEPTED:
                refused.append(name)
        return refused

    def _request_truth(self) -> None:
        """Ask for the ground truth (HIL_STATE_QUATERNION at TRUTH_RATE_HZ of vehicle time); a vehicle without one
        (the seed profile: its telemetry is the truth) refuses, and the flight goes on without it, said once."""
        d = self.link.dialect
        interval_us = US_PER_S / TRUTH_RATE_HZ
        try:
            result = self.link.command(d.MAV_CMD_SET_MESSAGE_INTERVAL,
                                       [d.MAVLINK_MSG_ID_HIL_STATE_QUATERNION, interval_us])
        except FlightError:
            result = None
        self.truth_accepted = result == d.MAV_RESULT_ACCEPTED
        if self.truth_accepted:
            self.recorder.note_truth(f"ground truth: HIL_STATE_QUATERNION at {TRUTH_RATE_HZ:g} Hz, logged as "
                                     "world/truth beside the estimate")
            return
        why = "no COMMAND_ACK" if result is None else f"MAV_RESULT {result}"
        self._no_truth(f"no ground truth: the vehicle did not accept HIL_STATE_QUATERNION ({why}); its telemetry "
                       "is all that is logged (on the seed profile that is the truth)")

    def _no_truth(self, text: str) -> None:
        self.recorder.note_truth(text, "WARN")
        self.progress.note(f"groundstation: {text}")

    def _wait_ready(self) -> None:
        """Wait (in vehicle time, up to READY_TIMEOUT_SIM_S) until SYS_STATUS says ready to arm, as a ground station
        does before arming: PX4 refuses to arm before its GPS fix and home position."""
        if self.ready:
            return
        self.progress.show("waiting for the vehicle to be ready to arm (GPS fix, home position)")
        self._wait_sim(lambda: self.ready, READY_TIMEOUT_SIM_S,
                       "the vehicle to be ready to arm (SYS_STATUS pre-arm check: GPS fix, home position)")

    def _home(self) -> tuple[float, float, float]:
        d = self.link.dialect
        msg = self.link.last.get("HOME_POSITION")
        if msg is None:
            self.link.command(d.MAV_CMD_REQUEST_MESSAGE, [d.MAVLINK_MSG_ID_HOME_POSITION])
            msg = self.link.wait_for(lambda m: m.get_type() == "HOME_POSITION", self.config.timeout_s,
                                     "HOME_POSITION")
        return msg.latitude / 1e7, msg.longitude / 1e7, msg.altitude / 1000.0

    def _arm(self) -> None:
        if self._before_arm is not None:
            gate, self._before_arm = self._before_arm, None
            gate(self.link)
        d = self.link.dialect
        result = self.link.command(d.MAV_CMD_COMPONENT_ARM_DISARM, [1])
        if result != d.MAV_RESULT_ACCEPTED:
            text = self.link.last.get("STATUSTEXT")
            why = f": {text.text}" if text is not None else ""
            raise FlightError(f"arming denied (MAV_RESULT {result}){why}")

    def _wait_sim(self, predicate, sim_timeout_s: float, what: str) -> None:
        """Pump until predicate(); FlightError when the vehicle's time advanced sim_timeout_s without it, or
        the wall clock passed the config timeout without any sim progress."""
        start_sim = self.link.sim_time_s
        last_progress = time.monotonic()
        last_sim = start_sim
        while not predicate():
            self.link.pump(0.05)
            self.link.check_link()
            if self.link.sim_time_s > last_sim:
                last_sim = self.link.sim_time_s
                last_progress = time.monotonic()
            if self.link.sim_time_s - start_sim > sim_timeout_s:
                raise FlightError(f"timed out waiting for {what} ({sim_timeout_s:g} s of vehicle time)")
            if time.monotonic() - last_progress > self.config.timeout_s:
                raise FlightError(f"timed out waiting for {what} (the vehicle's clock stopped)")
            self._show()

    def _show(self) -> None:
        err = "" if math.isnan(self.last_error_m) else f" | error {self.last_error_m * 100:.1f} cm"
        cur = self.link.last.get("MISSION_CURRENT")
        where = f"waypoint {cur.seq + 1}/{cur.total}" if (cur is not None and self.config.via == "mission") else ""
        if self.config.via == "offboard" and self._helix_t0 is not None:
            frac = min(1.0, (self.link.sim_time_s - self._helix_t0) / self.helix.duration_s)
            where = f"helix {frac * 100:.0f}%"
        self.progress.show(f"{where} | sim {self.link.sim_time_s:7.2f} s{err} | {self.mode}"
                           f"{' armed' if self.armed else ''}")

    def _fly_mission(self, home) -> None:
        d = self.link.dialect
        items = helix_mission(self.helix, home, self.config.points) if self.config.points else \
            helix_mission(self.helix, home)
        self.link.upload_mission(items)
        back = self.link.download_mission()
        if len(back) != len(items) or any((b.command, b.x, b.y) != (it.command, it.x, it.y) or
                                          abs(b.z - it.z) > 1e-3 for b, it in zip(back, items, strict=False)):
            raise FlightError("the mission read back differs from the one uploaded")
        self._arm()
        result = self.link.command(d.MAV_CMD_DO_SET_MODE, [1, 4, 4])
        if result != d.MAV_RESULT_ACCEPTED:
            raise FlightError(f"the vehicle refused AUTO.MISSION (MAV_RESULT {result})")
        start_seq, last_seq = 2, len(items) - 2
        reached: dict[int, float] = {}
        mission_t0 = self.link.sim_time_s
        helix_start = frames.enu_to_ned(self.helix.start_m())
        helix_end = frames.enu_to_ned(self.helix.evaluate(self.helix.duration_s)[R_POS:R_POS + 3])

        rearmed = []

        def note_reached():
            if self.mode == "AUTO.MISSION" and not self.armed and not reached and not rearmed:
                # the vehicle disarmed itself before the mission took off (PX4's no-takeoff disarm, 10 s of vehicle
                # time: a mode change retried on a lossy link at a high speedup can take that long); a disarmed
                # vehicle's mission waits at its first item, so arm again (once)
                rearmed.append(self.link.sim_time_s)
                self.progress.show("the vehicle disarmed before the mission took off: arming again")
                self._arm()
            # MISSION_ITEM_REACHED is not repeated: on a lossy link one can be lost, so an item also counts as
            # reached (at that time) once MISSION_CURRENT has moved past it or the mission is COMPLETE
            for msg, received_s in list(self._reached_queue):
                if msg.get_type() == "MISSION_ITEM_REACHED":
                    reached.setdefault(msg.seq, received_s)
                else:
                    done = msg.seq if getattr(msg, "mission_state", 0) != 5 else len(items)
                    for seq, point in ((start_seq, helix_start), (last_seq, helix_end)):
                        if done > seq and seq not in reached:
                            # the REACHED message was lost and MISSION_CURRENT may come late (it can be lost
                            # too): the time the vehicle was nearest that waypoint, from the track
                            reached[seq] = self._time_nearest(point, reached.get(start_seq, mission_t0))
            self._reached_queue.clear()
            if start_seq in reached and self._helix_t0 is None:
                self._helix_t0 = reached[start_seq]
            if last_seq in reached and self.window is None:
                self.window = (reached[start_seq], reached[last_seq])
                # the log gets the window as markers: a lost MISSION_ITEM_REACHED would otherwise leave the
                # summary the whole AUTO.MISSION stretch, takeoff and landing included
                self.recorder.mark_helix_start(self.window[0])
                self.recorder.mark_helix_end(self.window[1])
            return self.window is not None and not self.armed  # flown, landed and disarmed

        self._reached_queue = []
        previous = self.link.on_message

        def hook(msg):
            previous(msg)
            if msg.get_type() in ("MISSION_ITEM_REACHED", "MISSION_CURRENT"):
                # stamped as it is parsed: one pump can take up to MAX_MESSAGES_PER_PUMP frames (seconds of
                # vehicle time when the ground station runs behind), and the link's clock at the pump's end would
                # move the item's time by that much (regression: a loaded CI machine measured a 39.9 s helix)
                self._reached_queue.append((msg, self.link.sim_time_s))

        self.link.on_message = hook
        budget = 3.0 * self.helix.duration_s + 120.0
        self._wait_sim(note_reached, budget, "the mission to end (landed and disarmed)")
        flown_s = self.window[1] - self.window[0]
        if flown_s < MIN_HELIX_FRACTION * self.helix.duration_s:
            raise FlightError(f"the helix was not flown: its waypoints were reached within {flown_s:.1f} s of "
                              f"vehicle time (the helix takes {self.helix.duration_s:g} s)")

    def _fly_offboard(self, home) -> None:
        d = self.link.dialect
        link = self.link
        self._arm()
        alt_amsl = home[2] + self.helix.z0_m
        if link.command(d.MAV_CMD_NAV_TAKEOFF, [0, 0, 0, float("nan"), float("nan"), float("nan"), alt_amsl]) != \
                d.MAV_RESULT_ACCEPTED:
            raise FlightError("takeoff refused")
        self._wait_sim(lambda: self.mode == "AUTO.LOITER" and link.last.get("LOCAL_POSITION_NED") is not None
                       and abs(-link.last["LOCAL_POSITION_NED"].z - self.helix.z0_m) < 0.1, 60.0, "the takeoff")
        start = frames.enu_to_ned(self.helix.start_m())
        mask_pos = 0b110111111000
        mask_full = 0b110000000000  # position, velocity, acceleration; no yaw rate; yaw
        # offboard needs setpoints before the switch
        for _ in range(5):
            link.mav.set_position_target_local_ned_send(0, link.target_system, link.target_component, 1, mask_pos,
                                                        *start, 0, 0, 0, 0, 0, 0, math.pi / 2, 0)
            link.pump(0.01)
        if link.command(d.MAV_CMD_DO_SET_MODE, [1, 6, 0]) != d.MAV_RESULT_ACCEPTED:
            raise FlightError("the vehicle refused OFFBOARD")

        def hold_start():
            link.mav.set_position_target_local_ned_send(0, link.target_system, link.target_component, 1, mask_pos,
                                                        *start, 0, 0, 0, 0, 0, 0, math.pi / 2, 0)
            pos = link.last.get("LOCAL_POSITION_NED")
            return pos is not None and np.linalg.norm(np.array([pos.x, pos.y, pos.z]) - start) < 0.02 and \
                math.hypot(pos.vx, pos.vy) < 0.02

        self._wait_sim(hold_start, 60.0, "the helix start")
        self._helix_t0 = link.sim_time_s + 0.1
        self.recorder.mark_helix_start(self._helix_t0)
        next_send = self._helix_t0
        end = self._helix_t0 + self.helix.duration_s

        in_offboard = []  # the vehicle time OFFBOARD was first reported in the helix (HEARTBEAT)

        def stream():
            nonlocal next_send
            now = link.sim_time_s
            if self.mode == "OFFBOARD":
                in_offboard[:1] = in_offboard[:1] or [now]
            elif in_offboard:
                # a helix flown in another mode (the offboard-loss failsafe's POSCTL holds on the curve) is not
                # the helix: say so instead of summarizing it
                text = link.last.get("STATUSTEXT")
                why = f" (the vehicle said {text.text!r})" if text is not None else ""
                raise FlightError(f"the vehicle left OFFBOARD for {self.mode} {now - self._helix_t0:.1f} s into the "
                                  f"helix{why}: the setpoints arrived too late (a ground station stalled in wall time "
                                  f"loses COM_OF_LOSS_T of vehicle time speedup times faster)")
            while next_send <= now + 1.0 / OFFBOARD_RATE_HZ and next_send <= end:
                ref = self.helix.evaluate(max(0.0, next_send - self._helix_t0))
                p = frames.enu_to_ned(ref[R_POS:R_POS + 3])
                v = frames.enu_to_ned(ref[R_VEL:R_VEL + 3])
                a = frames.enu_to_ned(ref[R_ACC:R_ACC + 3])
                link.mav.set_position_target_local_ned_send(int(next_send * 1000), link.target_system,
                                                            link.target_component, 1, mask_full, *p, *v, *a,
                                                            float(frames.yaw_enu_to_ned(self.helix.yaw_rad)), 0)
                next_send += 1.0 / OFFBOARD_RATE_HZ
            return now >= end

        self._wait_sim(stream, self.helix.duration_s + 30.0, "the end of the helix")
        if not in_offboard:
            raise FlightError(f"the vehicle never reported OFFBOARD during the helix (mode {self.mode})")
        self.window = (self._helix_t0, end)
        self.recorder.mark_helix_end(end)
        if link.command(d.MAV_CMD_NAV_LAND, []) != d.MAV_RESULT_ACCEPTED:
            raise FlightError("landing refused")
        self._wait_sim(lambda: not self.armed, 120.0, "landing and disarming")

    def summary(self) -> dict:
        """The flight's figures, computed by the same function `groundstation summary` applies to the log."""
        if self.truth_accepted and not self.recorder.truth_track()[0].size:
            dropped = self.recorder.truth_dropped
            why = f"{dropped} came, none after a GPS_GLOBAL_ORIGIN to place them" if dropped else "none came"
            self._no_truth(f"no ground truth: the vehicle accepted HIL_STATE_QUATERNION but none was logged ({why})")
        self.recorder.flush()
        m = self.recorder.metrics()
        out = {"ok": True, "log": str(self.log_path), "controller": self.controller, "via": self.config.via, **m}
        tlog = getattr(self.link, "tlog", None)
        if tlog is not None and tlog.path is not None:
            out["tlog"] = str(tlog.path)
        if self.config.via == "offboard" and self.time_errors:
            out["max_time_indexed_error_live_m"] = float(np.max(self.time_errors))
        return out

    def close(self) -> None:
        if self.recorder is not None:
            self.recorder.close()
        self.link.close()
