"""Physical parameters of the simulated quadrotor (seed thesis Table 1.1) and their packed array form."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: Gravitational acceleration used everywhere in the project, m/s^2 (the seed's value, Table 1.1).
GRAVITY_M_S2 = 9.8

#: Inertia matrix of Table 1.1 in the body frame, kg m^2 (note the Ixz = 2.55e-6 product of inertia).
SEED_INERTIA_KG_M2 = (
    (0.00025, 0.0, 2.55e-6),
    (0.0, 0.000232, 0.0),
    (2.55e-6, 0.0, 0.0003738),
)

# Layout of the packed plant-parameter array handed to the compiled kernels.
P_MASS = 0
P_GRAVITY = 1
P_KDRAG = 2
P_U1_MIN = 3
P_U1_MAX = 4
P_TAU_MAX = 5  # 3 entries: body x, y, z
P_INERTIA = 8  # 9 entries, row-major
P_INERTIA_INV = 17  # 9 entries, row-major
P_SIZE = 26


@dataclass(frozen=True)
class QuadrotorParams:
    """Rigid-body, drag and actuator-limit parameters of the plant (SI units, body frame for inertia)."""

    mass_kg: float = 0.18
    inertia_kg_m2: tuple[tuple[float, float, float], ...] = SEED_INERTIA_KG_M2
    gravity_m_s2: float = GRAVITY_M_S2
    drag_n_s_per_m: float = 0.05
    thrust_min_n: float = 0.0
    thrust_max_n: float = 4.0 * 0.18 * GRAVITY_M_S2
    torque_max_n_m: tuple[float, float, float] = (0.1, 0.1, 0.1)

    def __post_init__(self) -> None:
        inertia = np.asarray(self.inertia_kg_m2, dtype=float)
        checks = {
            "mass_kg": self.mass_kg > 0,
            "gravity_m_s2": self.gravity_m_s2 > 0,
            "drag_n_s_per_m": self.drag_n_s_per_m >= 0,
            "thrust limits": 0 <= self.thrust_min_n < self.thrust_max_n,
            "torque_max_n_m": len(self.torque_max_n_m) == 3
            and all(t > 0 and math.isfinite(t) for t in self.torque_max_n_m),
        }
        for name, ok in checks.items():
            if not ok:
                raise ValueError(f"invalid quadrotor parameter {name}")
        values = [self.mass_kg, self.gravity_m_s2, self.drag_n_s_per_m, self.thrust_min_n, self.thrust_max_n]
        if not all(math.isfinite(v) for v in values) or not np.all(np.isfinite(inertia)):
            raise ValueError("quadrotor parameters must be finite")
        if inertia.shape != (3, 3) or not np.allclose(inertia, inertia.T):
            raise ValueError("inertia must be a symmetric 3x3 matrix")
        if np.any(np.linalg.eigvalsh(inertia) <= 0):
            raise ValueError("inertia must be positive definite")

    @property
    def inertia(self) -> np.ndarray:
        """Inertia matrix, kg m^2, body frame."""
        return np.asarray(self.inertia_kg_m2, dtype=float)

    @property
    def hover_thrust_n(self) -> float:
        """Thrust that balances gravity, N."""
        return self.mass_kg * self.gravity_m_s2

    def packed(self) -> np.ndarray:
        """The parameter array the compiled kernels read (layout P_*)."""
        p = np.zeros(P_SIZE)
        p[P_MASS] = self.mass_kg
        p[P_GRAVITY] = self.gravity_m_s2
        p[P_KDRAG] = self.drag_n_s_per_m
        p[P_U1_MIN] = self.thrust_min_n
        p[P_U1_MAX] = self.thrust_max_n
        p[P_TAU_MAX : P_TAU_MAX + 3] = self.torque_max_n_m
        p[P_INERTIA : P_INERTIA + 9] = self.inertia.ravel()
        p[P_INERTIA_INV : P_INERTIA_INV + 9] = np.linalg.inv(self.inertia).ravel()
        return p
