"""The mission protocol over loopback UDP: pymavlink against a real `flightstack run` process, one test per rule.

The tests share one vehicle on the ground (SPEEDUP; its protocol timeouts are scaled by the speedup, so they
are the peer's wall time) and one GCS client (255, 190). Each test first uploads its own "previous" plan, so it
depends on no other test. MISSION_ACK.opaque_id, MISSION_COUNT.opaque_id and MISSION_CURRENT's mission_state
and plan ids are read with the project's generated dialect (`mission_gcs.ext`), since pymavlink 2.4.50's
`common` lacks those extension fields. Every test is written GIVEN / WHEN / THEN.
"""

from __future__ import annotations

import math

import pytest

from flightstack.mission.protocol import ITEM_TIMEOUT_S, MAX_RETRIES
from tests.support.mavclient import GCS_COMPID, GCS_SYSID, MavClient, mavlink, running_vehicle
from tests.support.mission_gcs import (
    ACCEPTED,
    ALL,
    CANCELLED,
    DENIED,
    DO_CHANGE_SPEED,
    ERROR,
    FENCE,
    FENCE_CIRCLE_EXCLUSION,
    FENCE_POLYGON_INCLUSION,
    FRAME_GLOBAL_RELATIVE_ALT,
    FRAME_GLOBAL_RELATIVE_ALT_INT,
    FRAME_MISSION,
    INVALID_PARAM5_X,
    INVALID_PARAM7,
    INVALID_SEQUENCE,
    MISSION,
    NAV_LAND,
    NAV_LOITER_TIME,
    NAV_TAKEOFF,
    NAV_WAYPOINT,
    NO_SPACE,
    RALLY,
    RALLY_POINT,
    STATE_NO_MISSION,
    STATE_NOT_STARTED,
    UNSUPPORTED,
    MissionGcs,
    WireItem,
    f32,
    keys,
    received_key,
    waypoint,
)

pytestmark = pytest.mark.timeout(60)

SPEEDUP = 10.0
#: Sim seconds of one re-request timeout at SPEEDUP (the vehicle scales peer wall time by the speedup).
TIMEOUT_SIM_S = ITEM_TIMEOUT_S * SPEEDUP


@pytest.fixture(scope="module")
def vehicle_port():
    with running_vehicle("--duration", "3000", speedup=SPEEDUP) as (_proc, port):
        yield port


@pytest.fixture(scope="module")
def client(vehicle_port):
    c = MavClient(vehicle_port)
    c.connect()
    yield c
    c.close()


@pytest.fixture
def gcs(client):
    return MissionGcs(client)


def previous_plan(gcs: MissionGcs, n: int = 5, alt: float = 7.0) -> tuple[list[WireItem], int]:
    """Upload a small known mission ("the previous mission"); (items, its mission id)."""
    items = [waypoint(1.0 + k, -2.0 * k, alt, yaw_deg=10.0 * k) for k in range(n)]
    up = gcs.upload(items)
    assert up.ack.type == ACCEPTED, up.ack
    return items, up.ack.opaque_id


def assert_still(gcs: MissionGcs, items: list[WireItem], mission_id: int) -> None:
    """The vehicle still holds `items` (downloaded and compared) under `mission_id` (MISSION_COUNT and
    MISSION_CURRENT)."""
    count, got = gcs.download()
    assert [received_key(m) for m in got] == keys(items), "the previous mission changed"
    assert count.opaque_id == mission_id, f"MISSION_COUNT.opaque_id {count.opaque_id} != {mission_id}"
    current = gcs.mission_current()
    assert current.mission_id == mission_id, f"MISSION_CURRENT.mission_id {current.mission_id} != {mission_id}"


