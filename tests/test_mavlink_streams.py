"""Loopback protocol tests against a real `flightstack run`: the telemetry streams.

Rates are measured against the vehicle's own time stamps (time_boot_ms, or time_usec since boot), i.e. in
sim time, over a window of sim time. Nothing here measures the wall clock: that the wall-clock rate is the sim
rate times --speedup is a benchmark figure (bench/bench_stream_rates.py), not a test. One vehicle
serves the module with three links: a normal (GCS) link, an onboard (API) link, and a second normal link
whose rates SET_MESSAGE_INTERVAL changes (a link's rates are its own, as in PX4), so no test disturbs
another.
"""

from __future__ import annotations

import math
import time

import pytest
from support.mavclient import HOME, MavClient, free_udp_port, mavlink, running_vehicle
from support.vehicle import VehicleProcess

pytestmark = pytest.mark.timeout(60)

SPEEDUP = 10.0

#: PX4's default rates (Hz) on a GCS link, with PX4 SITL's 50 Hz raises (../shared/MAVLINK.md).
NORMAL_RATES = {
    "HEARTBEAT": 1, "SYS_STATUS": 1, "ATTITUDE": 50, "ATTITUDE_QUATERNION": 50, "VFR_HUD": 4,
    "GLOBAL_POSITION_INT": 50, "GPS_RAW_INT": 5, "LOCAL_POSITION_NED": 50, "ALTITUDE": 1, "EXTENDED_SYS_STATE": 1,
    "HOME_POSITION": 0.5, "BATTERY_STATUS": 0.5, "GPS_GLOBAL_ORIGIN": 1, "ATTITUDE_TARGET": 50,
    "POSITION_TARGET_LOCAL_NED": 50,
}
#: PX4's default rates (Hz) on an onboard (API / MAVSDK) link.
ONBOARD_RATES = {
    "ATTITUDE": 100, "ATTITUDE_QUATERNION": 50, "GLOBAL_POSITION_INT": 50, "LOCAL_POSITION_NED": 30,
    "HIGHRES_IMU": 50, "ALTITUDE": 10, "VFR_HUD": 10, "SYS_STATUS": 5, "EXTENDED_SYS_STATE": 5,
    "HOME_POSITION": 0.5, "SYSTEM_TIME": 1,
}
#: Streams the issue asks for whose rate the PX4 tables above leave open: they must at least be there.
ALSO_STREAMED_NORMAL = ("SYSTEM_TIME", "ACTUATOR_CONTROL_TARGET")


class Links:
    """The module's vehicle and one client per link."""

    def __init__(self, proc: VehicleProcess, normal: MavClient, onboard: MavClient, tuned: MavClient) -> None:
        self.proc = proc
        self.normal = normal
        self.onboard = onboard
        self.tuned = tuned


@pytest.fixture(scope="module")
def links():
    ports = [free_udp_port() for _ in range(3)]
    while len(set(ports)) < 3:  # free_udp_port can hand out the same port twice
        ports = [free_udp_port() for _ in range(3)]
    proc = VehicleProcess("--mavlink", f"udpin:127.0.0.1:{ports[0]}", "--mavlink",
                          f"udpin:127.0.0.1:{ports[1]},onboard", "--mavlink", f"udpin:127.0.0.1:{ports[2]}",
                          "--speedup", f"{SPEEDUP:g}")
    clients = []
    try:
        for port in ports:
            clients.append(MavClient(port))
            clients[-1].connect()
        clients[0].wait_ready()  # the telemetry of a vehicle with its GPS fix and home set
        yield Links(proc, *clients)
    finally:
        for c in clients:
            c.close()
        proc.stop()


def count_ok(n: int, rate_hz: float, window_s: float) -> bool:
    """n messages in window_s of sim time is rate_hz within 10 % (or one message, for the slow streams)."""
    expected = rate_hz * window_s
    return abs(n - expected) <= max(0.1 * expected, 1.0)


