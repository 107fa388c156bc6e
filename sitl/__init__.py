"""The simulated quadrotor: the seed's Newton-Euler model, wind, ground contact, RK4 and the sim clock."""

from sitl._numba_cache import configure as _configure_numba_cache

_configure_numba_cache()


from sitl.clock import SimClock  # noqa: E402
from sitl.params import GRAVITY_M_S2, QuadrotorParams  # noqa: E402
from sitl.quadrotor import Quadrotor  # noqa: E402
from sitl.wind import WindField  # noqa: E402

__all__ = ["GRAVITY_M_S2", "Quadrotor", "QuadrotorParams", "SimClock", "WindField"]