def big_mission(n: int) -> list[WireItem]:
    """n items using every field: a takeoff, waypoints (global and local NED), loiters, speed changes, a land."""
    out = [waypoint(0.0, 0.0, 3.0, command=NAV_TAKEOFF)]
    for k in range(1, n - 1):
        north, east = 0.37 * k, 25.0 * math.sin(k / 7.0)
        if k % 50 == 0:
            out.append(WireItem(FRAME_MISSION, DO_CHANGE_SPEED, 1.0, 0.5 + (k % 7), -1.0, 0.0, 0, 0, 0.0))
        elif k % 17 == 0:
            out.append(WireItem(1, NAV_WAYPOINT, 0.0, 0.3, 0.0, math.nan, round(north * 1e4), round(east * 1e4),
                                -4.0 - k / 100))  # MAV_FRAME_LOCAL_NED: x, y in m * 1e4, z down
        elif k % 11 == 0:
            item = waypoint(north, east, 2.0 + k / 50, hold_s=0.5 + k % 3, yaw_deg=float(k % 360),
                            command=NAV_LOITER_TIME)
            out.append(item)
        else:
            item = waypoint(north, east, 2.0 + k / 50, yaw_deg=math.nan if k % 2 else float(k % 360) - 180.0)
            out.append(WireItem(item.frame, item.command, f32(k / 1000), f32(0.1 * (k % 5)), 0.0, item.param4,
                                item.x, item.y, f32(item.z), autocontinue=k % 3 != 0))
    out.append(waypoint(5.0, 5.0, 0.0, command=NAV_LAND))
    return out


# ---------------------------------------------------------------------------------------------------------------


def test_500_item_mission_uploads_and_downloads_identical(gcs, client):
    """GIVEN a vehicle and a 500-item mission using every field (commands 16/19/21/22/178, global and local
    frames, NaN and set params, autocontinue 0 and 1)
    WHEN it is uploaded in lock step (MISSION_COUNT, MISSION_REQUEST_INT, MISSION_ITEM_INT ...) and downloaded
    THEN each item was requested once, in order, with MISSION_REQUEST_INT addressed to us; the MISSION_ACK is
    ACCEPTED with a non-zero opaque_id; the download returns 500 items identical field by field, item 0 marked
    current; MISSION_COUNT.opaque_id and MISSION_CURRENT.mission_id equal the ACK's opaque_id."""
    items = big_mission(500)
    up = gcs.upload(items)
    assert up.ack.type == ACCEPTED, up.ack
    assert (up.ack.target_system, up.ack.target_component) == (GCS_SYSID, GCS_COMPID)
    assert up.requests == [("MISSION_REQUEST_INT", k) for k in range(500)]
    assert up.ack.opaque_id != 0
    count, got = gcs.download()
    assert count.count == 500 and count.opaque_id == up.ack.opaque_id
    assert [m.seq for m in got] == list(range(500))
    assert [received_key(m) for m in got] == keys(items)
    assert [m.current for m in got] == [1] + [0] * 499
    assert {m.mission_type for m in got} == {MISSION}
    current = gcs.mission_current()
    assert current.mission_id == up.ack.opaque_id and current.total == 500
    assert current.mission_state == STATE_NOT_STARTED


def test_interrupted_upload_is_re_requested_then_fails_and_keeps_the_previous_mission(gcs, client):
    """GIVEN an accepted 5-item mission
    WHEN a 20-item upload stops being answered after item 9
    THEN the vehicle re-requests item 10 every ~ITEM_TIMEOUT_S of peer time, MAX_RETRIES times, then ends the
    upload with MISSION_ACK ERROR; the previous mission (download) and its id are unchanged."""
    old, old_id = previous_plan(gcs)
    new = [waypoint(k, k, 4.0) for k in range(20)]
    client.drain()
    # a time stamp before the upload: a vehicle behind the wall clock answers the lock-step burst before it steps
    # (app.ANSWER_FIRST_WALL_S), so no time-stamped telemetry need come between the drain and request 10 (the
    # gaps below then met a None: a fresh-clone run on a loaded machine)
    client.wait_sim(0.0)
    gcs.send_count(len(new))
    first = gcs.answer(new, stop_after=10)
    assert [s for _, s in first.requests] == list(range(10))
    requests = []
    for _ in range(MAX_RETRIES + 5):
        msg = gcs.wait_request_or_ack(timeout_s=2.0 + 2 * ITEM_TIMEOUT_S)
        if msg.get_type() == "MISSION_ACK":
            break
        requests.append(msg)
    else:
        raise AssertionError("the vehicle kept re-requesting")
    assert msg.type == ERROR, f"interrupted upload ended with {msg.type}"
    assert [r.seq for r in requests] == [10] * (MAX_RETRIES + 1), "item 10 asked once plus MAX_RETRIES times"
    gaps = [b.sim_ms - a.sim_ms for a, b in zip(requests, requests[1:], strict=False)]
    gaps.append(msg.sim_ms - requests[-1].sim_ms)
    assert all(0.9 * TIMEOUT_SIM_S * 1000 <= g <= 2.0 * TIMEOUT_SIM_S * 1000 for g in gaps), \
        f"re-request intervals {gaps} ms sim, expected ~{TIMEOUT_SIM_S * 1000:.0f}"
    assert_still(gcs, old, old_id)


