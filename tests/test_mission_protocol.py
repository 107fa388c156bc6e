"""The vehicle side of the mission protocol, driven message by message (no sockets): each rule of issue 4."""

from __future__ import annotations

import math

import pytest

from flightstack import frames
from flightstack.mavlink import dialect as dialect_module
from flightstack.mission import items as mi
from flightstack.mission.protocol import ITEM_TIMEOUT_S, MAX_RETRIES, MissionProtocol

D = dialect_module.load()
HOME = (47.397742, 8.545594, 488.0)
ADDR = ("127.0.0.1", 40000)


class FakeLink:
    """Captures what the protocol sends."""

    def __init__(self) -> None:
        self.mav = D.MAVLink(None, srcSystem=1, srcComponent=1)
        self.sent: list = []

    def send_to(self, msg, addr) -> None:
        self.sent.append(msg)


class FakeLinkState:
    def __init__(self) -> None:
        self.link = FakeLink()


class Client:
    """A GCS (255, 190) as pymavlink would build its messages."""

    def __init__(self, sysid: int = 255, compid: int = 190) -> None:
        self.mav = D.MAVLink(None, srcSystem=sysid, srcComponent=compid)

    def msg(self, name: str, *args):
        """Build, pack and parse back a message, so src ids are set as on the wire."""
        m = getattr(self.mav, f"{name}_encode")(*args)
        buf = m.pack(self.mav)
        parser = D.MAVLink(None)
        return parser.parse_buffer(buf)[0]


def waypoint(seq: int, north: float, east: float, alt: float, mission_type: int = mi.TYPE_MISSION,
             command: int = mi.NAV_WAYPOINT) -> tuple:
    lat, lon, _ = frames.LocalProjection(*HOME).to_global_int(north, east, 0.0)
    return (1, 1, seq, mi.FRAME_GLOBAL_RELATIVE_ALT_INT, command, 1 if seq == 0 else 0, 1, 0.0, 0.0, 0.0,
            float("nan"), lat, lon, alt, mission_type)


@pytest.fixture
def setup():
    changes = []
    proto = MissionProtocol(frames.LocalProjection(*HOME), on_mission_changed=changes.append)
    return proto, FakeLinkState(), Client(), changes


def upload(proto, ls, client, n: int, now: float = 0.0, mission_type: int = mi.TYPE_MISSION, alt: float = 10.0):
    """A well-behaved client: answers every request; the final ACK."""
    proto.on_count(ls, client.msg("mission_count", 1, 1, n, mission_type), ADDR, now)
    for _ in range(10 * n + 10):
        req = ls.link.sent[-1]
        if req.get_type() == "MISSION_ACK":
            return req
        assert req.get_type() == "MISSION_REQUEST_INT"
        proto.on_item(ls, client.msg("mission_item_int", *waypoint(req.seq, req.seq * 0.5, 0.0, alt, mission_type)),
                      ADDR, now, True)
    raise AssertionError("upload did not finish")


def download(proto, ls, client, mission_type: int = mi.TYPE_MISSION, use_int: bool = True) -> list:
    proto.on_request_list(ls, client.msg("mission_request_list", 1, 1, mission_type), ADDR)
    count = ls.link.sent[-1]
    assert count.get_type() == "MISSION_COUNT"
    out = []
    for seq in range(count.count):
        name = "mission_request_int" if use_int else "mission_request"
        proto.on_request(ls, client.msg(name, 1, 1, seq, mission_type), ADDR, use_int)
        out.append(ls.link.sent[-1])
    return out


def test_500_item_mission_uploads_and_downloads_identical(setup):
    proto, ls, client, changes = setup
    ack = upload(proto, ls, client, 500)
    assert ack.type == mi.ACCEPTED and ack.opaque_id == proto.ids[mi.TYPE_MISSION] != 0
    assert ack.target_system == 255 and ack.target_component == 190
    items = download(proto, ls, client)
    assert len(items) == 500 and changes == [mi.TYPE_MISSION]
    for seq, item in enumerate(items):
        sent = waypoint(seq, seq * 0.5, 0.0, 10.0)
        assert (item.seq, item.command, item.x, item.y, item.z) == (seq, sent[4], sent[11], sent[12], sent[13])
        assert math.isnan(item.param4)


