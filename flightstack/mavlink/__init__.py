"""The MAVLink side of the vehicle: dialect, socket links, telemetry streams and protocol handlers."""
