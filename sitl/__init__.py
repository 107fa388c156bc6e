"""The simulated quadrotor: the seed's Newton-Euler model, wind, ground contact, RK4 and the sim clock."""

from sitl.clock import SimClock
from sitl.params import GRAVITY_M_S2, QuadrotorParams
from sitl.quadrotor import Quadrotor
from sitl.wind import WindField

__all__ = ["GRAVITY_M_S2", "Quadrotor", "QuadrotorParams", "SimClock", "WindField"]