def check_rates(got: dict[str, list], rates: dict[str, float], window_s: float) -> None:
    bad = {name: (len(got.get(name, [])), rate * window_s) for name, rate in rates.items()
           if not count_ok(len(got.get(name, [])), rate, window_s)}
    assert not bad, f"(received, expected) in {window_s} s of sim time: {bad}"


def test_normal_profile_rates(links):
    """On a normal (GCS) link every stream of PX4's GCS table arrives at its rate (+-10 %, or +-1 message for
    the slow ones) in sim time, over 20 s of the vehicle's own time stamps; SYSTEM_TIME and
    ACTUATOR_CONTROL_TARGET are streamed too, and HIGHRES_IMU (onboard profile only) is not."""
    window = 20.0
    got = links.normal.collect(None, window, timeout_s=20.0)
    check_rates(got, NORMAL_RATES, window)
    for name in ALSO_STREAMED_NORMAL:
        assert got.get(name), f"no {name} on the normal link"
    assert not got.get("HIGHRES_IMU"), "HIGHRES_IMU belongs to the onboard profile"


def test_onboard_profile_rates(links):
    """On an onboard (API) link the streams of PX4's onboard table arrive at its rates (ATTITUDE 100 Hz,
    HIGHRES_IMU 50 Hz, LOCAL_POSITION_NED 30 Hz, ...) within 10 % in sim time, over 10 s."""
    window = 10.0
    got = links.onboard.collect(None, window, timeout_s=20.0)
    check_rates(got, ONBOARD_RATES, window)


def test_time_stamps_are_sim_time_and_consistent(links):
    """ATTITUDE.time_boot_ms steps by 20 ms (50 Hz) without going back, 250 (+-10 %) of them in 5 s of sim time;
    messages sent in the same instant agree on the time (GPS_RAW_INT/ALTITUDE time_usec and
    SYSTEM_TIME.time_boot_ms within 25 ms of the ATTITUDE stamps around them). (How fast the sim time runs
    against the wall clock at --speedup is measured by bench/bench_stream_rates.py.)"""
    window = 5.0
    got = links.normal.collect(["ATTITUDE", "GPS_RAW_INT", "ALTITUDE", "SYSTEM_TIME"], window)
    att = got["ATTITUDE"]
    assert count_ok(len(att), 50, window), f"{len(att)} ATTITUDE in {window} s of sim time"
    steps = {b.time_boot_ms - a.time_boot_ms for a, b in zip(att, att[1:], strict=False)}
    assert steps <= {19, 20, 21}, f"ATTITUDE time_boot_ms steps {sorted(steps)}"
    stamps = [a.time_boot_ms for a in att]
    for name, field, scale in (("GPS_RAW_INT", "time_usec", 1000), ("ALTITUDE", "time_usec", 1000),
                               ("SYSTEM_TIME", "time_boot_ms", 1)):
        assert got[name], f"no {name}"
        for msg in got[name]:
            t = getattr(msg, field) // scale
            nearest = min(stamps, key=lambda s, t=t: abs(s - t))
            assert abs(nearest - t) <= 25, f"{name}.{field} {t} ms, nearest ATTITUDE {nearest} ms"


@pytest.mark.parametrize("speedup", [20.0])
def test_sim_time_rate_does_not_depend_on_speedup(speedup):
    """At --speedup X (20 here; the module's vehicle runs at 10), ATTITUDE stays at 50 Hz of sim time (+-10 %,
    time_boot_ms steps of 20 ms): rates are sim-time rates. (Its wall-clock rate, 50 X Hz, is a benchmark
    figure: bench/bench_stream_rates.py.)"""
    window = 2.5 * speedup / 4.0  # 12.5 s of sim time
    with running_vehicle(speedup=speedup) as (_proc, port):
        client = MavClient(port)
        try:
            client.connect()
            att = client.collect(["ATTITUDE"], window, timeout_s=30.0)["ATTITUDE"]
        finally:
            client.close()
    sim_span = (att[-1].time_boot_ms - att[0].time_boot_ms) / 1000.0
    assert (len(att) - 1) / sim_span == pytest.approx(50.0, rel=0.10)
    assert count_ok(len(att), 50, window), f"{len(att)} ATTITUDE in {window} s of sim time"
    steps = {b.time_boot_ms - a.time_boot_ms for a, b in zip(att, att[1:], strict=False)}
    assert steps <= {19, 20, 21}, f"ATTITUDE time_boot_ms steps {sorted(steps)}"


