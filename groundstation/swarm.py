"""`groundstation fly --vehicles N`: the helix flown by every vehicle of a swarm at once, each on its own home.

The ground station listens on one socket, as QGroundControl does on 14550 (groundstation.link.SharedSocket),
finds the vehicles by their HEARTBEATs, and flies each one's helix (mission centred on its home, or offboard
setpoints) in a thread of its own with the single-vehicle flight (groundstation.fly.Flight) over that vehicle's
view of the socket. The vehicles are armed together: each flight waits at a gate, pumping its link, until every
flight still going has reached it. A vehicle that never answers or fails is reported by its system id and does
not stop the others. All are logged into one recording, `<log dir>/<UTC stamp>-swarm-<via>.rrd`
(groundstation.recorder.SwarmRecording: world/vehicles/<sysid>/... in one 3D scene, vehicles/<sysid>/... for the
time series and status).
"""

from __future__ import annotations

import statistics
import threading
import time
from dataclasses import replace

from groundstation.fly import Flight, FlightConfig
from groundstation.link import FlightError, SharedSocket, VehicleLink
from groundstation.recorder import SwarmRecording

#: Wall seconds a flight waits at the start gate for the others before it goes alone.
GATE_TIMEOUT_S = 120.0
#: What a swarm's ground station asks each vehicle's GCS link for (Hz of vehicle time): the positions the cross-track
#: is measured on at the link's full 50 Hz, the rest of the picture at a tenth of it or less (at the defaults a
#: vehicle sends ~370 frames per sim second; 20 of them at 5x would be 37,000 frames a second to parse in one
#: process). Streams not named keep the link's rates.
SWARM_STREAM_RATES_HZ = {"LOCAL_POSITION_NED": 50.0, "ATTITUDE": 5.0, "ATTITUDE_QUATERNION": 5.0,
                         "GLOBAL_POSITION_INT": 2.0, "ATTITUDE_TARGET": 2.0, "POSITION_TARGET_LOCAL_NED": 5.0,
                         "ACTUATOR_CONTROL_TARGET": 5.0}


class StartGate:
    """Opens when every flight still going has arrived (a failed flight leaves the count)."""

    def __init__(self, count: int) -> None:
        self.pending = count
        self._cond = threading.Condition()

    def leave(self) -> None:
        """A flight that will not arrive (it failed)."""
        with self._cond:
            self.pending -= 1
            self._cond.notify_all()

    def arrive(self, link: VehicleLink) -> None:
        """Wait (pumping the link: heartbeats go on) until all have arrived, or GATE_TIMEOUT_S."""
        with self._cond:
            self.pending -= 1
            self._cond.notify_all()
        end = time.monotonic() + GATE_TIMEOUT_S
        while time.monotonic() < end:
            with self._cond:
                if self.pending <= 0:
                    return
            link.pump(0.02)
            link.check_link()


def fly_swarm(config: FlightConfig, recorder_factory, count: int | None, sysids: list[int] | None,
              on_line=print) -> dict:
    """Fly every vehicle found (count of them, or the listed sysids); the swarm's summary."""
    shared = SharedSocket(config.connect, config.signing_key)
    try:
        found = shared.discover(count, sysids, config.timeout_s)
        missing = sorted(set(sysids) - set(found)) if sysids is not None else []
        if not found:
            raise FlightError(f"no vehicle HEARTBEAT within {config.timeout_s:g} s")
        on_line(f"groundstation: {len(found)} vehicles: sysids {', '.join(map(str, found))}"
                + (f" (of {count} asked)" if count is not None and len(found) < count else ""))
        stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())
        log_stem = f"{stamp}-swarm-{config.via}"
        log_path = config.log_dir / f"{log_stem}.rrd"
        try:
            recording = SwarmRecording(log_path, found, rerun_url=config.rerun_url)
        except ValueError as exc:
            raise FlightError(str(exc)) from None
        gate = StartGate(len(found))
        results: dict[int, dict] = {}
        threads = []

        def one(sysid: int) -> None:
            arrived = []

            def at_gate(link):
                arrived.append(True)
                gate.arrive(link)

            def recorder(path, helix, controller, via, _rerun_url):
                return recorder_factory(path, helix, controller, via, None, swarm=recording, system_id=sysid)

            link = VehicleLink(config.connect, shared=shared, target_system=sysid)
            cfg = replace(config, log_stem=log_stem, quiet=True, stream_rates_hz=SWARM_STREAM_RATES_HZ)
            flight = Flight(cfg, recorder, link=link, before_arm=at_gate)
            try:
                results[sysid] = flight.run()
            except FlightError as exc:
                results[sysid] = {"ok": False, "error": str(exc)}
            except Exception as exc:  # a bug in one flight must not take the others down; say it
                results[sysid] = {"ok": False, "error": f"internal error: {type(exc).__name__}: {exc}"}
            finally:
                if not arrived:
                    gate.leave()
                flight.close()
                if getattr(flight, "log_path", None):
                    results[sysid].setdefault("log", str(flight.log_path))
            r = results[sysid]
            on_line(f"groundstation: sysid {sysid}: " + (
                f"helix flown, max cross-track {r['max_cross_track_m'] * 100:.2f} cm" if r.get("ok")
                else f"failed: {r['error']}"))

        for sysid in found:
            t = threading.Thread(target=one, args=(sysid,), name=f"flight-{sysid}", daemon=True)
            threads.append(t)
            t.start()
        for t in threads:
            t.join()
        recording.close()
    finally:
        shared.close()
    for sysid in missing:
        results[sysid] = {"ok": False, "error": "never answered (no HEARTBEAT)"}
    return swarm_summary(results, str(log_path))


def swarm_summary(results: dict[int, dict], log: str) -> dict:
    """Per vehicle and for the swarm: how many completed, worst and median max cross-track (m)."""
    done = {s: r for s, r in results.items() if r.get("ok") and r.get("max_cross_track_m") is not None}
    worst = [r["max_cross_track_m"] for r in done.values()]
    return {"ok": bool(results) and len(done) == len(results), "vehicles": len(results), "completed": len(done),
            "failed": {str(s): r["error"] for s, r in sorted(results.items()) if not r.get("ok")},
            "worst_max_cross_track_m": max(worst) if worst else None,
            "median_max_cross_track_m": statistics.median(worst) if worst else None,
            "log": log, "by_sysid": {str(s): r for s, r in sorted(results.items())}}