def test_cancelled_upload_stops_and_keeps_the_previous_mission(gcs, client):
    """GIVEN an accepted 5-item mission
    WHEN a 20-item upload is cancelled by the client (MISSION_ACK OPERATION_CANCELLED) after item 9
    THEN the vehicle asks for nothing more (over MAX_RETRIES + 2 timeouts) and the previous mission stays."""
    old, old_id = previous_plan(gcs)
    new = [waypoint(k, k, 4.0) for k in range(20)]
    client.drain()
    gcs.send_count(len(new))
    gcs.answer(new, stop_after=10)
    req = gcs.wait_request_or_ack()
    assert req.get_type() == "MISSION_REQUEST_INT" and req.seq == 10
    gcs.send_ack(CANCELLED)
    after = client.collect(["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"],
                           (MAX_RETRIES + 2) * TIMEOUT_SIM_S, drain=False, head=True)
    assert not any(after.values()), f"vehicle went on after the cancel: {after}"
    assert_still(gcs, old, old_id)


def test_too_large_upload_is_no_space_and_keeps_the_previous_mission(gcs, client):
    """GIVEN an accepted 5-item mission
    WHEN MISSION_COUNT 2001 (over the 2000 items the vehicle stores) is sent, then MISSION_COUNT 2000
    THEN 2001 is refused at once with MISSION_ACK NO_SPACE (no item requested), 2000 is started (item 0 is
    requested; the client then cancels), and the previous mission stays."""
    old, old_id = previous_plan(gcs)
    client.drain()
    gcs.send_count(2001)
    ack = gcs.wait_request_or_ack()
    assert ack.get_type() == "MISSION_ACK" and ack.type == NO_SPACE, ack
    gcs.send_count(2000)
    req = gcs.wait_request_or_ack()
    assert req.get_type() == "MISSION_REQUEST_INT" and req.seq == 0, req
    gcs.send_ack(CANCELLED)
    assert_still(gcs, old, old_id)


def test_out_of_order_and_duplicate_items_are_dropped_and_the_expected_one_requested(gcs, client):
    """GIVEN an upload of 6 items in progress
    WHEN the client answers the request for item 2 with item 4, then sends item 2 twice, then goes on normally
    THEN item 4 is dropped and item 2 requested again at once, the duplicate item 2 is dropped silently (no
    error, no extra request), the upload is ACCEPTED and the vehicle holds exactly the 6 intended items."""
    items = [waypoint(2.0 * k, 1.0, 3.0 + k) for k in range(6)]
    client.drain()
    gcs.send_count(len(items))
    seen = []
    for _ in range(40):
        msg = gcs.wait_request_or_ack()
        if msg.get_type() == "MISSION_ACK":
            break
        seen.append(msg.seq)
        if msg.seq == 2 and seen.count(2) == 1:
            gcs.send_item(4, items[4])  # out of order
        elif msg.seq == 2:
            gcs.send_item(2, items[2])
            gcs.send_item(2, items[2])  # duplicate
        else:
            gcs.send_item(msg.seq, items[msg.seq])
    else:
        raise AssertionError("upload did not end")
    assert msg.type == ACCEPTED, msg
    assert seen == [0, 1, 2, 2, 3, 4, 5], f"requests {seen}"
    assert gcs.keys() == keys(items)