def test_telemetry_of_a_vehicle_at_rest_at_home(links):
    """On the ground at the default home (47.397742, 8.545594, 488 m): LOCAL_POSITION_NED at the origin and
    still; GLOBAL_POSITION_INT, GPS_RAW_INT (3D fix), HOME_POSITION and GPS_GLOBAL_ORIGIN at home; ALTITUDE
    and VFR_HUD at 488 m AMSL, 0 m relative; EXTENDED_SYS_STATE ON_GROUND; BATTERY_STATUS and SYS_STATUS
    with a plausible charge; ACTUATOR_CONTROL_TARGET (the inner loop's outputs) all zero while disarmed."""
    c = links.normal
    c.drain()
    lat, lon, alt_mm = round(HOME[0] * 1e7), round(HOME[1] * 1e7), round(HOME[2] * 1000)
    names = ["LOCAL_POSITION_NED", "GLOBAL_POSITION_INT", "GPS_RAW_INT", "HOME_POSITION", "GPS_GLOBAL_ORIGIN",
             "ALTITUDE", "VFR_HUD", "EXTENDED_SYS_STATE", "BATTERY_STATUS", "SYS_STATUS", "ACTUATOR_CONTROL_TARGET"]
    got = {}
    for msg in c.messages(8.0):
        got.setdefault(msg.get_type(), msg)
        if all(n in got for n in names):
            break
    assert all(n in got for n in names), f"missing {[n for n in names if n not in got]}"
    lp = got["LOCAL_POSITION_NED"]
    assert max(abs(v) for v in (lp.x, lp.y, lp.z, lp.vx, lp.vy, lp.vz)) < 0.01, lp
    gp = got["GLOBAL_POSITION_INT"]
    assert (abs(gp.lat - lat), abs(gp.lon - lon), abs(gp.alt - alt_mm), abs(gp.relative_alt)) <= (2, 2, 10, 10), gp
    raw = got["GPS_RAW_INT"]
    assert raw.fix_type >= 3 and raw.satellites_visible >= 6, raw
    assert abs(raw.lat - lat) <= 2 and abs(raw.lon - lon) <= 2, raw
    for name, la, lo, al in (("HOME_POSITION", "latitude", "longitude", "altitude"),
                             ("GPS_GLOBAL_ORIGIN", "latitude", "longitude", "altitude")):
        m = got[name]
        assert (abs(getattr(m, la) - lat), abs(getattr(m, lo) - lon), abs(getattr(m, al) - alt_mm)) <= (2, 2, 10), m
    a = got["ALTITUDE"]
    assert a.altitude_amsl == pytest.approx(488.0, abs=0.05) and abs(a.altitude_relative) < 0.05, a
    assert got["VFR_HUD"].alt == pytest.approx(488.0, abs=0.05) and got["VFR_HUD"].groundspeed < 0.05
    assert got["EXTENDED_SYS_STATE"].landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND
    bat = got["BATTERY_STATUS"]
    assert 0 < bat.battery_remaining <= 100 and 0 < bat.voltages[0] < 65535, bat
    sys_status = got["SYS_STATUS"]
    assert 0 < sys_status.battery_remaining <= 100 and sys_status.voltage_battery > 0, sys_status
    assert all(v == 0 for v in got["ACTUATOR_CONTROL_TARGET"].controls), got["ACTUATOR_CONTROL_TARGET"]


