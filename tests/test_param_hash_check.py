"""PX4's `_HASH_CHECK` on an in-process vehicle (`flightstack.app.App`, a loopback link, replies read from a sink
socket): sent first in a PARAM_REQUEST_LIST answer, skipped when a list is restarted mid-way, a PARAM_SET of it
stops the list (QGC's cache matched), and never sent when it would not survive the wire. GIVEN / WHEN / THEN."""

from __future__ import annotations

import select
import socket
import struct

import pytest

from flightstack.app import App, RunConfig
from flightstack.mavlink import dialect as dialect_module
from flightstack.mavlink import server as server_module
from flightstack.param_metadata import param_hash

D = dialect_module.load()
GCS = D.MAVLink(None, srcSystem=255, srcComponent=190)


@pytest.fixture
def vehicle():
    app = App(RunConfig(links=[("udpin:127.0.0.1:0", "normal", None)]))
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink.bind(("127.0.0.1", 0))
    try:
        yield app, sink
    finally:
        app.close()
        sink.close()


def deliver(app: App, sink: socket.socket, msg) -> None:
    """Hand one GCS message to the server as if it came from the sink's address."""
    ls = app.server.links[0]
    (parsed,), _ = ls.link._parse(bytes(msg.pack(GCS)))
    app.server.dispatch(ls, parsed, sink.getsockname())


def param_values(app: App, sink: socket.socket, ticks: int = 1) -> list:
    """Run `ticks` I/O ticks; the PARAM_VALUEs that reached the sink."""
    for _ in range(ticks):
        app.server.io()
    parser = D.MAVLink(None)
    out = []
    while select.select([sink], [], [], 0.05)[0]:
        data = sink.recv(65535)
        out += [m for m in parser.parse_buffer(data) or [] if m.get_type() == "PARAM_VALUE"]
    return out


def test_the_hash_comes_first_and_is_not_a_parameter(vehicle):
    """GIVEN a vehicle WHEN a PARAM_REQUEST_LIST is answered THEN the first PARAM_VALUE is _HASH_CHECK (UINT32,
    index 65535, param_count = the parameters') carrying param_hash() bit for bit, then every parameter once."""
    app, sink = vehicle
    deliver(app, sink, GCS.param_request_list_encode(1, 1))
    got = param_values(app, sink, ticks=10)
    first, rest = got[0], got[1:]
    assert (first.param_id, first.param_type, first.param_index) == ("_HASH_CHECK", D.MAV_PARAM_TYPE_UINT32, 65535)
    assert first.param_count == len(app.params)
    assert struct.unpack("<I", struct.pack("<f", first.param_value))[0] == param_hash(app.params)
    assert [m.param_index for m in rest] == list(range(len(app.params)))


def test_a_restarted_list_skips_the_hash(vehicle):
    """GIVEN a list being sent WHEN a second PARAM_REQUEST_LIST arrives before it ended THEN the list starts again
    from index 0 without a second hash (PX4: "a restart should skip the hash check on the ground")."""
    app, sink = vehicle
    deliver(app, sink, GCS.param_request_list_encode(1, 1))
    first_tick = param_values(app, sink)
    assert first_tick[0].param_id == "_HASH_CHECK" and len(first_tick) < len(app.params)
    deliver(app, sink, GCS.param_request_list_encode(1, 1))
    again = param_values(app, sink, ticks=10)
    assert "_HASH_CHECK" not in [m.param_id for m in again]
    assert [m.param_index for m in again] == list(range(len(app.params)))


def test_param_set_of_the_hash_stops_the_list(vehicle):
    """GIVEN a list being sent WHEN the GCS sends PARAM_SET _HASH_CHECK (its cache matched) THEN no more
    parameters are sent to it, nothing is counted as a bad field, and no parameter changed."""
    app, sink = vehicle
    before = app.params.values()
    deliver(app, sink, GCS.param_request_list_encode(1, 1))
    assert param_values(app, sink)[0].param_id == "_HASH_CHECK"
    deliver(app, sink, GCS.param_set_encode(1, 1, b"_HASH_CHECK", 0.0, D.MAV_PARAM_TYPE_UINT32))
    assert param_values(app, sink, ticks=10) == []
    assert app.server.stats.bad_fields == 0 and app.params.values() == before


def test_a_hash_that_would_not_survive_the_wire_is_not_sent(vehicle, monkeypatch):
    """GIVEN a parameter hash whose bits are a signalling NaN (packing the float would quiet it, so the GCS would
    read another number) WHEN the list is answered or _HASH_CHECK is read by name THEN no _HASH_CHECK is sent
    (MAVLINK.md: never send one that is not the real CRC) and the parameters still are."""
    app, sink = vehicle
    monkeypatch.setattr(server_module, "param_hash", lambda store: 0x7F800001)
    deliver(app, sink, GCS.param_request_list_encode(1, 1))
    got = param_values(app, sink, ticks=10)
    assert [m.param_index for m in got] == list(range(len(app.params)))
    deliver(app, sink, GCS.param_request_read_encode(1, 1, b"_HASH_CHECK", -1))
    assert param_values(app, sink) == []
