"""The vehicle's telemetry as it is framed (flightstack.mavlink.fastpack, the links' packer) is byte for byte
pymavlink's, on real vehicles' streams (tests/test_fastpack.py checks every message of the dialect on random fields).

In-process vehicles (seed and field) stepped on sim time; every stream of both link profiles (and the truth stream)
is framed by the links' packer and by pymavlink's `msg.pack`, for several sequence numbers and ids. A stream's fill
reads only the vehicle and the snapshot (the server sends one link's filled message on the other link in the same
I/O tick, Snapshot.filled).
"""

from __future__ import annotations

import pytest

from flightstack import frames
from flightstack.mavlink import dialect
from flightstack.mavlink.fastpack import FramePacker
from flightstack.mavlink.streams import streams_for, take_snapshot
from flightstack.params import ParamStore
from flightstack.vehicle import Vehicle

pytestmark = pytest.mark.timeout(120)

PROJECTION = frames.LocalProjection(47.397742, 8.545594, 488.0)
D = dialect.load()


def reference_frame(msg, mav) -> bytes:
    """What pymavlink frames msg as."""
    return msg.pack(mav)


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
            packer = FramePacker(mav)
            msg = stream.build(mav, v, snap)
            if msg is None:
                continue
            for sysid, compid in ((1, 1), (42, 191)):
                mav.srcSystem, mav.srcComponent = sysid, compid
                for seq in (0, 1, 200, 255):
                    mav.seq = seq
                    fast = packer.pack(msg)
                    assert fast == reference_frame(msg, mav), msg.get_type()
                    parsed = D.MAVLink(None).parse_buffer(fast)
                    assert [m.get_type() for m in parsed] == [msg.get_type()]
                    compared += 1
    assert compared >= 8 * 2 * 20  # both link tables' streams were framed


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
