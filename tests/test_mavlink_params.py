"""Loopback protocol tests against a real `flightstack run`: the parameter protocol.

PARAM_REQUEST_LIST, PARAM_REQUEST_READ by name and by index, PARAM_SET with its PARAM_VALUE echo, PX4's
INT32-bit-for-bit-in-a-float encoding, refusals (out of range, NaN, wrong type) that echo the old value,
and CTRL_TYPE switched in flight without a jump in the inner loop's commands. One vehicle serves the
protocol tests (each puts back what it changes); the in-flight switch has its own.
"""

from __future__ import annotations

import math

import pytest
from support.mavclient import (
    HOME,
    PARAM_INT32,
    PARAM_REAL32,
    MavClient,
    int32_to_wire,
    mavlink,
    running_vehicle,
    takeoff,
    vehicle_and_client,
    wire_to_int32,
)

pytestmark = pytest.mark.timeout(60)

#: Parameters MAVSDK / QGroundControl rely on, with PX4's types and defaults.
EXPECTED = {
    "MIS_TAKEOFF_ALT": (PARAM_REAL32, 2.5), "RTL_RETURN_ALT": (PARAM_REAL32, 60.0),
    "MPC_XY_CRUISE": (PARAM_REAL32, 5.0), "COM_OF_LOSS_T": (PARAM_REAL32, 1.0),
    "COM_DISARM_LAND": (PARAM_REAL32, 2.0), "COM_OBL_RC_ACT": (PARAM_INT32, 0), "SYS_AUTOSTART": (PARAM_INT32, 10016),
    "CTRL_TYPE": (PARAM_INT32, 0),
}


def value_of(msg) -> float | int:
    """The value a PARAM_VALUE carries, decoded by its type."""
    return wire_to_int32(msg.param_value) if msg.param_type == PARAM_INT32 else msg.param_value


@pytest.fixture(scope="module")
def gcs():
    with running_vehicle(speedup=10) as (_proc, port):
        client = MavClient(port)
        client.connect()
        yield client
        client.close()


@pytest.fixture(scope="module")
def param_list(gcs):
    """Every PARAM_VALUE of one PARAM_REQUEST_LIST, by index."""
    gcs.drain()
    gcs.mav.param_request_list_send(1, 1)
    by_index: dict[int, object] = {}
    count = None
    for msg in gcs.messages(30.0):  # a hang guard: the loop ends at the last PARAM_VALUE
        if msg.get_type() != "PARAM_VALUE" or msg.param_id == "_HASH_CHECK":  # PX4's hash is no parameter
            continue
        count = msg.param_count if count is None else count
        assert msg.param_count == count, "param_count changed during the list"
        by_index.setdefault(msg.param_index, msg)
        if len(by_index) >= count:
            break
    return count, by_index


def test_param_request_list_is_complete(param_list):
    """PARAM_REQUEST_LIST brings param_count PARAM_VALUEs (read for at most 30 s wall, a hang guard), every
    index 0..count-1 exactly once, with distinct names, including the PX4 parameters clients need with PX4's
    types and defaults (INT32 decoded bit for bit) and a non-zero SYS_AUTOSTART (QGroundControl insists)."""
    count, by_index = param_list
    assert count and count > 20, count
    assert sorted(by_index) == list(range(count)), f"missing indices {set(range(count)) - set(by_index)}"
    names = [m.param_id for m in by_index.values()]
    assert len(set(names)) == count, "duplicate names"
    by_name = {m.param_id: m for m in by_index.values()}
    for name, (ptype, default) in EXPECTED.items():
        assert name in by_name, f"{name} missing"
        msg = by_name[name]
        assert msg.param_type == ptype, f"{name} has type {msg.param_type}, PX4's is {ptype}"
        assert value_of(msg) == pytest.approx(default), f"{name} = {value_of(msg)}"


def test_read_by_name_and_by_index_agree(gcs, param_list):
    """PARAM_REQUEST_READ by name answers the name's index, value and type, and reading that index
    answers the same name and value (also for a 16-character name, which has no NUL terminator)."""
    _count, by_index = param_list
    index_of = {m.param_id: i for i, m in by_index.items()}
    for name in ("MIS_TAKEOFF_ALT", "SYS_AUTOSTART", "COM_DISARM_PRFLT", "CTRL_TYPE"):
        by_name = gcs.param_read(name)
        assert by_name.param_index == index_of[name]
        by_idx = gcs.param_read(index=by_name.param_index)
        assert by_idx.param_id == name
        assert (by_idx.param_type, by_idx.param_value) == (by_name.param_type, by_name.param_value) or (
            math.isnan(by_idx.param_value) and math.isnan(by_name.param_value))


