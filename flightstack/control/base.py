"""The inner-loop interface every controller module implements, and the wrapper that runs one.

A controller module (one file in this package, see `template.py`) declares:

- ``NAME``: the selector (``pd``, ``smc``, ``bsc``) and ``TITLE``;
- ``GAINS``: a :class:`GainTable`, every gain with its seed value, our tuned value, unit and meaning;
- ``MEMORY_SIZE``: how many floats of internal state (integrators, observer) the law keeps;
- ``law(obs, ref, gains, model, mem, dt, out)``: a numba-compiled pure function. ``obs`` is the vehicle
  state (layout ``sitl.dynamics.O_*``), ``ref`` the reference (``flightstack.reference.layout.R_*``),
  ``gains`` the packed gain vector, ``model`` the controller's nominal vehicle model (``sitl.params.P_*``),
  ``mem`` its memory, ``dt`` the control period in s. It writes ``out = [u1 (N), tau_x, tau_y, tau_z
  (N m, body)]`` and touches nothing else. World frame z-up.
- ``attitude_law(obs, aref, gains, model, mem, dt, out)``: the same inner loop, its own law and gains, on an
  attitude reference instead of a position one (``flightstack.reference.layout.A_*``: commanded ZXY angles with
  their rate / acceleration feed-forward, or body rates when ``A_RATE_ONLY`` is 1, and the collective thrust
  ``A_THRUST`` in N), bypassing the position loop (SET_ATTITUDE_TARGET in OFFBOARD, the stick modes). Same
  output, same purity (no I/O, no clock).
- ``attitude_torques(obs, att, gains, model, exact, out)`` and ``rate_torques(obs, rate_c, gains, model, exact,
  out)``: the compiled pieces both laws share, writing body torques into ``out[1:4]``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from types import ModuleType

import numpy as np

from flightstack.reference.layout import A_SIZE, R_SIZE
from sitl.dynamics import O_SIZE
from sitl.params import QuadrotorParams

#: seed: the thesis's published gains; tuned: our optimum on the seed's ideal model; robust: tuned across the
#: realistic profiles (lab and field at once, the search before `flightstack tune`), the tuned set with the searched
#: gains replaced.
GAIN_SETS = ("seed", "tuned", "robust")


@dataclass(frozen=True)
class Gain:
    """One gain: name, published (seed) value, our tuned value, unit, meaning, and the allowed range."""

    name: str
    seed: float
    tuned: float
    unit: str
    description: str
    minimum: float = 0.0
    maximum: float = 1e6


class GainTable:
    """The ordered gains of one controller; the packed vector follows this order. `robust` names the gains whose
    robust value differs from the tuned one (the others are the tuned set's)."""

    def __init__(self, gains: list[Gain], robust: dict[str, float] | None = None) -> None:
        names = [g.name for g in gains]
        if len(set(names)) != len(names):
            raise ValueError("duplicate gain names")
        self.gains = tuple(gains)
        self.index = {g.name: i for i, g in enumerate(gains)}
        self.robust = dict(robust or {})
        unknown = set(self.robust) - set(self.index)
        if unknown:
            raise ValueError(f"robust values for unknown gains {sorted(unknown)}")

    def __len__(self) -> int:
        return len(self.gains)

    def values(self, gain_set: str) -> dict[str, float]:
        """The named values of one gain set (``seed``, ``tuned`` or ``robust``)."""
        if gain_set not in GAIN_SETS:
            raise ValueError(f"unknown gain set {gain_set!r} (choose from {', '.join(GAIN_SETS)})")
        if gain_set == "robust":
            values = {g.name: float(g.tuned) for g in self.gains}
            values.update({k: float(v) for k, v in self.robust.items()})
            return values
        return {g.name: float(getattr(g, gain_set)) for g in self.gains}

    def pack(self, values: dict[str, float]) -> np.ndarray:
        """The packed gain vector from named values; every gain must be given, finite and in range."""
        missing = set(self.index) - set(values)
        unknown = set(values) - set(self.index)
        if missing or unknown:
            raise ValueError(f"gains missing {sorted(missing)} / unknown {sorted(unknown)}")
        out = np.zeros(len(self.gains))
        for g in self.gains:
            v = float(values[g.name])
            if not math.isfinite(v) or not g.minimum <= v <= g.maximum:
                raise ValueError(f"gain {g.name}={v} outside [{g.minimum}, {g.maximum}]")
            out[self.index[g.name]] = v
        return out


class Controller:
    """One inner loop with its gains and memory: ``update(obs, ref, dt) -> [u1, tau_x, tau_y, tau_z]``."""

    def __init__(self, module: ModuleType, gains: dict[str, float] | str = "tuned",
                 model: QuadrotorParams | None = None) -> None:
        self.module = module
        self.name: str = module.NAME
        self.table: GainTable = module.GAINS
        values = self.table.values(gains) if isinstance(gains, str) else gains
        self.gain_values = dict(values)
        self.gains = self.table.pack(values)
        self.model = (model or QuadrotorParams()).packed()
        self.mem = np.zeros(module.MEMORY_SIZE)
        self._out = np.zeros(4)

    def reset(self) -> None:
        """Forget integrators and observer state."""
        self.mem[:] = 0.0

    def set_gains(self, values: dict[str, float]) -> None:
        """Replace some gains (named); the memory is kept, so the command does not jump."""
        merged = dict(self.gain_values)
        merged.update(values)
        self.gains = self.table.pack(merged)
        self.gain_values = merged

    def update(self, obs: np.ndarray, ref: np.ndarray, dt_s: float) -> np.ndarray:
        """Command [u1 N, tau_x, tau_y, tau_z N m] for observation obs (O_*) and reference ref (R_*)."""
        if obs.shape != (O_SIZE,) or ref.shape != (R_SIZE,):
            raise ValueError("observation or reference has the wrong shape")
        self.module.law(obs, ref, self.gains, self.model, self.mem, float(dt_s), self._out)
        return self._out.copy()

    def update_attitude(self, obs: np.ndarray, aref: np.ndarray, dt_s: float) -> np.ndarray:
        """Command [u1 N, tau_x, tau_y, tau_z N m] for observation obs (O_*) and attitude reference aref (A_*)."""
        if obs.shape != (O_SIZE,) or aref.shape != (A_SIZE,):
            raise ValueError("observation or attitude reference has the wrong shape")
        self.module.attitude_law(obs, aref, self.gains, self.model, self.mem, float(dt_s), self._out)
        return self._out.copy()