def test_sys_status_health_bits(links):
    """SYS_STATUS marks gyro, accelerometer, magnetometer, barometer, GPS, AHRS, battery and the pre-arm
    check (1 << 28, MAVSDK's `is_armable`) present, enabled and healthy."""
    s = links.normal.wait("SYS_STATUS", 5.0)
    wanted = {
        "GYRO": mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO, "ACCEL": mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL,
        "MAG": mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG, "BARO": mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE,
        "GPS": mavlink.MAV_SYS_STATUS_SENSOR_GPS, "AHRS": mavlink.MAV_SYS_STATUS_AHRS,
        "BATTERY": mavlink.MAV_SYS_STATUS_SENSOR_BATTERY, "PREARM_CHECK": mavlink.MAV_SYS_STATUS_PREARM_CHECK,
    }
    for field in ("onboard_control_sensors_present", "onboard_control_sensors_enabled",
                  "onboard_control_sensors_health"):
        bits = getattr(s, field)
        missing = [name for name, bit in wanted.items() if not bits & bit]
        assert not missing, f"{field} = {bits:#x} lacks {missing}"


def test_attitude_messages_agree(links):
    """ATTITUDE, ATTITUDE_QUATERNION, GLOBAL_POSITION_INT.hdg and VFR_HUD.heading describe the same attitude:
    a unit quaternion whose roll / pitch / yaw equal ATTITUDE's, and headings equal to its yaw in degrees."""
    c = links.normal
    c.drain()
    got = {}
    for msg in c.messages(5.0):
        got[msg.get_type()] = msg
        if {"ATTITUDE", "ATTITUDE_QUATERNION", "GLOBAL_POSITION_INT", "VFR_HUD"} <= got.keys():
            break
    att, q = got["ATTITUDE"], got["ATTITUDE_QUATERNION"]
    w, x, y, z = q.q1, q.q2, q.q3, q.q4
    assert math.isclose(w * w + x * x + y * y + z * z, 1.0, abs_tol=1e-5)
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    assert (roll, pitch) == (pytest.approx(att.roll, abs=1e-3), pytest.approx(att.pitch, abs=1e-3))
    assert math.remainder(yaw - att.yaw, 2 * math.pi) == pytest.approx(0.0, abs=1e-3)
    heading = math.degrees(att.yaw) % 360.0
    assert abs(math.remainder(got["GLOBAL_POSITION_INT"].hdg / 100.0 - heading, 360.0)) < 1.0
    assert abs(math.remainder(got["VFR_HUD"].heading - heading, 360.0)) <= 1.0


# Regression (was an xfail): BUG: flightstack/mavlink/streams.py:HighresImuStream.build negates the  specific force a
#  second time (acc = -a), so at rest zacc is +9.8 instead of PX4's -9.8
def test_highres_imu_accelerometer_at_rest(links):
    """HIGHRES_IMU (onboard link) of a vehicle standing level on the ground: the accelerometer reads the
    specific force, -g on the FRD z axis (-9.81 +- 0.3 m/s^2, as PX4 reports), and ~0 on x and y."""
    imu = links.onboard.wait("HIGHRES_IMU", 5.0)
    assert abs(imu.xacc) < 0.3 and abs(imu.yacc) < 0.3, imu
    assert imu.zacc == pytest.approx(-9.81, abs=0.3), f"zacc {imu.zacc}"


def test_highres_imu_gyro_baro_mag_at_rest(links):
    """HIGHRES_IMU (onboard link) of a vehicle standing still: gyros ~0, the barometer ~955 hPa for 488 m
    AMSL, pressure altitude 488 m, and a magnetometer field of plausible strength (0.2-0.7 gauss)."""
    imu = links.onboard.wait("HIGHRES_IMU", 5.0)
    assert max(abs(imu.xgyro), abs(imu.ygyro), abs(imu.zgyro)) < 0.01, imu
    assert imu.abs_pressure == pytest.approx(955.0, abs=5.0), imu
    assert imu.pressure_alt == pytest.approx(488.0, abs=1.0), imu
    assert 0.2 < math.sqrt(imu.xmag ** 2 + imu.ymag ** 2 + imu.zmag ** 2) < 0.7, imu


