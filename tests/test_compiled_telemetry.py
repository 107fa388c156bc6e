"""The compiled telemetry (flightstack.mavlink.compiled): the high-rate streams' fills and frames.

Layers: the wire order and the framing against pymavlink's (seeded random values, every kind); each fill against
the definition of its fields, computed here from the vehicle with frames.py's conversions (seed, lab and field
vehicles on the ground, climbing, in a stick mode and on attitude / body-rate setpoints); the server: a signing
link (framed by pymavlink from the compiled values) carries the same fields as an unsigned one, and the frames
share datagrams exactly as send_all's do.
"""

from __future__ import annotations

import math
import socket

import numpy as np
import pytest

from flightstack import frames
from flightstack.mavlink import compiled, dialect
from flightstack.mavlink.link import MAX_SEND_DATAGRAM, UdpLink
from flightstack.mavlink.server import MavlinkServer
from flightstack.mavlink.streams import set_values, streams_for
from flightstack.modes import AttitudeSetpoint, OffboardSetpoint
from flightstack.params import ParamStore
from flightstack.vehicle import Vehicle
from sitl.dynamics import O_OMEGA, X_POS, X_QUAT, X_VEL
from sitl.params import GRAVITY_M_S2
from sitl.sensors import BO_ALT_M, IO_ACCEL, IO_GYRO, MO_FIELD, OUT_BARO, OUT_IMU, OUT_MAG

pytestmark = pytest.mark.timeout(300)

D = dialect.load()
PROJECTION = frames.LocalProjection(47.397742, 8.545594, 488.0)
#: The tolerance of a float64 field against its definition (the same arithmetic up to rounding order), absolute.
EXACT = 1e-12
INT_RANGES = {compiled.T_U8: (0, 255), compiled.T_I8: (-128, 127), compiled.T_U16: (0, 65535),
              compiled.T_I16: (-32768, 32767), compiled.T_U32: (0, 2**32 - 1), compiled.T_I32: (-2**31, 2**31 - 1),
              compiled.T_U64: (0, 2**53), compiled.T_I64: (-2**53, 2**53)}


def test_each_kind_writes_pymavlinks_wire_order():
    """GIVEN every compiled kind WHEN its field list and layout are compared with pymavlink's class
    THEN the fields are its ordered_fieldnames and the layout has one wire type per value, arrays expanded."""
    layout = compiled.layouts(D)
    for k, (name, fields) in enumerate(compiled.KINDS.items()):
        cls = compiled.message_class(D, name)
        assert list(fields) == list(cls.ordered_fieldnames), name
        count = sum(max(n, 1) for n in cls.array_lengths)
        assert layout[k, compiled.L_COUNT] == count <= compiled.MAX_VALUES, name
        assert layout[k, compiled.L_MSGID] == cls.id and layout[k, compiled.L_CRC_EXTRA] == cls.crc_extra


def _random_values(rng, types: list[int]) -> np.ndarray:
    """Wire values of the given types: floats of every sign and size (NaN, +-0, infinities), ints over their
    whole range; one draw in four mostly zeros (the trailing-zero truncation)."""
    sparse = rng.random() < 0.25
    out = np.zeros(compiled.MAX_VALUES)
    for i, t in enumerate(types):
        if sparse and rng.random() < 0.8:
            continue
        if t in (compiled.T_F32, compiled.T_F64):
            pick = rng.integers(6)
            out[i] = (math.nan, -0.0, math.inf, -math.inf, rng.normal() * 10.0 ** rng.integers(-6, 7),
                      float(rng.integers(-1000, 1000)))[pick]
        else:
            lo, hi = INT_RANGES[t]
            out[i] = float(rng.integers(lo, hi, endpoint=True))
    return out


