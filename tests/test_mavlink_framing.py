"""The vehicle's own MAVLink 2 framing of its telemetry (flightstack.mavlink.framing) is byte for byte pymavlink's.

In-process vehicles (seed and field) stepped on sim time; every stream of both link profiles (and the truth stream)
is framed by the fast packer and by pymavlink's `MAVLink_message._pack`, for several sequence numbers and ids, and
signed frames go through pymavlink's own packer. A stream's fill reads only the vehicle and the snapshot (the server
sends one link's filled message on the other link in the same I/O tick, Snapshot.filled).
"""

from __future__ import annotations

import pytest

from flightstack import frames
from flightstack.mavlink import dialect
from flightstack.mavlink.framing import fast_framing
from flightstack.mavlink.streams import streams_for, take_snapshot
from flightstack.params import ParamStore
from flightstack.vehicle import Vehicle

pytestmark = pytest.mark.timeout(120)

PROJECTION = frames.LocalProjection(47.397742, 8.545594, 488.0)
D = dialect.load()


def reference_frame(msg, mav) -> bytes:
    """What pymavlink frames msg as (its generated pack with the base class's _pack)."""
    plain = object.__new__(type(msg))  # the same message without the instance's fast _pack
    plain.__dict__.update({k: v for k, v in msg.__dict__.items() if k != "_pack"})
    return plain.pack(mav)


@pytest.mark.parametrize("profile, gains", [("seed", "tuned"), ("field", "robust")])
def test_every_stream_frames_as_pymavlink(profile, gains):
    """GIVEN a vehicle of the profile armed and climbing, every stream of both link profiles built on it
    WHEN each message is framed by the fast packer and by pymavlink, at sequence numbers 0, 1, 200 and 255 and two
    system / component ids
    THEN the frames are identical, and parse back to the message."""
    v = Vehicle(ParamStore(gains), profile=profile, seed=3)
    while v.arm() is not None:
        assert v.now_s < 30.0
        v.step(10)
    assert v.set_mode("AUTO.TAKEOFF") is None
    for _ in range(100):
        v.step(10)
    snap = take_snapshot(v, PROJECTION)
    compared = 0
    for link_profile in ("normal", "onboard"):
        streams = streams_for(link_profile)
        for stream in streams.values():
            mav = D.MAVLink(None, srcSystem=1, srcComponent=1)
            msg = stream.build(mav, v, snap)
            if msg is None:
                continue
            for sysid, compid in ((1, 1), (42, 191)):
                mav.srcSystem, mav.srcComponent = sysid, compid
                for seq in (0, 1, 200, 255):
                    mav.seq = seq
                    fast = msg.pack(mav)
                    assert fast == reference_frame(msg, mav), msg.get_type()
                    assert bytes(msg.get_msgbuf()) == fast
                    parsed = D.MAVLink(None).parse_buffer(fast)
                    assert [m.get_type() for m in parsed] == [msg.get_type()]
                    compared += 1
    assert compared >= 8 * 2 * 20  # both link tables' streams were framed


def test_all_zero_payload_keeps_one_byte():
    """GIVEN a message whose payload is all zeros (MAVLink 2 truncates trailing zeros, keeping one byte)
    WHEN framed fast
    THEN the frame equals pymavlink's (payload length 1)."""
    mav = D.MAVLink(None, srcSystem=1, srcComponent=1)
    msg = fast_framing(mav.attitude_encode(0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0), D)
    frame = msg.pack(mav)
    assert frame == reference_frame(msg, mav)
    assert frame[1] == 1


def test_signed_frames_are_pymavlink_s():
    """GIVEN signing on for outgoing frames
    WHEN a fast-framed message is packed
    THEN it is pymavlink's signed frame (the same signature for the same key, link id and time stamp)."""
    key = bytes(range(32))
    frames_out = []
    for fast in (True, False):
        mav = D.MAVLink(None, srcSystem=1, srcComponent=1)
        mav.signing.secret_key = key
        mav.signing.link_id = 3
        mav.signing.timestamp = 123456
        mav.signing.sign_outgoing = True
        msg = mav.attitude_encode(1234, 0.1, -0.2, 0.3, 0.0, 0.01, 0.0)
        if fast:
            fast_framing(msg, D)
        frames_out.append(msg.pack(mav))
    assert frames_out[0] == frames_out[1]
    assert frames_out[0][2] & D.MAVLINK_IFLAG_SIGNED


def test_a_fill_depends_only_on_the_vehicle_and_the_snapshot():
    """GIVEN two instances of every stream (two links' schedules) on a field vehicle taking off
    WHEN one is filled at every I/O tick and the other only at every third
    THEN wherever both are filled from the same snapshot their frames are identical (no fill keeps state of its own,
    so a message one link filled may be sent by the other)."""
    v = Vehicle(ParamStore("robust"), profile="field", seed=5)
    while v.arm() is not None:
        assert v.now_s < 30.0
        v.step(10)
    assert v.set_mode("AUTO.TAKEOFF") is None
    mav = D.MAVLink(None, srcSystem=1, srcComponent=1)
    every, sometimes = streams_for("onboard"), streams_for("normal")
    compared = 0
    for tick in range(60):
        v.step(10)
        snap = take_snapshot(v, PROJECTION)
        for name, stream in every.items():
            first = stream.build(mav, v, snap)
            if tick % 3:
                continue
            second = sometimes[name].build(mav, v, snap)
            assert (first is None) == (second is None), name
            if first is not None:
                assert first.pack(mav) == second.pack(mav), name
                compared += 1
    assert compared >= 20 * 20
