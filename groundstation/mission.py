"""Turning the helix into a MAVLink mission, and QGC WPL 110 files for other ground stations."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from flightstack import frames
from flightstack.reference.helix import Helix
from flightstack.reference.layout import R_POS

NAV_WAYPOINT = 16
NAV_LAND = 21
NAV_TAKEOFF = 22
DO_CHANGE_SPEED = 178
FRAME_MISSION = 2
FRAME_GLOBAL_RELATIVE_ALT_INT = 6
FRAME_GLOBAL_RELATIVE_ALT = 3
#: Default number of helix samples: dense enough that the spline through them stays within ~2 mm of the helix.
DEFAULT_POINTS = 200
#: The vehicle pauses this long at the helix start, so the helix is flown from rest like the reference.
START_HOLD_S = 1.0


@dataclass(frozen=True)
class Item:
    """One mission item in MISSION_ITEM_INT terms (x, y: degE7; z: m above home)."""

    frame: int
    command: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: int
    y: int
    z: float


def helix_speed_m_s(helix: Helix) -> float:
    """The helix's nominal speed along the path (after the ramp), m/s."""
    return math.hypot(helix.radius_m * helix.omega_rad_s, helix.climb_m_s)


def helix_points(helix: Helix, points: int) -> np.ndarray:
    """`points` positions (world z-up, m) spaced evenly along the helix's length (not its time)."""
    dense = helix.sample(np.linspace(0.0, helix.duration_s, 20 * points + 1))[:, R_POS:R_POS + 3]
    length = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(dense, axis=0), axis=1))])
    targets = np.linspace(0.0, length[-1], points)
    return np.column_stack([np.interp(targets, length, dense[:, i]) for i in range(3)])


def helix_mission(helix: Helix, home: tuple[float, float, float], points: int = DEFAULT_POINTS) -> list[Item]:
    """Takeoff to z0, the speed item, the helix sampled at `points` times (centre above home), a final land."""
    if points < 2:
        raise ValueError("the helix needs at least 2 points")
    proj = frames.LocalProjection(*home)
    yaw_deg = math.degrees(float(frames.yaw_enu_to_ned(helix.yaw_rad)))
    samples = helix_points(helix, points)
    out = [Item(FRAME_GLOBAL_RELATIVE_ALT_INT, NAV_TAKEOFF, 0.0, 0.0, 0.0, float("nan"), 0, 0, helix.z0_m),
           Item(FRAME_MISSION, DO_CHANGE_SPEED, 1.0, helix_speed_m_s(helix), -1.0, 0.0, 0, 0, 0.0)]
    for k, enu in enumerate(samples):
        north, east, _down = frames.enu_to_ned(enu).tolist()
        lat, lon, _ = proj.to_global_int(north, east, 0.0)
        hold = START_HOLD_S if k == 0 else 0.0
        out.append(Item(FRAME_GLOBAL_RELATIVE_ALT_INT, NAV_WAYPOINT, hold, 0.0, 0.0, yaw_deg, lat, lon,
                        float(enu[2])))
    out.append(Item(FRAME_GLOBAL_RELATIVE_ALT_INT, NAV_LAND, 0.0, 0.0, 0.0, float("nan"), 0, 0, 0.0))
    return out


def to_qgc_wpl(items: list[Item], home: tuple[float, float, float]) -> str:
    """The mission as a QGC WPL 110 text file. Row 0 is home, as the format wants; MAVProxy's `wp load` uploads
    it too (as a waypoint at home, item 0), which a PX4-like vehicle reaches at once before the takeoff."""
    lines = ["QGC WPL 110", f"0\t1\t0\t16\t0\t0\t0\t0\t{home[0]:.7f}\t{home[1]:.7f}\t{home[2]:.3f}\t1"]
    for seq, it in enumerate(items, start=1):
        frame = FRAME_GLOBAL_RELATIVE_ALT if it.frame == FRAME_GLOBAL_RELATIVE_ALT_INT else it.frame
        params = "\t".join("0" if math.isnan(p) else f"{p:.6f}" for p in (it.param1, it.param2, it.param3, it.param4))
        lines.append(f"{seq}\t0\t{frame}\t{it.command}\t{params}\t{it.x / 1e7:.7f}\t{it.y / 1e7:.7f}\t{it.z:.3f}\t1")
    return "\n".join(lines) + "\n"