def test_frames_are_pymavlinks_for_random_values():
    """GIVEN seeded random values for every compiled kind (2000 draws) and random sequence numbers and ids
    WHEN they are framed by the compiled encoder and, set on pymavlink's message, by pymavlink itself
    THEN the frames are identical byte for byte and parse back to the message."""
    rng = np.random.default_rng(20261218)
    layout = compiled.layouts(D)
    f32, f64 = np.zeros(1, np.float32), np.zeros(1)
    out = np.zeros(compiled.OUT_BYTES, np.uint8)
    mav = D.MAVLink(None)
    for draw in range(2000):
        k = draw % len(compiled.KINDS)
        name = compiled.KINDS_BY_INDEX[k]
        cls = compiled.message_class(D, name)
        values = _random_values(rng, compiled.wire_types(cls))
        msg = streams_for("onboard")[name].blank(mav)
        set_values(msg, values)
        mav.seq, mav.srcSystem, mav.srcComponent = (int(c) for c in rng.integers(0, 256, 3))
        expected = msg.pack(mav)
        start = int(rng.integers(0, 100))
        end = compiled.encode(layout[k], values, mav.seq, mav.srcSystem, mav.srcComponent, out, start, f32, f64)
        assert bytes(out[start:end]) == expected, (name, values[:layout[k, compiled.L_COUNT]])
        parsed = D.MAVLink(None).parse_buffer(bytes(out[start:end]))
        assert [m.get_type() for m in parsed] == [name]


def _values(vehicle: Vehicle, name: str):
    """The compiled fill of one stream for the vehicle now, as the pymavlink message it sends."""
    msg = streams_for("onboard")[name].blank(D.MAVLink(None))
    set_values(msg, compiled.fill_one(compiled.KIND_OF[name], vehicle, PROJECTION))
    return msg


