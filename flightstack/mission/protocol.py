"""The vehicle side of the MAVLink mission protocol (upload, download, clear, set current) for the mission,
fence and rally plans, as the spec, PX4 and MAVSDK define it.

Rules kept here: uploads are requested with MISSION_REQUEST_INT (MISSION_REQUEST for a client that sends
float MISSION_ITEMs); an item that does not come is re-requested every ITEM_TIMEOUT_S, up to MAX_RETRIES
times (PX4: until ACTION_TIMEOUT_S passed without an answer), then the upload fails; out-of-sequence and
duplicate items are dropped and the expected one re-requested; a repeated final item is ACKed again; a new
plan replaces the old one only when its last item arrived and every item was valid; an interrupted,
cancelled, invalid or too large upload leaves the old plan. Timeouts are sim-time seconds scaled by
`time_scale` (the speedup), i.e. they measure the peer's wall time. With `persist`
set (flightstack.state), a plan is stored before it replaces the old one and is acknowledged; when it cannot
be stored the old plan stays and the upload (or clear) fails with MAV_MISSION_ERROR.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

from flightstack.mission import items as mi

#: Re-request a missing item after this long (peer time, s; the MAVLink spec's per-item timeout), at most
#: MAX_RETRIES times in a row, as PX4 does until ACTION_TIMEOUT_S without an answer
#: (MAVLINK_MISSION_PROTOCOL_TIMEOUT_DEFAULT). The spec's 5 retries (1.5 s) lose one item in ~20,000 over a
#: link losing 10% each way, i.e. one 100-item upload in ~200.
ITEM_TIMEOUT_S = 0.25
ACTION_TIMEOUT_S = 5.0
MAX_RETRIES = round(ACTION_TIMEOUT_S / ITEM_TIMEOUT_S) - 1
#: A repeated final item within this long (peer time, s) after an accepted upload is ACKed again.
REACK_WINDOW_S = 5.0


@dataclass
class Upload:
    """An upload in progress."""

    partner: tuple  # (link state, address, sysid, compid)
    mission_type: int
    count: int
    items: list = field(default_factory=list)
    use_int: bool = True
    last_request_s: float = 0.0
    retries: int = 0

    @property
    def expected(self) -> int:
        return len(self.items)


@dataclass
class ProtocolStats:
    """What the mission protocol dropped or refused."""

    dropped_out_of_sequence: int = 0
    dropped_duplicates: int = 0
    re_requests: int = 0
    failed_uploads: int = 0
    accepted_uploads: int = 0


class MissionProtocol:
    """Plans stored by type, the upload in progress, and the handlers of the MISSION_* messages."""

    def __init__(self, projection, time_scale: float = 1.0, on_mission_changed=None) -> None:
        self.projection = projection
        self.time_scale = max(1.0, float(time_scale))
        self.plans: dict[int, list[mi.MissionItem]] = {t: [] for t in mi.CAPACITY}
        self.ids: dict[int, int] = {t: mi.mission_id([]) for t in mi.CAPACITY}
        self.upload: Upload | None = None
        self.stats = ProtocolStats()
        self.on_mission_changed = on_mission_changed
        self.current_seq = 0
        #: Called with {mission_type: new items} before plans are replaced; "" or why they could not be stored.
        self.persist: Callable[[Mapping[int, list[mi.MissionItem]]], str] | None = None
        self._last_done: tuple | None = None  # (sysid, compid, mission_type, count, time_s, result)

    # ----- helpers -----
    def _ack(self, partner, result: int, mission_type: int) -> None:
        ls, addr, sysid, compid = partner
        opaque = self.ids.get(mission_type, 0) if result == mi.ACCEPTED else 0
        ls.link.send_to(ls.link.mav.mission_ack_encode(sysid, compid, result, mission_type, opaque), addr)

    def _request(self, up: Upload, now_s: float) -> None:
        ls, addr, sysid, compid = up.partner
        encode = ls.link.mav.mission_request_int_encode if up.use_int else ls.link.mav.mission_request_encode
        ls.link.send_to(encode(sysid, compid, up.expected, up.mission_type), addr)
        up.last_request_s = now_s

    def _replace(self, mission_type: int, new_items: list[mi.MissionItem]) -> None:
        self.plans[mission_type] = new_items
        self.ids[mission_type] = mi.mission_id(new_items)
        if mission_type == mi.TYPE_MISSION:
            self.current_seq = next((it.seq for it in new_items if it.current), 0) if new_items else 0
        if self.on_mission_changed is not None:
            self.on_mission_changed(mission_type)

    def _commit(self, changes: dict[int, list[mi.MissionItem]]) -> bool:
        """Store (when persisting) and then apply new plans; False, nothing changed, if they cannot be stored."""
        if self.persist is not None and self.persist(changes):
            return False
        for mission_type, new_items in changes.items():
            self._replace(mission_type, new_items)
        return True

    def restore(self, plans: Mapping[int, list[mi.MissionItem]]) -> None:
        """Put plans read back from storage in place (at start; not stored again)."""
        for mission_type, new_items in plans.items():
            if mission_type in self.plans:
                self._replace(mission_type, list(new_items))

    @staticmethod
    def _partner(ls, msg, addr) -> tuple:
        return (ls, addr, msg.get_srcSystem(), msg.get_srcComponent())

    @staticmethod
    def _same_peer(a: tuple, b: tuple) -> bool:
        return a[0] is b[0] and a[2] == b[2] and a[3] == b[3]

    # ----- upload -----
    def on_count(self, ls, msg, addr, now_s: float) -> None:
        """MISSION_COUNT: start an upload (or clear with 0)."""
        partner = self._partner(ls, msg, addr)
        mission_type = getattr(msg, "mission_type", mi.TYPE_MISSION)
        if mission_type not in self.plans:
            self._ack(partner, mi.UNSUPPORTED, mission_type)
            return
        if self.upload is not None and not self._same_peer(self.upload.partner, partner):
            if now_s - self.upload.last_request_s < ITEM_TIMEOUT_S * MAX_RETRIES * self.time_scale:
                self._ack(partner, mi.DENIED, mission_type)  # busy with someone else's upload
                return
        up = self.upload
        if (up is not None and self._same_peer(up.partner, partner) and up.mission_type == mission_type
                and up.count == msg.count and up.expected > 0):
            # a repeated MISSION_COUNT (a duplicate, or the client's retry after a lost request) continues the
            # transfer, as PX4 does, instead of starting it again from item 0
            self.stats.dropped_duplicates += 1
            self._request(up, now_s)
            return
        self.upload = None
        if msg.count > mi.CAPACITY[mission_type]:
            self.stats.failed_uploads += 1
            self._ack(partner, mi.NO_SPACE, mission_type)
            return
        if msg.count == 0:
            self._ack(partner, mi.ACCEPTED if self._commit({mission_type: []}) else mi.ERROR, mission_type)
            return
        self.upload = Upload(partner, mission_type, msg.count)
        self._request(self.upload, now_s)

    def on_item(self, ls, msg, addr, now_s: float, is_int: bool) -> None:
        """MISSION_ITEM_INT / MISSION_ITEM during an upload."""
        partner = self._partner(ls, msg, addr)
        mission_type = getattr(msg, "mission_type", mi.TYPE_MISSION)
        up = self.upload
        if up is None or not self._same_peer(up.partner, partner) or mission_type != up.mission_type:
            last = self._last_done
            if (last is not None and last[:4] == (partner[2], partner[3], mission_type, msg.seq + 1)
                    and now_s - last[4] <= REACK_WINDOW_S * self.time_scale):
                self._ack(partner, last[5], mission_type)  # the final item again: our ACK was lost
            return
        if not is_int:
            up.use_int = False
        if msg.seq < up.expected:
            self.stats.dropped_duplicates += 1
            return
        if msg.seq > up.expected:
            self.stats.dropped_out_of_sequence += 1
            self.stats.re_requests += 1
            self._request(up, now_s)
            return
        item = mi.MissionItem.from_int_message(msg) if is_int else mi.MissionItem.from_float_message(msg)
        result = mi.INVALID_PARAM5_X if item is None else mi.validate(item, up.mission_type)
        if result == mi.ACCEPTED:
            result = mi.validate_range(item, self.projection)
        if result != mi.ACCEPTED:
            self._fail(up, result, now_s)
            return
        up.items.append(item)
        up.retries = 0
        if up.expected < up.count:
            self._request(up, now_s)
            return
        self.upload = None
        if not self._commit({up.mission_type: up.items}):
            self._fail(up, mi.ERROR, now_s)
            return
        self.stats.accepted_uploads += 1
        self._last_done = (partner[2], partner[3], up.mission_type, up.count, now_s, mi.ACCEPTED)
        self._ack(partner, mi.ACCEPTED, up.mission_type)

    def _fail(self, up: Upload, result: int, now_s: float) -> None:
        self.upload = None
        self.stats.failed_uploads += 1
        self._last_done = None
        self._ack(up.partner, result, up.mission_type)

    def on_ack(self, ls, msg, addr) -> None:
        """MISSION_ACK from the client: a cancel (or any error) ends its upload; the old plan stays."""
        up = self.upload
        if up is not None and self._same_peer(up.partner, self._partner(ls, msg, addr)) and msg.type != mi.ACCEPTED:
            self.upload = None
            self.stats.failed_uploads += 1

    def tick(self, now_s: float) -> None:
        """Re-request a missing item, or give the upload up after MAX_RETRIES."""
        up = self.upload
        if up is None or now_s - up.last_request_s < ITEM_TIMEOUT_S * self.time_scale:
            return
        if up.retries >= MAX_RETRIES:
            self._fail(up, mi.ERROR, now_s)
            return
        up.retries += 1
        self.stats.re_requests += 1
        self._request(up, now_s)

    # ----- download, clear, current -----
    def on_request_list(self, ls, msg, addr) -> None:
        """MISSION_REQUEST_LIST: the count (and plan id)."""
        mission_type = getattr(msg, "mission_type", mi.TYPE_MISSION)
        partner = self._partner(ls, msg, addr)
        if mission_type not in self.plans:
            self._ack(partner, mi.UNSUPPORTED, mission_type)
            return
        ls.link.send_to(ls.link.mav.mission_count_encode(partner[2], partner[3], len(self.plans[mission_type]),
                                                         mission_type, self.ids[mission_type]), addr)

    def on_request(self, ls, msg, addr, is_int: bool) -> None:
        """MISSION_REQUEST_INT / MISSION_REQUEST: one item, in the form asked for."""
        mission_type = getattr(msg, "mission_type", mi.TYPE_MISSION)
        partner = self._partner(ls, msg, addr)
        plan = self.plans.get(mission_type)
        if plan is None:
            self._ack(partner, mi.UNSUPPORTED, mission_type)
            return
        if not 0 <= msg.seq < len(plan):
            self._ack(partner, mi.INVALID_SEQUENCE, mission_type)
            return
        it = plan[msg.seq]
        current = 1 if (mission_type == mi.TYPE_MISSION and it.seq == self.current_seq) else 0
        if is_int:
            out = ls.link.mav.mission_item_int_encode(partner[2], partner[3], it.seq, it.frame, it.command, current,
                                                      it.autocontinue, it.param1, it.param2, it.param3, it.param4,
                                                      it.x, it.y, it.z, mission_type)
        else:
            frame, x, y = it.float_xy()
            out = ls.link.mav.mission_item_encode(partner[2], partner[3], it.seq, frame, it.command, current,
                                                  it.autocontinue, it.param1, it.param2, it.param3, it.param4,
                                                  x, y, it.z, mission_type)
        ls.link.send_to(out, addr)

    def on_clear_all(self, ls, msg, addr) -> None:
        """MISSION_CLEAR_ALL: empty one plan (or all)."""
        mission_type = getattr(msg, "mission_type", mi.TYPE_MISSION)
        partner = self._partner(ls, msg, addr)
        if mission_type == mi.TYPE_ALL:
            ok = self._commit({t: [] for t in self.plans})
            self._ack(partner, mi.ACCEPTED if ok else mi.ERROR, mi.TYPE_MISSION)
            return
        if mission_type not in self.plans:
            self._ack(partner, mi.UNSUPPORTED, mission_type)
            return
        self._ack(partner, mi.ACCEPTED if self._commit({mission_type: []}) else mi.ERROR, mission_type)

    def set_current(self, seq: int) -> bool:
        """Make item seq the current one; False when there is no such item."""
        plan = self.plans[mi.TYPE_MISSION]
        if not 0 <= seq < len(plan):
            return False
        self.current_seq = seq
        return True

    @property
    def mission(self) -> list[mi.MissionItem]:
        """The accepted mission plan."""
        return self.plans[mi.TYPE_MISSION]