def test_int32_travels_bit_for_bit(gcs):
    """An INT32 parameter's float field holds the int's four bytes (PX4's encoding): SYS_AUTOSTART 10016 reads
    back as the float whose bits are 10016 (a denormal), not as 10016.0."""
    msg = gcs.param_read("SYS_AUTOSTART")
    assert msg.param_type == PARAM_INT32
    assert wire_to_int32(msg.param_value) == 10016
    assert msg.param_value != 10016.0


def test_set_real32_is_echoed_and_kept(gcs):
    """PARAM_SET MIS_TAKEOFF_ALT 5.5 (REAL32) is echoed as a PARAM_VALUE with 5.5 and REAL32, and a later
    read returns 5.5."""
    try:
        echo = gcs.param_set("MIS_TAKEOFF_ALT", 5.5, PARAM_REAL32)
        assert (echo.param_type, echo.param_value) == (PARAM_REAL32, 5.5)
        assert gcs.param_read("MIS_TAKEOFF_ALT").param_value == 5.5
    finally:
        gcs.param_set("MIS_TAKEOFF_ALT", 2.5, PARAM_REAL32)


def test_set_int32_is_echoed_and_kept(gcs):
    """PARAM_SET COM_OBL_RC_ACT 5 sent bit for bit (INT32) is echoed bit for bit with INT32, and a later read
    returns 5."""
    try:
        echo = gcs.param_set("COM_OBL_RC_ACT", int32_to_wire(5), PARAM_INT32)
        assert echo.param_type == PARAM_INT32 and wire_to_int32(echo.param_value) == 5
        assert wire_to_int32(gcs.param_read("COM_OBL_RC_ACT").param_value) == 5
    finally:
        gcs.param_set("COM_OBL_RC_ACT", int32_to_wire(0), PARAM_INT32)


def test_set_echo_reaches_other_clients(gcs):
    """The PARAM_VALUE echo of a set goes to every client (PX4 broadcasts it), not only to the setter: a second
    GCS (sysid 245) sees MPC_XY_CRUISE 7.0 when the first sets it."""
    other = MavClient(gcs.addr[1], source_system=245, source_component=190)
    try:
        other.connect()
        other.drain()
        gcs.param_set("MPC_XY_CRUISE", 7.0, PARAM_REAL32)
        seen = other.wait(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == "MPC_XY_CRUISE", 3.0)
        assert seen.param_value == 7.0
    finally:
        other.close()
        gcs.param_set("MPC_XY_CRUISE", 5.0, PARAM_REAL32)


@pytest.mark.parametrize("name, wire, ptype", [
    ("MIS_TAKEOFF_ALT", 1000.0, PARAM_REAL32),  # above its maximum (80 m)
    ("MIS_TAKEOFF_ALT", -1.0, PARAM_REAL32),  # below its minimum
    ("MIS_TAKEOFF_ALT", math.nan, PARAM_REAL32),
    ("MIS_TAKEOFF_ALT", math.inf, PARAM_REAL32),
    ("MIS_TAKEOFF_ALT", int32_to_wire(3), PARAM_INT32),  # wrong type
    ("CTRL_TYPE", int32_to_wire(3), PARAM_INT32),  # only 0..2 exist
    ("CTRL_TYPE", int32_to_wire(-1), PARAM_INT32),
    ("CTRL_TYPE", 1.0, PARAM_REAL32),  # wrong type
    ("SYS_AUTOSTART", int32_to_wire(5), mavlink.MAV_PARAM_TYPE_UINT8),  # wrong type
], ids=["too-big", "too-small", "nan", "inf", "real-as-int", "ctrl-3", "ctrl-minus-1", "int-as-real", "uint8"])
def test_refused_set_echoes_the_old_value(gcs, name, wire, ptype):
    """A refused PARAM_SET (out of range, NaN/inf, or a type other than the parameter's) is answered with a
    PARAM_VALUE carrying the old value and the parameter's own type, and the value does not change."""
    before = gcs.param_read(name)
    echo = gcs.param_set(name, wire, ptype)
    assert echo.param_type == before.param_type, f"echo type {echo.param_type}, declared {before.param_type}"
    assert value_of(echo) == value_of(before), f"echo {value_of(echo)}, before {value_of(before)}"
    assert value_of(gcs.param_read(name)) == value_of(before)