def _check_definitions(v: Vehicle) -> None:
    """Every compiled stream's fields against their definitions on the vehicle now."""
    x = v.state_x.astype(float)
    now_us = v.quad.clock.time_us
    pos_ned, vel_ned = frames.enu_to_ned(x[X_POS:X_POS + 3]), frames.enu_to_ned(x[X_VEL:X_VEL + 3])
    q = frames.quat_enu_flu_to_ned_frd(x[X_QUAT:X_QUAT + 4])
    roll, pitch, yaw = frames.euler_ned_from_quat(q)
    rates = frames.flu_to_frd(v.obs[O_OMEGA:O_OMEGA + 3])
    w, qx, qy, qz = q
    r_body_ned = np.array([[1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy - w * qz), 2 * (qx * qz + w * qy)],
                           [2 * (qx * qy + w * qz), 1 - 2 * (qx * qx + qz * qz), 2 * (qy * qz - w * qx)],
                           [2 * (qx * qz - w * qy), 2 * (qy * qz + w * qx), 1 - 2 * (qx * qx + qy * qy)]]).T

    def close(a, b):
        return np.allclose(np.asarray(a, float), np.asarray(b, float), rtol=0.0, atol=EXACT, equal_nan=True)

    m = _values(v, "ATTITUDE")
    assert m.time_boot_ms == now_us // 1000
    assert close([m.roll, m.pitch, m.yaw], [roll, pitch, yaw]) and close([m.rollspeed, m.pitchspeed, m.yawspeed],
                                                                          rates)
    m = _values(v, "ATTITUDE_QUATERNION")
    assert close([m.q1, m.q2, m.q3, m.q4], q) and close([m.rollspeed, m.pitchspeed, m.yawspeed], rates)
    assert list(m.repr_offset_q) == [0.0] * 4
    m = _values(v, "LOCAL_POSITION_NED")
    assert close([m.x, m.y, m.z], pos_ned) and close([m.vx, m.vy, m.vz], vel_ned)
    m = _values(v, "GLOBAL_POSITION_INT")
    assert (m.lat, m.lon, m.alt) == PROJECTION.to_global_int(*pos_ned)
    home_down = -float(v.home_position_m[2])
    assert m.relative_alt == round((home_down - pos_ned[2]) * 1000)
    assert (m.vx, m.vy, m.vz) == tuple(round(c * 100) for c in vel_ned)
    assert m.hdg == round(math.degrees(yaw) % 360.0 * 100) % 36000
    m = _values(v, "ATTITUDE_TARGET")
    thrust = float(v.command[0])
    assert m.thrust == pytest.approx(max(0.0, min(1.0, thrust / v.plant.thrust_max_n)), abs=EXACT)
    aref = v.active_aref
    if aref is None:  # the body's thrust axis along the reference acceleration plus gravity, at the reference yaw
        ref = v.ref
        up = np.array([ref[6], ref[7], ref[8] + GRAVITY_M_S2])
        assert close(-_rotmat(m.q)[:, 2], frames.enu_to_ned(up / np.linalg.norm(up)))
        assert frames.euler_zxy_from_quat_ned_frd(*m.q)[2] == pytest.approx(float(ref[15]), abs=1e-9)
        assert m.type_mask == 0 and close([m.body_roll_rate, m.body_pitch_rate, m.body_yaw_rate],
                                          [0.0, 0.0, -ref[16]])
    else:
        from sitl.rotation import euler_zxy_to_quat

        assert close(m.q, frames.quat_enu_flu_to_ned_frd(np.array(euler_zxy_to_quat(*aref[0:3]))))
        assert m.type_mask == (compiled.ATTITUDE_IGNORE if aref[13] > 0.5 else 0)
        assert close([m.body_roll_rate, m.body_pitch_rate, m.body_yaw_rate], frames.flu_to_frd(aref[9:12]))
    m = _values(v, "POSITION_TARGET_LOCAL_NED")
    ref = v.ref
    assert close([m.x, m.y, m.z, m.vx, m.vy, m.vz, m.afx, m.afy, m.afz],
                 np.concatenate([frames.enu_to_ned(ref[i:i + 3]) for i in (0, 3, 6)]))
    assert close([m.yaw, m.yaw_rate], [frames.yaw_enu_to_ned(float(ref[15])), -ref[16]])
    assert (m.type_mask, m.coordinate_frame) == (0, compiled.FRAME_LOCAL_NED)
    m = _values(v, "ACTUATOR_CONTROL_TARGET")
    assert m.time_usec == now_us
    assert close(m.controls, [*frames.flu_to_frd(v.command[1:4]), thrust, 0.0, 0.0, 0.0, 0.0])
    m = _values(v, "ODOMETRY")
    assert close([m.x, m.y, m.z], pos_ned) and close(m.q, q) and close([m.rollspeed, m.pitchspeed, m.yawspeed],
                                                                       rates)
    assert close([m.vx, m.vy, m.vz], r_body_ned @ vel_ned)
    assert math.isnan(m.pose_covariance[0]) and math.isnan(m.velocity_covariance[0])
    assert (m.frame_id, m.child_frame_id, m.quality) == (compiled.FRAME_LOCAL_NED, compiled.FRAME_BODY_FRD, 100)
    m = _values(v, "HIGHRES_IMU")
    readings = v.sensor_readings
    if readings is None:  # the seed vehicle: derived from the state
        alt = PROJECTION.to_global_int(*pos_ned)[2] / 1000.0
        assert close([m.xgyro, m.ygyro, m.zgyro], rates)
        assert close([m.xmag, m.ymag, m.zmag], r_body_ned @ np.array(compiled.MAG_NED_GAUSS))
        assert close([m.abs_pressure, m.pressure_alt], [compiled.pressure_hpa(alt), alt])
        up = compiled.specific_force_up_m_s2(thrust, v.plant.mass_kg, v.plant.hover_thrust_n, v.on_ground)
        assert close([m.xacc, m.yacc, m.zacc], [0.0, 0.0, -up])
        assert m.fields_updated == compiled.HIGHRES_IMU_ALL
    else:
        suite, out = readings
        updated = compiled.HIGHRES_IMU_TEMPERATURE
        if suite.imu is not None:
            assert close([m.xacc, m.yacc, m.zacc], frames.flu_to_frd(out[OUT_IMU + IO_ACCEL:OUT_IMU + IO_ACCEL + 3]))
            assert close([m.xgyro, m.ygyro, m.zgyro], frames.flu_to_frd(out[OUT_IMU + IO_GYRO:OUT_IMU + IO_GYRO + 3]))
            updated |= compiled.HIGHRES_IMU_ACCEL | compiled.HIGHRES_IMU_GYRO
        if suite.mag is not None:
            assert close([m.xmag, m.ymag, m.zmag], frames.flu_to_frd(out[OUT_MAG + MO_FIELD:OUT_MAG + MO_FIELD + 3]))
            updated |= compiled.HIGHRES_IMU_MAG
        else:
            assert (m.xmag, m.ymag, m.zmag) == (0.0, 0.0, 0.0)
        if suite.baro is not None:
            alt = PROJECTION.home[2] + float(out[OUT_BARO + BO_ALT_M])
            assert close([m.abs_pressure, m.pressure_alt], [compiled.pressure_hpa(alt), alt])
            updated |= compiled.HIGHRES_IMU_PRESSURE
        assert m.fields_updated == updated
    assert m.temperature == compiled.SENSOR_TEMPERATURE_C and m.time_usec == now_us