def test_interrupted_upload_retries_then_fails_and_keeps_the_old_mission(setup):
    # GIVEN an accepted 3-item mission
    proto, ls, client, _ = setup
    upload(proto, ls, client, 3)
    old_id = proto.ids[mi.TYPE_MISSION]
    # WHEN a new 10-item upload stops after 5 items
    proto.on_count(ls, client.msg("mission_count", 1, 1, 10, 0), ADDR, 0.0)
    for seq in range(5):
        proto.on_item(ls, client.msg("mission_item_int", *waypoint(seq, 1.0, 1.0, 5.0)), ADDR, 0.0, True)
    sent_before = len(ls.link.sent)
    now = 0.0
    for _ in range(MAX_RETRIES + 2):
        now += ITEM_TIMEOUT_S + 1e-3
        proto.tick(now)
    # THEN item 5 was re-requested MAX_RETRIES times, then the upload failed, and the old mission is still there
    requests = [m for m in ls.link.sent[sent_before:] if m.get_type() == "MISSION_REQUEST_INT"]
    assert len(requests) == MAX_RETRIES and all(r.seq == 5 for r in requests)
    assert ls.link.sent[-1].get_type() == "MISSION_ACK" and ls.link.sent[-1].type == mi.ERROR
    assert len(proto.mission) == 3 and proto.ids[mi.TYPE_MISSION] == old_id


def test_regression_an_item_lost_six_times_in_a_row_does_not_fail_the_upload(setup):
    """Regression (bug: the vehicle gave an upload up after the spec's 5 re-requests, 1.5 s, so over a link
    losing 10% each way about one 100-item upload in 200 failed; found by the 50-run fault-proxy test).
    GIVEN a 10-item upload at item 5 WHEN 10 re-requests of item 5 go unanswered (2.5 s, more than the spec's
    5 retries) and then item 5 comes THEN the vehicle still takes it, finishes the upload and ACCEPTs it; it gives
    up only after ACTION_TIMEOUT_S (PX4's mission protocol timeout) of silence."""
    from flightstack.mission.protocol import ACTION_TIMEOUT_S

    proto, ls, client, _ = setup
    proto.on_count(ls, client.msg("mission_count", 1, 1, 10, 0), ADDR, 0.0)
    for seq in range(5):
        proto.on_item(ls, client.msg("mission_item_int", *waypoint(seq, 1.0, 1.0, 5.0)), ADDR, 0.0, True)
    now = 0.0
    for _ in range(10):
        now += ITEM_TIMEOUT_S + 1e-3
        proto.tick(now)
    assert ls.link.sent[-1].get_type() == "MISSION_REQUEST_INT" and ls.link.sent[-1].seq == 5
    for seq in range(5, 10):
        proto.on_item(ls, client.msg("mission_item_int", *waypoint(seq, 1.0, 1.0, 5.0)), ADDR, now, True)
    assert ls.link.sent[-1].get_type() == "MISSION_ACK" and ls.link.sent[-1].type == mi.ACCEPTED
    assert len(proto.mission) == 10
    assert ACTION_TIMEOUT_S >= 5.0 and MAX_RETRIES * ITEM_TIMEOUT_S >= ACTION_TIMEOUT_S - ITEM_TIMEOUT_S


def test_cancelled_upload_keeps_the_old_mission(setup):
    proto, ls, client, _ = setup
    upload(proto, ls, client, 3)
    proto.on_count(ls, client.msg("mission_count", 1, 1, 10, 0), ADDR, 0.0)
    proto.on_item(ls, client.msg("mission_item_int", *waypoint(0, 1.0, 1.0, 5.0)), ADDR, 0.0, True)
    proto.on_ack(ls, client.msg("mission_ack", 1, 1, mi.OPERATION_CANCELLED, 0), ADDR)
    assert proto.upload is None and len(proto.mission) == 3
    proto.tick(100.0)  # nothing more is requested
    assert ls.link.sent[-1].get_type() == "MISSION_REQUEST_INT" and ls.link.sent[-1].seq == 1


def test_too_large_upload_is_no_space_and_keeps_the_old_mission(setup):
    proto, ls, client, _ = setup
    upload(proto, ls, client, 3)
    proto.on_count(ls, client.msg("mission_count", 1, 1, mi.CAPACITY[0] + 1, 0), ADDR, 0.0)
    assert ls.link.sent[-1].type == mi.NO_SPACE and len(proto.mission) == 3


