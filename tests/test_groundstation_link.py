"""groundstation/link.py's retries against a scripted fake vehicle on loopback: the losses a lossy link causes,
placed on purpose (regressions found by the fault-proxy tests)."""

from __future__ import annotations

import math
import socket
import threading
import time

import pytest

from flightstack.mavlink import dialect as dialect_module
from groundstation import link as link_module
from groundstation.link import COMMAND_RETRIES, MISSION_RETRIES, VehicleLink
from groundstation.mission import FRAME_GLOBAL_RELATIVE_ALT_INT, NAV_WAYPOINT, Item

pytestmark = pytest.mark.timeout(60)
D = dialect_module.load()
ITEMS = [Item(FRAME_GLOBAL_RELATIVE_ALT_INT, NAV_WAYPOINT, 0.0, 0.0, 0.0, math.nan, 473977420 + k, 85455940, 5.0)
         for k in range(4)]


class FakeVehicle:
    """System 1 on a loopback socket: learns the ground station from its first datagram, HEARTBEATs every 0.5 s
    of wall time from `messages()`, and lets the test answer (or not) each message."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self.mav = D.MAVLink(None, srcSystem=1, srcComponent=1)
        self.parser = D.MAVLink(None)
        self.parser.robust_parsing = True
        self.peer = None
        self._last_hb = 0.0

    @property
    def port(self) -> int:
        return self.sock.getsockname()[1]

    def send(self, msg) -> None:
        self.sock.sendto(msg.pack(self.mav), self.peer)

    def messages(self, timeout_s: float):
        """What the ground station sends (not its HEARTBEATs), for timeout_s wall seconds."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.peer is not None and time.monotonic() - self._last_hb > 0.5:
                self.send(self.mav.heartbeat_encode(D.MAV_TYPE_QUADROTOR, D.MAV_AUTOPILOT_PX4, 0, 0, 0))
                self._last_hb = time.monotonic()
            try:
                data, self.peer = self.sock.recvfrom(65535)
            except TimeoutError:
                continue
            for msg in self.parser.parse_buffer(data) or []:
                if msg.get_type() not in ("HEARTBEAT", "BAD_DATA"):
                    yield msg

    def close(self) -> None:
        self.sock.close()


def in_thread(fn):
    """Run fn() in a thread; a dict that gets 'result' or 'error'."""
    out: dict = {}

    def body():
        try:
            out["result"] = fn()
        except Exception as exc:  # handed to the test
            out["error"] = exc

    thread = threading.Thread(target=body, daemon=True)
    thread.start()
    out["thread"] = thread
    return out


def test_regression_a_lost_final_ack_repeats_the_last_item_not_the_whole_upload():
    """Regression (bug: when the vehicle's MISSION_ACK for the last item was lost, the ground station sent
    MISSION_COUNT again and so uploaded the whole mission a second time; found by the 50-run fault-proxy test).
    GIVEN a vehicle that drops its first ACK WHEN the upload waits for it THEN the ground station repeats the
    last item (PX4's rule), the vehicle ACKs that, and the upload ends with one MISSION_COUNT in all."""
    fake = FakeVehicle()
    link = VehicleLink(f"udpout:127.0.0.1:{fake.port}")
    try:
        job = in_thread(lambda: (link.wait_heartbeat(5.0), link.upload_mission(ITEMS))[1])
        counts, finals = 0, 0
        for msg in fake.messages(15.0):
            if msg.get_type() == "MISSION_COUNT":
                counts += 1
                fake.send(fake.mav.mission_request_int_encode(255, 190, 0, 0))
            elif msg.get_type() == "MISSION_ITEM_INT":
                if msg.seq < len(ITEMS) - 1:
                    fake.send(fake.mav.mission_request_int_encode(255, 190, msg.seq + 1, 0))
                    continue
                finals += 1
                if finals == 2:  # the first ACK was "lost"
                    fake.send(fake.mav.mission_ack_encode(255, 190, D.MAV_MISSION_ACCEPTED, 0, 77))
                    break
        job["thread"].join(10.0)
    finally:
        link.close()
        fake.close()
    assert "error" not in job, job.get("error")
    assert job["result"] == 77 and counts == 1 and finals == 2