def _rotmat(q) -> np.ndarray:
    """Rotation matrix of a (w, x, y, z) quaternion (body to NED)."""
    w, x, y, z = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


@pytest.mark.parametrize("profile, gains", [("seed", "tuned"), ("lab", "robust"), ("field", "robust")])
def test_fills_are_the_definitions_of_their_fields(profile, gains):
    """GIVEN a vehicle of the profile standing, climbing, in Position mode (sticks centred), and on OFFBOARD
    attitude and body-rate setpoints
    WHEN every compiled stream is filled along the way
    THEN each field is its definition: the estimate in NED / FRD, the projection's integers, the reference, the
    setpoint, the commanded wrench, the sensor readings (or, on the seed vehicle, what they derive from)."""
    v = Vehicle(ParamStore(gains), profile=profile, seed=4)
    checked = 0
    for _ in range(20):
        v.step(10)
        _check_definitions(v)
        checked += 1
    while v.arm() is not None:
        assert v.now_s < 30.0
        v.step(10)
    assert v.set_mode("AUTO.TAKEOFF") is None
    for tick in range(300):
        v.step(10)
        if tick % 7 == 0:
            _check_definitions(v)
            checked += 1
    here = np.array(v.position_m, dtype=float)
    v.offboard.accept(OffboardSetpoint(here, None, None, 0.0, None, received_s=v.now_s, valid_from_s=v.now_s))
    assert v.set_mode("OFFBOARD") is None
    for rate_only in (False, True):
        thrust_n = v.thrust_n_from_normalised(v.param("MPC_THR_HOVER"))
        v.offboard.accept(AttitudeSetpoint((0.05, -0.03, 0.4), (0.0, 0.0, 0.0), (0.02, -0.01, 0.1), thrust_n,
                                           rate_only, v.now_s))
        for _ in range(30):
            v.step(10)
            assert v.active_aref is not None
            _check_definitions(v)
            checked += 1
    assert checked >= 100


def _sink() -> tuple[socket.socket, int]:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
    sock.bind(("127.0.0.1", 0))
    sock.setblocking(False)
    return sock, sock.getsockname()[1]


def _drain(sock: socket.socket) -> list[bytes]:
    out = []
    while True:
        try:
            out.append(sock.recv(65535))
        except BlockingIOError:
            return out