def test_out_of_order_and_duplicate_download_requests_are_served(gcs, client):
    """GIVEN an accepted 6-item mission
    WHEN the client asks for items 4, 1, 4, 0, 5 (out of order, one twice), then for item 6 (one past the end)
    THEN each request gets the item with that seq and the same content each time, item 6 gets MISSION_ACK
    INVALID_SEQUENCE, and the mission is unchanged."""
    items, mission_id = previous_plan(gcs, n=6)
    count = gcs.request_list()
    assert count.count == 6
    for seq in (4, 1, 4, 0, 5):
        got = gcs.request(seq)
        assert got.get_type() == "MISSION_ITEM_INT" and got.seq == seq
        assert received_key(got) == items[seq].key()
    refused = gcs.request(6)
    assert refused.get_type() == "MISSION_ACK" and refused.type == INVALID_SEQUENCE, refused
    assert_still(gcs, items, mission_id)


def test_repeated_final_item_is_acked_again(gcs, client):
    """GIVEN an upload just ACCEPTED
    WHEN the client sends the final item again (as a client does that lost the MISSION_ACK)
    THEN the vehicle answers with MISSION_ACK ACCEPTED again, with the same opaque_id, and the mission (download)
    and its id are unchanged."""
    items, mission_id = previous_plan(gcs, n=4)
    client.drain()
    gcs.send_item(3, items[3])
    again = gcs.wait_ack()
    assert again.type == ACCEPTED and again.opaque_id == mission_id, again
    assert (again.target_system, again.target_component) == (GCS_SYSID, GCS_COMPID)
    assert_still(gcs, items, mission_id)


def test_a_float_client_is_served_in_both_directions(gcs, client):
    """GIVEN a client speaking the float protocol (MISSION_ITEM in degrees, MISSION_REQUEST)
    WHEN it uploads 4 items with MISSION_ITEM (frame GLOBAL_RELATIVE_ALT) and downloads with MISSION_REQUEST
    THEN the vehicle asks item 0 with MISSION_REQUEST_INT and, once the client answered with a MISSION_ITEM, the
    rest with MISSION_REQUEST; the upload is ACCEPTED; the float download returns MISSION_ITEMs in frame
    GLOBAL_RELATIVE_ALT with the very float32 lat/lon/alt sent, and an INT download the same position in degE7;
    a mission uploaded with MISSION_ITEM_INT is served to MISSION_REQUEST in degrees as well."""
    items = [waypoint(3.0 * k, -1.5 * k, 2.5 + k, yaw_deg=45.0) for k in range(4)]
    up = gcs.upload(items, as_float=True)
    assert up.ack.type == ACCEPTED, up.ack
    assert [k for k, _ in up.requests] == ["MISSION_REQUEST_INT"] + ["MISSION_REQUEST"] * 3
    count = gcs.request_list()
    assert count.count == 4
    for seq, it in enumerate(items):
        got = gcs.request(seq, use_int=False)
        assert got.get_type() == "MISSION_ITEM" and got.frame == FRAME_GLOBAL_RELATIVE_ALT
        assert (got.x, got.y, got.z) == (f32(it.x / 1e7), f32(it.y / 1e7), f32(it.z))
        assert (got.command, got.param1, got.param4) == (NAV_WAYPOINT, 0.0, 45.0)
        as_int = gcs.request(seq, use_int=True)
        assert as_int.frame == FRAME_GLOBAL_RELATIVE_ALT_INT
        assert (as_int.x, as_int.y) == (round(f32(it.x / 1e7) * 1e7), round(f32(it.y / 1e7) * 1e7))
    gcs.send_ack(ACCEPTED)
    int_items, _ = previous_plan(gcs, n=3)
    for seq, it in enumerate(int_items):
        got = gcs.request(seq, use_int=False)
        assert got.get_type() == "MISSION_ITEM" and got.frame == FRAME_GLOBAL_RELATIVE_ALT
        assert got.x == pytest.approx(it.x / 1e7, abs=1e-5) and got.y == pytest.approx(it.y / 1e7, abs=1e-5)


