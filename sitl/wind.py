"""Wind fields in the seed's z-up world frame: none, constant, or a step at a time T (sim seconds)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

# Packed layout: [t_step_s, before (3), after (3)]; the wind is `before` for t < t_step_s, else `after`.
W_T_STEP = 0
W_BEFORE = 1
W_AFTER = 4
W_SIZE = 7


@dataclass(frozen=True)
class WindField:
    """A piecewise-constant wind: `before_m_s` until `step_time_s`, then `after_m_s` (world z-up, m/s)."""

    before_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    after_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    step_time_s: float = math.inf

    def __post_init__(self) -> None:
        values = (*self.before_m_s, *self.after_m_s)
        if len(self.before_m_s) != 3 or len(self.after_m_s) != 3:
            raise ValueError("wind vectors need three components (x, y, z in m/s)")
        if not all(math.isfinite(v) for v in values):
            raise ValueError("wind components must be finite numbers")
        if math.isnan(self.step_time_s) or self.step_time_s < 0:
            raise ValueError("wind step time must be a non-negative number of seconds")

    @classmethod
    def none(cls) -> WindField:
        """No wind."""
        return cls()

    @classmethod
    def constant(cls, velocity_m_s: tuple[float, float, float]) -> WindField:
        """The same wind from t = 0 (world z-up, m/s)."""
        v = tuple(float(c) for c in velocity_m_s)
        return cls(before_m_s=v, after_m_s=v, step_time_s=0.0)

    @classmethod
    def step(cls, velocity_m_s: tuple[float, float, float], at_s: float) -> WindField:
        """Calm until at_s, then velocity_m_s (world z-up, m/s)."""
        return cls(after_m_s=tuple(float(c) for c in velocity_m_s), step_time_s=float(at_s))

    @classmethod
    def seed_step(cls) -> WindField:
        """The seed's disturbance: a (5, 5, 5) m/s step at t = 25 s."""
        return cls.step((5.0, 5.0, 5.0), 25.0)

    @property
    def is_calm(self) -> bool:
        """True when the wind is zero at all times."""
        return not any(self.before_m_s) and not any(self.after_m_s)

    def at(self, t_s: float) -> np.ndarray:
        """Wind velocity at sim time t_s, world z-up, m/s."""
        return np.array(self.after_m_s if t_s >= self.step_time_s else self.before_m_s, dtype=float)

    def packed(self) -> np.ndarray:
        """The array the compiled kernels read (layout W_*)."""
        w = np.zeros(W_SIZE)
        w[W_T_STEP] = self.step_time_s
        w[W_BEFORE : W_BEFORE + 3] = self.before_m_s
        w[W_AFTER : W_AFTER + 3] = self.after_m_s
        return w


@njit(cache=True)
def wind_component(wind: np.ndarray, t: float, axis: int) -> float:
    """One component (axis 0..2, world z-up, m/s) of a packed wind field at sim time t (s)."""
    if t >= wind[W_T_STEP]:
        return wind[W_AFTER + axis]
    return wind[W_BEFORE + axis]