def test_system_time_is_unix_time(links):
    """SYSTEM_TIME.time_unix_usec is a real Unix time: within 10 minutes of this machine's clock (it is the boot
    time plus the sim time, so it runs ahead of the wall clock by the sim time minus the wall time elapsed:
    about a minute for this module, however slow the machine), and it advances with time_boot_ms (sim time)."""
    sts = links.onboard.collect(["SYSTEM_TIME"], 2.5)["SYSTEM_TIME"]
    assert len(sts) >= 2, sts
    st = sts[-1]
    assert abs(st.time_unix_usec / 1e6 - time.time()) < 600, st
    boot_us = {m.time_unix_usec - 1000 * m.time_boot_ms for m in sts}
    assert max(boot_us) - min(boot_us) <= 1000, f"time_unix_usec - time_boot_ms not constant: {sts}"


def test_set_message_interval(links):
    """SET_MESSAGE_INTERVAL (511) on one link: ATTITUDE at 100000 us gives 10 Hz (+-10 %) of sim time on that
    link while the other normal link keeps 50 Hz; -1 stops it; 0 restores the default 50 Hz; HIGHRES_IMU,
    off on a normal link, can be switched on at 20 Hz. Each request is ACKed ACCEPTED."""
    c, other = links.tuned, links.normal
    interval = mavlink.MAV_CMD_SET_MESSAGE_INTERVAL
    att_id, imu_id = mavlink.MAVLINK_MSG_ID_ATTITUDE, mavlink.MAVLINK_MSG_ID_HIGHRES_IMU
    try:
        assert c.command(interval, att_id, 100_000).result == mavlink.MAV_RESULT_ACCEPTED
        assert count_ok(len(c.collect(["ATTITUDE"], 5.0)["ATTITUDE"]), 10, 5.0)
        assert count_ok(len(other.collect(["ATTITUDE"], 2.0)["ATTITUDE"]), 50, 2.0), "the other link changed"
        assert c.command(interval, att_id, -1).result == mavlink.MAV_RESULT_ACCEPTED
        assert c.collect(["ATTITUDE"], 3.0)["ATTITUDE"] == [], "ATTITUDE still streamed after interval -1"
        assert c.command(interval, att_id, 0).result == mavlink.MAV_RESULT_ACCEPTED
        assert count_ok(len(c.collect(["ATTITUDE"], 4.0)["ATTITUDE"]), 50, 4.0)
        assert c.command(interval, imu_id, 50_000).result == mavlink.MAV_RESULT_ACCEPTED
        assert count_ok(len(c.collect(["HIGHRES_IMU"], 4.0)["HIGHRES_IMU"]), 20, 4.0)
    finally:  # restore, and wait for the ACKs: a late ACCEPTED would answer the next test's command (flaky)
        c.command(interval, imu_id, -1)
        c.command(interval, att_id, 0)


@pytest.mark.parametrize("params, result", [
    ((mavlink.MAVLINK_MSG_ID_ATTITUDE, 10), mavlink.MAV_RESULT_DENIED),  # faster than 1 kHz
    ((mavlink.MAVLINK_MSG_ID_ATTITUDE, math.nan), mavlink.MAV_RESULT_DENIED),
    ((math.nan, 100_000), mavlink.MAV_RESULT_DENIED),
    ((mavlink.MAVLINK_MSG_ID_ADSB_VEHICLE, 100_000), mavlink.MAV_RESULT_UNSUPPORTED),  # a message it lacks
])
def test_set_message_interval_refusals(links, params, result):
    """SET_MESSAGE_INTERVAL with an interval under 1 ms or NaN is DENIED, one for a message the vehicle
    does not produce is UNSUPPORTED, and none of them changes the ATTITUDE rate of that link."""
    c = links.tuned
    assert c.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, *params).result == result
    assert count_ok(len(c.collect(["ATTITUDE"], 2.0)["ATTITUDE"]), 50, 2.0)