@pytest.mark.parametrize("change,result", [
    (dict(command=9999), UNSUPPORTED),
    (dict(z=math.nan), INVALID_PARAM7),
    (dict(x=950_000_000), INVALID_PARAM5_X),
], ids=["unknown-command", "nan-z", "latitude-95deg"])
def test_an_invalid_item_fails_the_upload_and_keeps_the_previous_mission(gcs, client, change, result):
    """GIVEN an accepted 5-item mission
    WHEN a 4-item upload carries an invalid item at seq 2 (unknown command 9999, z NaN, latitude 95 deg)
    THEN the vehicle answers that item with MISSION_ACK UNSUPPORTED / INVALID_PARAM7 / INVALID_PARAM5_X, asks for
    nothing more, and the previous mission (download and id) stays."""
    old, old_id = previous_plan(gcs)
    good = waypoint(4.0, 4.0, 4.0)
    fields = {**good.__dict__, **change}
    items = [good, good, WireItem(**fields), good]
    up = gcs.upload(items)
    assert up.ack.type == result, f"MISSION_ACK {up.ack.type}, expected {result}"
    assert [s for _, s in up.requests] == [0, 1, 2]
    assert_still(gcs, old, old_id)


def test_opaque_ids_follow_the_plan(gcs, client):
    """GIVEN a vehicle
    WHEN a mission A is uploaded, then a different mission B
    THEN each MISSION_ACK carries a non-zero opaque_id, the first MISSION_CURRENT after it reports that id as
    mission_id, MISSION_COUNT.opaque_id of a download is the same id, and A's and B's ids differ."""
    ids = []
    for alt in (3.0, 3.5):
        items = [waypoint(k, 0.0, alt) for k in range(3)]
        up = gcs.upload(items)
        assert up.ack.type == ACCEPTED and up.ack.opaque_id != 0, up.ack
        current = gcs.mission_current()
        assert current.mission_id == up.ack.opaque_id, f"MISSION_CURRENT {current.mission_id} after ACK " \
                                                       f"{up.ack.opaque_id}"
        count = gcs.request_list()
        assert count.opaque_id == up.ack.opaque_id
        gcs.send_ack(ACCEPTED)
        ids.append(up.ack.opaque_id)
    assert ids[0] != ids[1]


def test_clear_all_and_count_zero_clear(gcs, client):
    """GIVEN a mission, a fence and a rally plan on the vehicle
    WHEN MISSION_CLEAR_ALL (mission) is sent, a mission is uploaded again and MISSION_COUNT 0 sent, and finally
    MISSION_CLEAR_ALL (all types, 255)
    THEN the clears are ACCEPTED; after the first the mission downloads empty (MISSION_CURRENT: NO_MISSION, the
    new mission_id equal to the ACK's opaque_id and to MISSION_COUNT's) while fence and rally stay; COUNT 0
    empties the mission too; CLEAR_ALL 255 empties all three."""
    previous_plan(gcs)
    fence = [waypoint(0.0, 0.0, 0.0, hold_s=5.0, yaw_deg=0.0, command=FENCE_CIRCLE_EXCLUSION)]  # radius 5 m
    rally = [waypoint(3.0, 3.0, 5.0, command=RALLY_POINT)]
    assert gcs.upload(fence, FENCE).ack.type == ACCEPTED
    assert gcs.upload(rally, RALLY).ack.type == ACCEPTED
    client.drain()
    client.mav.mission_clear_all_send(1, 1, MISSION)
    ack = gcs.wait_ack()
    assert ack.type == ACCEPTED and ack.mission_type == MISSION, ack
    count = gcs.request_list()
    assert count.count == 0 and count.opaque_id == ack.opaque_id
    current = gcs.mission_current()
    assert current.mission_state == STATE_NO_MISSION and current.mission_id == ack.opaque_id
    assert gcs.keys(FENCE) == keys(fence) and gcs.keys(RALLY) == keys(rally)

    previous_plan(gcs)
    client.drain()
    gcs.send_count(0)
    ack = gcs.wait_ack()
    assert ack.type == ACCEPTED, ack
    assert gcs.request_list().count == 0

    previous_plan(gcs)
    client.drain()
    client.mav.mission_clear_all_send(1, 1, ALL)
    assert gcs.wait_ack().type == ACCEPTED
    for kind in (MISSION, FENCE, RALLY):
        assert gcs.request_list(kind).count == 0, f"plan type {kind} not cleared"


