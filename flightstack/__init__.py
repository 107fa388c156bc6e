"""flightstack: an emulated PX4-like autopilot around the seed thesis's quadrotor and controllers."""

__version__ = "0.1.0"

import sitl as _sitl  # noqa: E402,F401  (configures the numba cache before anything compiles)