def test_a_signing_link_sends_the_values_an_unsigned_link_frames():
    """GIVEN one field vehicle served by two servers, one unsigned and one signing every frame
    WHEN both send their telemetry after each of 100 I/O ticks (the onboard profile: ~380 compiled messages)
    THEN the signed frames (pymavlink's, from the compiled values) verify with the key and carry, message by
    message, the same fields as the unsigned ones (framed by the compiled encoder)."""
    key = bytes(range(32))
    v = Vehicle(ParamStore("robust"), profile="field", seed=2)
    sinks = [_sink(), _sink()]
    servers = []
    for (_sock, port), signing_key in zip(sinks, (None, key), strict=True):
        link = UdpLink(f"udpout:127.0.0.1:{port}", D, 1, 1, "onboard")
        servers.append(MavlinkServer(v, ParamStore("robust"), [link], PROJECTION, signing_key=signing_key))
    plain = D.MAVLink(None)
    signed = D.MAVLink(None)
    signed.signing.secret_key = key
    signed.signing.allow_unsigned_callback = lambda *_: False
    got: list[dict] = [{}, {}]
    try:
        for tick in range(100):
            v.step(10)
            for server in servers:
                server.io(True)
            for i, (sock, _port) in enumerate(sinks):
                parser = plain if i == 0 else signed
                for data in _drain(sock):
                    for msg in parser.parse_buffer(data) or []:
                        if msg.get_type() in compiled.KINDS:
                            if i == 1:
                                assert msg._signed, msg.get_type()
                            got[i][(tick, msg.get_type())] = msg.to_dict()
    finally:
        for server in servers:
            for ls in server.links:
                ls.link.close()
        for sock, _port in sinks:
            sock.close()
    assert len(got[0]) > 350 and got[0].keys() == got[1].keys()
    for key_ in got[0]:
        a, b = got[0][key_], got[1][key_]
        assert a.keys() == b.keys()
        for field in a:
            if field != "mavpackettype":
                assert np.array_equal(np.asarray(a[field], float), np.asarray(b[field], float), equal_nan=True), (
                    key_, field)


def test_regression_compiled_frames_share_datagrams_as_send_all_does():
    """GIVEN two links to two sockets, one queueing pymavlink-packed messages with send_all and one the same frames
    packed by the compiled encoder with send_frames, each with nearly a full datagram queued before
    WHEN both flush
    THEN the datagrams are the same bytes: frames split where send_all splits them (MAX_SEND_DATAGRAM)."""
    v = Vehicle(ParamStore("tuned"))
    v.step(10)
    sinks = [_sink(), _sink()]
    links = [UdpLink(f"udpout:127.0.0.1:{port}", D, 1, 1, "onboard") for _sock, port in sinks]
    layout = compiled.layouts(D)
    f32, f64 = np.zeros(1, np.float32), np.zeros(1)
    try:
        for filler in (0, MAX_SEND_DATAGRAM - 300, MAX_SEND_DATAGRAM - 40):
            msgs, ends = [], []
            out = np.zeros(compiled.OUT_BYTES, np.uint8)
            for lk in links:
                lk._broadcast += b"\x01" * filler
            links[1].mav.seq = links[0].mav.seq
            for name, k in compiled.KIND_OF.items():
                values = compiled.fill_one(k, v, PROJECTION)
                msg = streams_for("onboard")[name].blank(links[0].mav)
                set_values(msg, values)
                msgs.append(msg)
            seq = links[1].mav.seq
            end = 0
            for k in compiled.KIND_OF.values():
                end = compiled.encode(layout[k], compiled.fill_one(k, v, PROJECTION), seq, 1, 1, out, end, f32, f64)
                seq = (seq + 1) & 0xFF
                ends.append(end)
            frames_ = out[:end].tobytes()
            links[0].send_all(msgs)
            links[1].send_frames(frames_, ends)
            links[1].mav.seq = seq
            for lk in links:
                lk.flush()
            first, second = _drain(sinks[0][0]), _drain(sinks[1][0])
            assert first == second and len(first) >= 1
            assert all(len(d) <= MAX_SEND_DATAGRAM for d in first)
            assert links[0].stats.sent == links[1].stats.sent
    finally:
        for lk in links:
            lk.close()
        for sock, _port in sinks:
            sock.close()
