"""Regression tests for what issue 10 found in the vehicle's loop (stalls and a lost parameter list)."""

from __future__ import annotations

import math
import sys
import zlib
from dataclasses import astuple
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from support.mavclient import vehicle_and_client  # noqa: E402

from flightstack.mission import items as mi  # noqa: E402
from flightstack.mission.path import SplinePath  # noqa: E402
from flightstack.reference.helix import Helix  # noqa: E402
from groundstation.mission import helix_points  # noqa: E402

MAV_CMD_SET_MESSAGE_INTERVAL = 511
ATTITUDE_ID = 30


def test_set_message_interval_during_a_parameter_list_loses_no_parameter():
    """Regression: LinkState.reschedule() (run by SET_MESSAGE_INTERVAL) reset the pending PARAM_REQUEST_LIST
    queue, so a client that set a stream rate while the list was coming in (QGC does both at connect) never got
    the rest of the parameters. GIVEN a PARAM_REQUEST_LIST WHEN a SET_MESSAGE_INTERVAL follows at once THEN every
    index 0..count-1 still arrives."""
    with vehicle_and_client(speedup=1.0) as (_proc, client):
        client.drain()
        client.mav.param_request_list_send(1, 1)
        client.command_long(MAV_CMD_SET_MESSAGE_INTERVAL, ATTITUDE_ID, 100_000)
        seen: set[int] = set()
        count = None
        for msg in client.messages(20.0):
            if msg.get_type() == "PARAM_VALUE" and not msg.param_id.startswith("_"):
                seen.add(msg.param_index)
                count = msg.param_count
                if len(seen) == count:
                    break
        assert count is not None and seen == set(range(count)), f"{len(seen)} of {count} parameters"


def test_mission_id_is_the_crc_of_the_items_as_before():
    """The faster mission_id (no dataclasses.astuple: 98 ms for 500 items, a loop stall at every upload) gives
    exactly the id the astuple version gave, so ids a client cached stay valid."""
    items = [mi.MissionItem(k, 6, 16, int(k == 0), 1, 0.5, 0.0, math.nan, 1.5 * k, 473977420 + k, 85455940 - 3 * k,
                            2.0 + k / 100) for k in range(50)]
    crc = 0
    for item in items:
        crc = zlib.crc32(repr(astuple(item)).encode(), crc)
    assert mi.mission_id(items) == (crc or 1)
    changed = list(items)
    changed[7] = mi.MissionItem(*(astuple(items[7])[:11]), 9.0)
    assert mi.mission_id(changed) != mi.mission_id(items)


def test_path_knot_times_are_the_bisection_of_u_t():
    """The compiled knot times (44 ms in Python for the helix's 200 knots, a stall when the path leg began) are
    where the path's own progress u(t) reaches each knot: u(t_k) >= knot > u(t_k - 1e-9)."""
    path = SplinePath(helix_points(Helix(), 200), 3.0, 0.63, 3.0, 0.0)
    assert np.all(np.diff(path.knot_times) > 0)
    for knot, t in zip(path.knots[1:], path.knot_times[1:], strict=True):
        assert path._progress(t)[0] >= knot - 1e-12
        assert path._progress(t - 1e-9)[0] < knot
    assert path.time_at(path.knots[50]) == path.knot_times[50]