def test_mission_set_current(gcs, client):
    """GIVEN an accepted 8-item mission (item 0 current)
    WHEN MISSION_SET_CURRENT 5 is sent, then MISSION_SET_CURRENT 50 (no such item)
    THEN MISSION_CURRENT reports seq 5 and a download marks item 5 (only) current; seq 50 is refused: a
    STATUSTEXT says so and MISSION_CURRENT stays at 5; the items themselves are unchanged."""
    items, mission_id = previous_plan(gcs, n=8)
    client.drain()
    client.mav.mission_set_current_send(1, 1, 5)
    current = gcs.mission_current(pred=lambda m: m.seq == 5, timeout_s=5.0)
    assert current.total == 8 and current.mission_id == mission_id
    _, got = gcs.download()
    assert [m.current for m in got] == [0, 0, 0, 0, 0, 1, 0, 0]
    client.drain()
    client.mav.mission_set_current_send(1, 1, 50)
    client.wait(lambda m: m.get_type() == "STATUSTEXT" and "50" in m.text, 5.0, "STATUSTEXT refusing item 50")
    assert gcs.mission_current().seq == 5
    assert [received_key(m) for m in got] == keys(items)


def test_fence_and_rally_plans_are_stored_apart_from_the_mission(gcs, client):
    """GIVEN an accepted mission
    WHEN a fence (a 4-vertex inclusion polygon and an exclusion circle) and a rally plan (2 points) are uploaded,
    then a mission command inside a fence upload and 33 rally points (over the 32 stored)
    THEN fence and rally are ACCEPTED and download identical each under its own type; MISSION_CURRENT's fence_id
    and rally_points_id are their ACKs' opaque_ids while the mission and its mission_id stay untouched; the
    waypoint in a fence plan is refused UNSUPPORTED and 33 rally points NO_SPACE, both leaving the plans as
    they were."""
    mission, mission_id = previous_plan(gcs)
    corners = [(-10.0, -10.0), (-10.0, 10.0), (10.0, 10.0), (10.0, -10.0)]
    fence = [WireItem(FRAME_GLOBAL_RELATIVE_ALT_INT, FENCE_POLYGON_INCLUSION, 4.0, 0.0, 0.0, 0.0,
                      waypoint(n, e, 0.0).x, waypoint(n, e, 0.0).y, 0.0) for n, e in corners]
    fence.append(WireItem(FRAME_GLOBAL_RELATIVE_ALT_INT, FENCE_CIRCLE_EXCLUSION, 2.5, 0.0, 0.0, 0.0,
                          waypoint(3.0, 3.0, 0.0).x, waypoint(3.0, 3.0, 0.0).y, 0.0))
    rally = [waypoint(5.0, 0.0, 10.0, command=RALLY_POINT), waypoint(0.0, 5.0, 12.0, command=RALLY_POINT)]
    fence_ack = gcs.upload(fence, FENCE).ack
    rally_ack = gcs.upload(rally, RALLY).ack
    assert fence_ack.type == ACCEPTED and fence_ack.mission_type == FENCE, fence_ack
    assert rally_ack.type == ACCEPTED and rally_ack.mission_type == RALLY, rally_ack
    assert gcs.keys(FENCE) == keys(fence)
    assert gcs.keys(RALLY) == keys(rally)
    current = gcs.mission_current()
    assert (current.fence_id, current.rally_points_id) == (fence_ack.opaque_id, rally_ack.opaque_id)
    assert_still(gcs, mission, mission_id)

    refused = gcs.upload([waypoint(1.0, 1.0, 1.0)], FENCE)
    assert refused.ack.type == UNSUPPORTED, refused.ack
    too_many = gcs.upload([waypoint(k, 0.0, 10.0, command=RALLY_POINT) for k in range(33)], RALLY)
    assert too_many.ack.type == NO_SPACE and too_many.requests == [], too_many.ack
    assert gcs.keys(FENCE) == keys(fence) and gcs.keys(RALLY) == keys(rally)
    assert_still(gcs, mission, mission_id)


