"""flightstack: an emulated PX4-like autopilot around the seed thesis's quadrotor and controllers."""

__version__ = "0.1.0"
