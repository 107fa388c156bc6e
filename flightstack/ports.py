"""The UDP ports of instance i: PX4 SITL's multi-vehicle layout, made collision-free where PX4's collides."""

from __future__ import annotations

#: PX4 SITL's ports (ROMFS px4-rc.mavlink): the GCS link binds GCS_BIND_BASE + i and sends to GCS_DEST_PORT;
#: the API (onboard) link binds API_BIND_BASE + i and sends to API_DEST_BASE + i.
GCS_BIND_BASE = 18570
GCS_DEST_PORT = 14550
API_BIND_BASE = 14580
API_DEST_BASE = 14540
#: PX4's API destination 14540 + i is QGroundControl's port at i = 10 and the first API bind port (14580) from
#: i = 40 on: those instances send their API link to API_DEST_SPILL_BASE + i instead (a range nothing else uses).
API_DEST_SPILL_BASE = 24540
#: The highest instance number: GCS binds (18570 + i), API binds (14580 + i) and spilled API destinations
#: (24540 + i) stay disjoint up to here.
MAX_INSTANCE = 999


def api_dest_port(instance: int) -> int:
    """The UDP port instance i's API link sends to: PX4's 14540 + i unless that collides (see API_DEST_SPILL_BASE)."""
    port = API_DEST_BASE + instance
    if port == GCS_DEST_PORT or port >= API_BIND_BASE:
        return API_DEST_SPILL_BASE + instance
    return port


def instance_links(instance: int, host: str = "127.0.0.1", gcs_port: int = GCS_DEST_PORT) -> list[tuple[str, str,
                                                                                                     int | None]]:
    """Instance i's links as (url, profile, bind port): GCS 18570+i -> gcs_port (14550: QGroundControl's; normal
    profile), API 14580+i -> api_dest_port(i) (onboard)."""
    return [(f"udpout:{host}:{gcs_port}", "normal", GCS_BIND_BASE + instance),
            (f"udpout:{host}:{api_dest_port(instance)}", "onboard", API_BIND_BASE + instance)]
