"""The simulation clock: the vehicle's only clock, counted in whole microseconds so it never drifts."""

from __future__ import annotations


class SimClock:
    """Simulation time advanced in fixed ticks of `step_us` microseconds."""

    def __init__(self, step_us: int = 1000) -> None:
        if isinstance(step_us, bool) or int(step_us) != step_us or step_us <= 0:
            raise ValueError("clock step must be a positive whole number of microseconds")
        self.step_us = int(step_us)
        self.ticks = 0

    @property
    def time_us(self) -> int:
        """Sim time since boot, us."""
        return self.ticks * self.step_us

    @property
    def time_s(self) -> float:
        """Sim time since boot, s."""
        return self.time_us * 1e-6

    @property
    def step_s(self) -> float:
        """Length of one tick, s."""
        return self.step_us * 1e-6

    def advance(self) -> None:
        """Move on by one tick."""
        self.ticks += 1