def test_out_of_sequence_item_is_dropped_and_the_expected_one_requested(setup):
    proto, ls, client, _ = setup
    proto.on_count(ls, client.msg("mission_count", 1, 1, 3, 0), ADDR, 0.0)
    proto.on_item(ls, client.msg("mission_item_int", *waypoint(2, 1.0, 1.0, 5.0)), ADDR, 0.0, True)
    assert ls.link.sent[-1].get_type() == "MISSION_REQUEST_INT" and ls.link.sent[-1].seq == 0
    assert proto.stats.dropped_out_of_sequence == 1 and proto.upload is not None


def test_duplicate_item_is_dropped_without_failing(setup):
    proto, ls, client, _ = setup
    proto.on_count(ls, client.msg("mission_count", 1, 1, 3, 0), ADDR, 0.0)
    proto.on_item(ls, client.msg("mission_item_int", *waypoint(0, 1.0, 1.0, 5.0)), ADDR, 0.0, True)
    n = len(ls.link.sent)
    proto.on_item(ls, client.msg("mission_item_int", *waypoint(0, 1.0, 1.0, 5.0)), ADDR, 0.0, True)
    assert len(ls.link.sent) == n and proto.stats.dropped_duplicates == 1 and proto.upload.expected == 1


def test_a_repeated_mission_count_continues_the_upload(setup):
    """GIVEN an upload at item 1 of 3 WHEN the same MISSION_COUNT comes again (a duplicated datagram) THEN the
    transfer goes on (item 1 requested again, item 0 kept), as PX4 does; a different count starts afresh."""
    proto, ls, client, _ = setup
    proto.on_count(ls, client.msg("mission_count", 1, 1, 3, 0), ADDR, 0.0)
    proto.on_item(ls, client.msg("mission_item_int", *waypoint(0, 1.0, 1.0, 5.0)), ADDR, 0.0, True)
    proto.on_count(ls, client.msg("mission_count", 1, 1, 3, 0), ADDR, 0.1)
    assert proto.upload.expected == 1 and ls.link.sent[-1].seq == 1
    proto.on_count(ls, client.msg("mission_count", 1, 1, 4, 0), ADDR, 0.2)
    assert proto.upload.expected == 0 and proto.upload.count == 4 and ls.link.sent[-1].seq == 0


def test_repeated_final_item_is_acked_again(setup):
    proto, ls, client, _ = setup
    upload(proto, ls, client, 3)
    proto.on_item(ls, client.msg("mission_item_int", *waypoint(2, 1.0, 0.0, 10.0)), ADDR, 1.0, True)
    assert ls.link.sent[-1].get_type() == "MISSION_ACK" and ls.link.sent[-1].type == mi.ACCEPTED
    assert len(proto.mission) == 3


def test_non_int_client_is_served(setup):
    # GIVEN a client that answers with float MISSION_ITEMs (degrees)
    proto, ls, client, _ = setup
    proto.on_count(ls, client.msg("mission_count", 1, 1, 2, 0), ADDR, 0.0)
    for seq in range(2):
        lat, lon, _ = frames.LocalProjection(*HOME).to_global(seq * 10.0, 5.0, 0.0)
        proto.on_item(ls, client.msg("mission_item", 1, 1, seq, mi.FRAME_GLOBAL_RELATIVE_ALT, mi.NAV_WAYPOINT,
                                     0, 1, 0, 0, 0, 0, lat, lon, 7.0, 0), ADDR, 0.0, False)
    # THEN after the first float item it is asked with MISSION_REQUEST, the upload is accepted,
    # and a float download returns the same positions in degrees
    kinds = [m.get_type() for m in ls.link.sent]
    assert kinds == ["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"] and ls.link.sent[-1].type == 0
    got = download(proto, ls, client, use_int=False)
    assert [m.get_type() for m in got] == ["MISSION_ITEM", "MISSION_ITEM"]
    lat, lon, _ = frames.LocalProjection(*HOME).to_global(10.0, 5.0, 0.0)
    assert got[1].x == pytest.approx(lat, abs=1e-6) and got[1].y == pytest.approx(lon, abs=1e-6)
    assert got[1].frame == mi.FRAME_GLOBAL_RELATIVE_ALT