def test_a_second_client_is_denied_while_an_upload_is_in_progress(gcs, client, vehicle_port):
    """GIVEN an upload from client (255, 190) in progress
    WHEN a second client (254, 190) sends its own MISSION_COUNT
    THEN the second gets MISSION_ACK DENIED addressed to it, and the first upload goes on to ACCEPTED."""
    items = [waypoint(k, 2.0, 3.0) for k in range(4)]
    client.drain()
    gcs.send_count(len(items))
    first = gcs.answer(items, stop_after=2)
    assert [s for _, s in first.requests] == [0, 1]
    other = MavClient(vehicle_port, source_system=254)
    try:
        other.connect()
        other.mav.mission_count_send(1, 1, 3, MISSION)
        denied = MissionGcs(other).wait_ack()
        assert denied.type == DENIED and (denied.target_system, denied.target_component) == (254, 190), denied
    finally:
        other.close()
    rest = gcs.answer(items)
    assert rest.ack.type == ACCEPTED and [s for _, s in rest.requests] == [2, 3], rest
    assert gcs.keys() == keys(items)


def test_takeoff_and_land_here_are_accepted(gcs, client):
    """GIVEN a vehicle
    WHEN a mission NAV_TAKEOFF at lat/lon 0, 0 (take off here, GLOBAL_RELATIVE_ALT_INT, 2 m), a waypoint and a
    NAV_LAND at 0, 0 (land here) is uploaded (what helix_mission() and MAVSDK write)
    THEN it is ACCEPTED and downloads identical (regression: the range check took 0, 0 for 0 N 0 E)."""
    items = [WireItem(FRAME_GLOBAL_RELATIVE_ALT_INT, NAV_TAKEOFF, 0.0, 0.0, 0.0, math.nan, 0, 0, 2.0),
             waypoint(2.0, 0.0, 2.0),
             WireItem(FRAME_GLOBAL_RELATIVE_ALT_INT, NAV_LAND, 0.0, 0.0, 0.0, math.nan, 0, 0, 0.0)]
    up = gcs.upload(items)
    assert up.ack.type == ACCEPTED, f"MISSION_ACK {up.ack.type} at item {up.requests[-1]}"
    assert gcs.keys() == keys(items)


# Regression: MISSION_ITEM_INT in frames 0 / 3 (the spec's synonyms of 5 / 6, sent by MAVProxy and QGC) was
# refused with UNSUPPORTED_FRAME.
def test_mission_item_int_in_the_global_frames_0_and_3_is_accepted(gcs, client):
    """GIVEN a vehicle
    WHEN a 3-item mission is uploaded as MISSION_ITEM_INT in frame GLOBAL (0, alt AMSL) and GLOBAL_RELATIVE_ALT (3)
    THEN it is ACCEPTED and the download gives the same positions (degE7, z) and commands."""
    home_wp = waypoint(0.0, 0.0, 0.0)
    items = [WireItem(0, NAV_WAYPOINT, 0.0, 0.0, 0.0, 0.0, home_wp.x, home_wp.y, 490.0)]
    items += [WireItem(FRAME_GLOBAL_RELATIVE_ALT, NAV_WAYPOINT, 0.0, 0.0, 0.0, 0.0, w.x, w.y, w.z)
              for w in (waypoint(2.0, 0.0, 2.0), waypoint(2.0, 2.0, 3.0))]
    up = gcs.upload(items)
    assert up.ack.type == ACCEPTED, f"MISSION_ACK {up.ack.type} at item {up.requests[-1]}"
    got = gcs.download()[1]
    assert [(m.command, m.x, m.y, m.z) for m in got] == [(it.command, it.x, it.y, it.z) for it in items]


def test_mission_start_and_set_current_commands(gcs, client):
    """GIVEN an accepted 6-item mission on a disarmed vehicle
    WHEN DO_SET_MISSION_CURRENT 3 and then 9 (no such item) are sent, and MISSION_START while disarmed
    THEN 3 is ACCEPTED and MISSION_CURRENT shows seq 3, 9 is DENIED (seq stays 3), and MISSION_START is DENIED
    on a disarmed vehicle."""
    previous_plan(gcs, n=6)
    ack = client.command(mavlink.MAV_CMD_DO_SET_MISSION_CURRENT, 3)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED, ack
    assert gcs.mission_current(pred=lambda m: m.seq == 3).seq == 3
    ack = client.command(mavlink.MAV_CMD_DO_SET_MISSION_CURRENT, 9)
    assert ack.result == mavlink.MAV_RESULT_DENIED, ack
    assert gcs.mission_current().seq == 3
    ack = client.command(mavlink.MAV_CMD_MISSION_START, 0, 0)
    assert ack.result == mavlink.MAV_RESULT_DENIED, ack
