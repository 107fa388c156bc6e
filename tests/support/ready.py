"""Readiness for in-process vehicles: step a `Vehicle` past its simulated GPS fix (SIM_GPS_FIX_T), the way the
running vehicle gets there, before a test arms it. Loopback clients wait for the SYS_STATUS pre-arm bit instead
(`MavClient.wait_ready`)."""

from __future__ import annotations

from flightstack.vehicle import Vehicle

#: Physics ticks per step while waiting (the app's I/O tick is 10 ticks at 1 kHz).
TICKS_PER_STEP = 10


def step_until_ready(vehicle: Vehicle, timeout_s: float = 60.0) -> float:
    """Step the vehicle until it is ready to arm (GPS fix, home set); the sim time then (s). AssertionError if it
    is not ready within timeout_s of sim time."""
    deadline = vehicle.now_s + timeout_s
    while not vehicle.ready_to_arm:
        assert vehicle.now_s < deadline, f"vehicle not ready to arm after {timeout_s} s of sim time"
        vehicle.step(TICKS_PER_STEP)
    return vehicle.now_s
