"""The rotor figures of the simulated quadrotor (arm, drag moment, thrust limits, lag) and their packed form.

The seed gives the mass and inertia (Table 1.1: m = 0.18 kg, Ixx 2.5e-4, Iyy 2.32e-4, Izz 3.738e-4,
Ixz 2.55e-6 kg m^2) but no arm length or rotor constants. Table 1.1 is, digit for digit, the parameter file
of the KMel Nano+ ("nanoplus") quadrotor of the University of Pennsylvania's GRASP lab, as distributed with
the UPenn aerial-robotics course code (`nanoplus.m` / `sys_params.m`, e.g. the copy in
github.com/gaurav-iiitm/UAVs-path-planning-using-multiverse-optimizer, phase2/nanoplus.m: m 0.176-0.18 kg,
the same I, arm_length 0.086 m, maxF = 2.5 m g). The seed attributes its table to Bouabdallah's OS4 [26]
but the digits are those of this file; its model follows Mellinger [25], of the same lab. The rotor
figures below are therefore taken from that vehicle family, each with its source, and checked against PX4
SIH's defaults (src/modules/sih/sih_params.c), which model a 1 kg quadrotor:

    figure                  here                 PX4 SIH default (1 kg quad)
    arm length L            0.086 m              SIH_L_ROLL = SIH_L_PITCH = 0.2 m
    drag moment k_m = M/F   0.0245 m             SIH_Q_MAX / SIH_T_MAX = 0.1 N m / 5 N = 0.02 m
    max thrust per rotor    1.1025 N (T/W 2.5)   SIH_T_MAX = 5 N (T/W = 4 * 5 / (1 * 9.81) = 2.04)
    min thrust per rotor    0 N                  SIH: thrust = SIH_T_MAX * u, u in [0, 1]
    thrust time constant    0.05 s               SIH_T_TAU = 0.05 s

Rotor layout: the seed's + configuration (eqs. 1.3, 1.5, 1.8); see sitl/rotors.py for the mixer.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from sitl.params import GRAVITY_M_S2, QuadrotorParams

#: Number of rotors of the seed's + quadrotor.
N_ROTORS = 4

#: Total thrust over weight at full throttle of the Nano+: `params.maxF = 2.5*m*g` in UPenn's nanoplus.m
#: (see the module docstring). Inside the 2..4 range of small quadrotors; PX4 SIH's default is 2.04.
NANOPLUS_THRUST_TO_WEIGHT = 2.5

#: Arm length (centre of mass to rotor axis), m: `params.arm_length = 0.086` in UPenn's nanoplus.m /
#: sys_params.m (the file whose m and I are the seed's Table 1.1). PX4 SIH: SIH_L_ROLL = 0.2 m for 1 kg.
NANOPLUS_ARM_LENGTH_M = 0.086

#: Rotor drag moment per unit thrust, m (M_i = k_m F_i): k_M / k_F = 1.5e-9 N m/rpm^2 / 6.11e-8 N/rpm^2
#: = 0.0245 m, the rotor constants that UPenn-derived simulators pair with this airframe (e.g.
#: github.com/nesl/Imhotep-smt ImhotepSMT/Examples/UAV_nonlinear/nanoplus.m, "kforce"/"kmoment";
#: github.com/ra-georgi/3D-Planning-and-Control default_quad_params.py, Kf/Km beside m 0.18 kg, L 0.086 m).
#: They are the GRASP lab's AscTec Hummingbird figures (Michael, Mellinger, Lindsey, Kumar, "The GRASP
#: Multiple Micro-UAV Testbed", IEEE RAM 17(3), 2010; attribution not re-checked against the paper here).
#: Cross-check: PX4 SIH's SIH_Q_MAX / SIH_T_MAX = 0.1 N m / 5 N = 0.02 m.
HUMMINGBIRD_DRAG_MOMENT_M = 1.5e-9 / 6.11e-8

#: First-order thrust time constant of each rotor, s: PX4 SIH's SIH_T_TAU default (0.05 s).
SIH_T_TAU_S = 0.05

# Packed layout of the airframe array handed to the compiled kernels (sitl/rotors.py).
AF_ARM_LENGTH = 0  # L, m
AF_DRAG_MOMENT = 1  # k_m, m
AF_THRUST_MIN = 2  # per rotor, N
AF_THRUST_MAX = 3  # per rotor, N
AF_TIME_CONSTANT = 4  # s; 0 = instant rotors
AF_SIZE = 5


@dataclass(frozen=True)
class Airframe:
    """Rotor geometry and actuator figures of the seed's + quadrotor (SI units, body frame x fwd, y left, z up)."""

    arm_length_m: float = NANOPLUS_ARM_LENGTH_M
    drag_moment_m: float = HUMMINGBIRD_DRAG_MOMENT_M
    rotor_thrust_min_n: float = 0.0  # motors may stop (PX4 SIH: thrust = SIH_T_MAX * u, u in [0, 1])
    rotor_thrust_max_n: float = (
        NANOPLUS_THRUST_TO_WEIGHT * QuadrotorParams.mass_kg * GRAVITY_M_S2 / N_ROTORS
    )  # 2.5 * 0.18 kg * 9.8 m/s^2 / 4 = 1.1025 N
    time_constant_s: float = SIH_T_TAU_S

    def __post_init__(self) -> None:
        values = {
            "arm_length_m": self.arm_length_m,
            "drag_moment_m": self.drag_moment_m,
            "rotor_thrust_min_n": self.rotor_thrust_min_n,
            "rotor_thrust_max_n": self.rotor_thrust_max_n,
            "time_constant_s": self.time_constant_s,
        }
        for name, v in values.items():
            if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v):
                raise ValueError(f"airframe {name} must be a finite number, got {v!r}")
        if self.arm_length_m <= 0:
            raise ValueError("airframe arm_length_m must be positive")
        if self.drag_moment_m <= 0:
            raise ValueError("airframe drag_moment_m must be positive")
        if not 0 <= self.rotor_thrust_min_n < self.rotor_thrust_max_n:
            raise ValueError("airframe rotor thrust limits need 0 <= rotor_thrust_min_n < rotor_thrust_max_n")
        if self.time_constant_s < 0:
            raise ValueError("airframe time_constant_s must be >= 0 (0 = instant rotors)")

    @classmethod
    def ideal(cls) -> Airframe:
        """The default airframe with instant rotors (time constant 0 s: the lag is an exact pass-through)."""
        return cls(time_constant_s=0.0)

    def with_time_constant(self, time_constant_s: float) -> Airframe:
        """A copy with another rotor thrust time constant, s (0 = instant)."""
        return replace(self, time_constant_s=float(time_constant_s))

    @property
    def is_ideal(self) -> bool:
        """True when the rotors respond instantly (time constant 0 s)."""
        return self.time_constant_s == 0.0

    @property
    def max_total_thrust_n(self) -> float:
        """Collective thrust with every rotor at its maximum, N."""
        return N_ROTORS * self.rotor_thrust_max_n

    @property
    def max_roll_torque_n_m(self) -> float:
        """Largest body-x (or y) torque, one rotor of the pair at max and the other at min, N m."""
        return self.arm_length_m * (self.rotor_thrust_max_n - self.rotor_thrust_min_n)

    @property
    def max_yaw_torque_n_m(self) -> float:
        """Largest body-z torque, rotors 2 and 4 at max and 1 and 3 at min, N m."""
        return 2.0 * self.drag_moment_m * (self.rotor_thrust_max_n - self.rotor_thrust_min_n)

    def thrust_to_weight(self, mass_kg: float, gravity_m_s2: float = GRAVITY_M_S2) -> float:
        """Full-throttle collective thrust over the weight of a vehicle of mass_kg (dimensionless)."""
        return self.max_total_thrust_n / (mass_kg * gravity_m_s2)

    def packed(self) -> np.ndarray:
        """The array the compiled rotor kernels read (layout AF_*)."""
        a = np.zeros(AF_SIZE)
        a[AF_ARM_LENGTH] = self.arm_length_m
        a[AF_DRAG_MOMENT] = self.drag_moment_m
        a[AF_THRUST_MIN] = self.rotor_thrust_min_n
        a[AF_THRUST_MAX] = self.rotor_thrust_max_n
        a[AF_TIME_CONSTANT] = self.time_constant_s
        return a