def test_regression_a_late_duplicate_request_does_not_hide_the_final_item():
    """Regression (bug: a duplicated request for an older item arriving after the final item was sent made the
    ground station repeat that older item on the ACK timeout; a vehicle that is done ignores it, so a lost
    final ACK ended in "the vehicle stopped requesting items"; seen once in 50 fault-proxy runs, the vehicle's
    counters showing the upload accepted). GIVEN a vehicle that, after the final item, sends a stale request for
    item 1 and loses its ACK WHEN the upload waits THEN the final item is repeated and its ACK ends the upload."""
    fake = FakeVehicle()
    link = VehicleLink(f"udpout:127.0.0.1:{fake.port}")
    last = len(ITEMS) - 1
    try:
        job = in_thread(lambda: (link.wait_heartbeat(5.0), link.upload_mission(ITEMS))[1])
        finals = 0
        for msg in fake.messages(15.0):
            if msg.get_type() == "MISSION_COUNT":
                fake.send(fake.mav.mission_request_int_encode(255, 190, 0, 0))
            elif msg.get_type() == "MISSION_ITEM_INT":
                if msg.seq < last and finals == 0:
                    fake.send(fake.mav.mission_request_int_encode(255, 190, msg.seq + 1, 0))
                elif msg.seq == last:
                    finals += 1
                    if finals == 1:  # done; the ACK is "lost", and a stale duplicate request arrives
                        fake.send(fake.mav.mission_request_int_encode(255, 190, 1, 0))
                    else:
                        fake.send(fake.mav.mission_ack_encode(255, 190, D.MAV_MISSION_ACCEPTED, 0, 78))
                        break
        job["thread"].join(10.0)
    finally:
        link.close()
        fake.close()
    assert "error" not in job, job.get("error")
    assert job["result"] == 78 and finals == 2


def test_regression_download_asks_for_a_lost_item_more_often_than_the_spec_retries():
    """Regression (bug: the download gave up an item after 6 requests, so over a link losing 10% each way about
    one 100-item download in 200 failed; the first retry also waited 1 s instead of the spec's 0.25 s).
    GIVEN a vehicle that ignores the first 8 requests for item 1 WHEN the ground station downloads THEN it keeps
    asking, each request followed by a wait of the spec's 0.25 s (MISSION_ITEM_TIMEOUT_S, the timeout it hands
    its wait; the wall-clock gaps between requests are not asserted: a loaded machine stretches them), and gets
    the whole mission."""
    ignore = MISSION_RETRIES + 3
    fake = FakeVehicle()
    link = VehicleLink(f"udpout:127.0.0.1:{fake.port}")
    asked: list[tuple[int, float]] = []
    waits: list[tuple[str, float]] = []  # (what, timeout_s) of every wait of the ground station
    real_wait_for = link.wait_for

    def spy_wait_for(predicate, timeout_s, what):
        waits.append((what, timeout_s))
        return real_wait_for(predicate, timeout_s, what)

    link.wait_for = spy_wait_for
    try:
        job = in_thread(lambda: (link.wait_heartbeat(5.0), link.download_mission())[1])
        for msg in fake.messages(20.0):
            if msg.get_type() == "MISSION_REQUEST_LIST":
                fake.send(fake.mav.mission_count_encode(255, 190, len(ITEMS), 0, 77))
            elif msg.get_type() == "MISSION_REQUEST_INT":
                asked.append((msg.seq, time.monotonic()))
                if msg.seq == 1 and sum(s == 1 for s, _ in asked) <= ignore:
                    continue
                it = ITEMS[msg.seq]
                fake.send(fake.mav.mission_item_int_encode(255, 190, msg.seq, it.frame, it.command, 0, 1, it.param1,
                                                           it.param2, it.param3, it.param4, it.x, it.y, it.z, 0))
            elif msg.get_type() == "MISSION_ACK":
                break
        job["thread"].join(10.0)
    finally:
        link.close()
        fake.close()
    assert "error" not in job, job.get("error")
    assert [m.seq for m in job["result"]] == list(range(len(ITEMS)))
    times = [t for s, t in asked if s == 1]
    assert len(times) == ignore + 1
    gaps = [round(b - a, 3) for a, b in zip(times, times[1:], strict=False)]  # wall s: only for the messages
    assert link_module.MISSION_ITEM_TIMEOUT_S == 0.25
    item_waits = [t for what, t in waits if what == "mission item 1"]
    assert item_waits == [link_module.MISSION_ITEM_TIMEOUT_S] * (ignore + 1), \
        f"waits after the requests for item 1: {item_waits} s (wall gaps {gaps} s)"