@pytest.mark.parametrize("change,result", [
    (dict(command=9999), mi.UNSUPPORTED),
    (dict(z=float("nan")), mi.INVALID_PARAM7),
    (dict(x=950_000_000), mi.INVALID_PARAM5_X),
    (dict(y=1_900_000_000), mi.INVALID_PARAM6_Y),
    (dict(frame=mi.FRAME_MISSION), mi.UNSUPPORTED_FRAME),
])
def test_an_item_the_vehicle_cannot_fly_fails_the_upload_and_keeps_the_old_mission(setup, change, result):
    proto, ls, client, _ = setup
    upload(proto, ls, client, 2)
    proto.on_count(ls, client.msg("mission_count", 1, 1, 2, 0), ADDR, 0.0)
    args = list(waypoint(0, 1.0, 1.0, 5.0))
    names = ["ts", "tc", "seq", "frame", "command", "current", "autocontinue", "p1", "p2", "p3", "p4", "x", "y", "z"]
    for key, value in change.items():
        args[names.index(key)] = value
    proto.on_item(ls, client.msg("mission_item_int", *args), ADDR, 0.0, True)
    assert ls.link.sent[-1].get_type() == "MISSION_ACK" and ls.link.sent[-1].type == result
    assert len(proto.mission) == 2 and proto.upload is None


def test_count_zero_clears_and_clear_all_clears(setup):
    proto, ls, client, _ = setup
    upload(proto, ls, client, 2)
    proto.on_count(ls, client.msg("mission_count", 1, 1, 0, 0), ADDR, 0.0)
    assert proto.mission == [] and ls.link.sent[-1].type == mi.ACCEPTED
    upload(proto, ls, client, 2)
    proto.on_clear_all(ls, client.msg("mission_clear_all", 1, 1, 0), ADDR)
    assert proto.mission == []


def test_fence_and_rally_are_stored_apart_from_the_mission(setup):
    proto, ls, client, _ = setup
    upload(proto, ls, client, 2)
    mission_id = proto.ids[mi.TYPE_MISSION]
    proto.on_count(ls, client.msg("mission_count", 1, 1, 1, mi.TYPE_RALLY), ADDR, 0.0)
    proto.on_item(ls, client.msg("mission_item_int", *waypoint(0, 3.0, 3.0, 5.0, mi.TYPE_RALLY, mi.RALLY_POINT)),
                  ADDR, 0.0, True)
    assert ls.link.sent[-1].type == mi.ACCEPTED and len(proto.plans[mi.TYPE_RALLY]) == 1
    assert len(proto.mission) == 2 and proto.ids[mi.TYPE_MISSION] == mission_id
    # a mission command in a fence plan is refused
    proto.on_count(ls, client.msg("mission_count", 1, 1, 1, mi.TYPE_FENCE), ADDR, 0.0)
    proto.on_item(ls, client.msg("mission_item_int", *waypoint(0, 3.0, 3.0, 5.0, mi.TYPE_FENCE)), ADDR, 0.0, True)
    assert ls.link.sent[-1].type == mi.UNSUPPORTED and proto.plans[mi.TYPE_FENCE] == []


def test_download_of_a_missing_item_is_invalid_sequence(setup):
    proto, ls, client, _ = setup
    upload(proto, ls, client, 2)
    proto.on_request(ls, client.msg("mission_request_int", 1, 1, 5, 0), ADDR, True)
    assert ls.link.sent[-1].get_type() == "MISSION_ACK" and ls.link.sent[-1].type == mi.INVALID_SEQUENCE


def test_a_second_client_cannot_hijack_an_upload_in_progress(setup):
    proto, ls, client, _ = setup
    proto.on_count(ls, client.msg("mission_count", 1, 1, 3, 0), ADDR, 0.0)
    other = Client(sysid=254, compid=190)
    proto.on_count(ls, other.msg("mission_count", 1, 1, 3, 0), ADDR, 0.1)
    assert ls.link.sent[-1].get_type() == "MISSION_ACK" and ls.link.sent[-1].type == mi.DENIED
    assert ls.link.sent[-1].target_system == 254 and proto.upload.partner[2] == 255


def test_mission_id_follows_the_content():
    a = [mi.MissionItem(0, 6, 16, 1, 1, 0, 0, 0, 0, 1, 2, 3.0)]
    b = [mi.MissionItem(0, 6, 16, 1, 1, 0, 0, 0, 0, 1, 2, 4.0)]
    assert mi.mission_id(a) == mi.mission_id(list(a)) != mi.mission_id(b) and mi.mission_id([]) != 0