def test_read_of_an_unknown_name_or_index_changes_nothing(gcs, param_list):
    """PARAM_REQUEST_READ of an unknown name or an index past the end gets no PARAM_VALUE with a made-up name
    or index (PX4 stays silent), and the vehicle still answers the next good read."""
    count, _ = param_list
    gcs.drain()
    gcs.mav.param_request_read_send(1, 1, b"NO_SUCH_PARAM", -1)
    gcs.mav.param_request_read_send(1, 1, b"", count + 5)
    for msg in gcs.messages(0.5):
        if msg.get_type() == "PARAM_VALUE":
            assert msg.param_id != "NO_SUCH_PARAM" and msg.param_index < count, msg
    assert gcs.param_read("MIS_TAKEOFF_ALT").param_value == 2.5


def test_ctrl_type_switch_in_flight_does_not_jump_the_commands():
    """CTRL_TYPE (INT32 0..2) switched pd -> smc -> bsc -> pd while flying to a point 60 m north: each set is
    echoed with the new value, and the inner loop's outputs (ACTUATOR_CONTROL_TARGET, 50 Hz, recorded without
    a gap across the switch) do not jump: in the 1 s after the switch no sample-to-sample change of thrust or
    of a torque exceeds 3x the largest change of the 0.6 s before it plus a floor (20 mN, 0.15 mN m; an
    instant switch without crossfade steps the roll torque by 0.2-1 mN m here). The vehicle stays on its
    path (altitude and east within 0.3 m)."""
    with vehicle_and_client(speedup=10) as (_proc, c):
        takeoff(c)
        lat = round((HOME[0] + 60.0 / 111_195.0) * 1e7)
        c.command_int(mavlink.MAV_CMD_DO_REPOSITION, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, -1, 1, 0, math.nan,
                      lat, round(HOME[1] * 1e7), 2.5)
        assert c.ack(mavlink.MAV_CMD_DO_REPOSITION).result == mavlink.MAV_RESULT_ACCEPTED
        c.wait_sim(1.0)
        for target in (1, 2, 0):
            state = {"start": None, "sent": False}

            def switch_after_0_6_s(cl, state=state, target=target):
                if cl.sim_ms is None or state["sent"]:
                    return
                state["start"] = cl.sim_ms if state["start"] is None else state["start"]
                if cl.sim_ms - state["start"] >= 600:
                    cl.mav.param_set_send(1, 1, b"CTRL_TYPE", int32_to_wire(target), PARAM_INT32)
                    state["sent"] = True

            # recorded until 1 s of sim time after the echo (not over a fixed window: when the PARAM_SET reaches
            # the vehicle depends on how fast this process reads, i.e. on the wall clock)
            got = {"ACTUATOR_CONTROL_TARGET": [], "LOCAL_POSITION_NED": [], "PARAM_VALUE": []}
            echo = None
            c.drain()
            c.hooks.append(switch_after_0_6_s)
            try:
                for msg in c.messages(30.0):  # a hang guard; the loop ends in sim time
                    if msg.sim_ms is None:
                        continue
                    if msg.get_type() in got:
                        got[msg.get_type()].append(msg)
                    if echo is None and msg.get_type() == "PARAM_VALUE" and msg.param_id == "CTRL_TYPE":
                        echo = msg
                    if echo is not None and msg.sim_ms >= echo.sim_ms + 1000:
                        break
                else:
                    raise AssertionError(f"no PARAM_VALUE echo of CTRL_TYPE, or not 1 s of sim time after it: {echo}")
            finally:
                c.hooks.remove(switch_after_0_6_s)
            assert echo.param_type == PARAM_INT32 and wire_to_int32(echo.param_value) == target
            switched_ms = echo.sim_ms
            act = got["ACTUATOR_CONTROL_TARGET"]
            pre = [m.controls[:4] for m in act if m.time_usec // 1000 < switched_ms - 20]
            post = [m.controls[:4] for m in act if switched_ms - 20 <= m.time_usec // 1000 < switched_ms + 1000]
            assert len(pre) > 20 and len(post) > 40, (len(pre), len(post))
            for axis, floor in ((0, 1.5e-4), (1, 1.5e-4), (2, 1.5e-4), (3, 0.02)):
                pre_step = max(abs(b[axis] - a[axis]) for a, b in zip(pre, pre[1:], strict=False))
                post_step = max(abs(b[axis] - a[axis]) for a, b in zip(post, post[1:], strict=False))
                assert post_step <= 3 * pre_step + floor, (
                    f"switch to CTRL_TYPE {target}: control {axis} stepped {post_step:.5f} "
                    f"(before the switch at most {pre_step:.5f})")
            for p in got["LOCAL_POSITION_NED"]:
                assert abs(p.z + 2.5) < 0.3 and abs(p.y) < 0.3, p
