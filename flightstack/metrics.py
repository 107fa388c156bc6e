"""Tracking and control-effort figures of a batch run (the columns of the seed's Table 4.3 and more)."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from flightstack.control.common import wrap_pi_array
from flightstack.simulate import SimResult

#: Errors are judged "after settling" from this long after the start, or after the wind step, s.
SETTLE_S = 5.0


@dataclass
class RunMetrics:
    """Figures of one run; errors are reference minus vehicle, world z-up."""

    max_abs_error_m: list[float]
    max_abs_yaw_error_rad: float
    rms_error_m: float
    max_abs_error_after_settle_m: list[float]
    settle_from_s: float
    thrust_variation_n_per_s: float
    torque_variation_n_m_per_s: float
    saturation_s: float
    sim_seconds: float
    wall_seconds: float
    status: str

    def as_dict(self) -> dict:
        """JSON-ready dictionary."""
        return asdict(self)


def _finite_or_none(values):
    return [float(v) if math.isfinite(v) else None for v in values]


def run_metrics(result: SimResult, wind_step_s: float | None) -> RunMetrics:
    """Figures of a run; wind_step_s is when the wind started (None: no wind)."""
    err = result.reference_m - result.position_m
    yaw_err = wrap_pi_array(result.yaw_reference_rad - result.euler_rad[:, 2])
    t = result.time_s
    settle_from = SETTLE_S if wind_step_s is None else wind_step_s + SETTLE_S
    late = t >= settle_from
    duration = max(result.sim_seconds, 1e-9)
    cmd = result.command
    dt = float(t[1] - t[0]) if t.size > 1 else 1.0
    return RunMetrics(
        max_abs_error_m=_finite_or_none(np.abs(err).max(axis=0)),
        max_abs_yaw_error_rad=float(np.abs(yaw_err).max()),
        rms_error_m=float(np.sqrt(np.mean(np.sum(err * err, axis=1)))),
        max_abs_error_after_settle_m=_finite_or_none(np.abs(err[late]).max(axis=0)) if late.any()
        else [None, None, None],
        settle_from_s=settle_from,
        thrust_variation_n_per_s=float(np.abs(np.diff(cmd[:, 0])).sum() / duration),
        torque_variation_n_m_per_s=float(np.abs(np.diff(cmd[:, 1:4], axis=0)).sum() / duration),
        saturation_s=float(result.clipped.sum() * dt),
        sim_seconds=result.sim_seconds,
        wall_seconds=result.wall_seconds,
        status=result.status.name.lower(),
    )