def test_regression_link_loss_means_silence_not_three_lost_heartbeats(monkeypatch):
    """Regression (bug: `groundstation fly` declared the link lost after 3.5 s without a HEARTBEAT, which a link
    losing 10% of its datagrams produces every ~1000 s while telemetry keeps coming; the 50-run fault-proxy test
    hit it twice). GIVEN a link that heard the vehicle's HEARTBEAT WHEN 10 s pass with other messages from the
    vehicle but no HEARTBEAT THEN the link is not lost; WHEN 3.5 s more pass with nothing THEN it is."""
    clock = [1000.0]
    monkeypatch.setattr(link_module.time, "monotonic", lambda: clock[0])
    link = VehicleLink("udpin:127.0.0.1:0")
    vehicle = D.MAVLink(None, srcSystem=1, srcComponent=1)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)

    def hear(msg) -> None:
        sock.sendto(msg.pack(vehicle), ("127.0.0.1", link.udp.local_port))
        assert link.pump(2.0), "the ground station did not take the vehicle's message"

    try:
        hear(vehicle.heartbeat_encode(D.MAV_TYPE_QUADROTOR, D.MAV_AUTOPILOT_PX4, 0, 0, 0))
        for k in range(100):
            clock[0] += 0.1
            hear(vehicle.attitude_encode(k, 0, 0, 0, 0, 0, 0))
            link.check_link()
        clock[0] += link_module.LINK_LOSS_S + 0.1
        with pytest.raises(link_module.LinkLost, match="link lost"):
            link.check_link()
    finally:
        link.close()
        sock.close()


def test_regression_a_command_survives_four_lost_exchanges():
    """Regression (risk found with the fault-proxy flight: with MAVSDK's 3 retries a command failed once in ~750
    over 10% loss each way, aborting the flight). GIVEN a vehicle that ignores the first 4 COMMAND_LONGs of an
    ARM WHEN the ground station arms THEN it retransmits with rising confirmation and gets the ACK."""
    assert COMMAND_RETRIES >= 5
    fake = FakeVehicle()
    link = VehicleLink(f"udpout:127.0.0.1:{fake.port}")
    confirmations = []
    try:
        job = in_thread(lambda: (link.wait_heartbeat(5.0), link.command(D.MAV_CMD_COMPONENT_ARM_DISARM, [1]))[1])
        for msg in fake.messages(15.0):
            if msg.get_type() == "COMMAND_LONG":
                confirmations.append(msg.confirmation)
                if len(confirmations) == 5:
                    fake.send(fake.mav.command_ack_encode(msg.command, D.MAV_RESULT_ACCEPTED, 0, 0, 255, 190))
                    break
        job["thread"].join(10.0)
    finally:
        link.close()
        fake.close()
    assert "error" not in job, job.get("error")
    assert job["result"] == D.MAV_RESULT_ACCEPTED and confirmations == [0, 1, 2, 3, 4]
