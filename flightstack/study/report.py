"""A study's summary per profile x controller x gain set (table, `summary.json`) and its figure (`errors.png`)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

#: Percentiles of the max error in the summary.
PERCENTILES = (50, 95)
#: The summary's and the figure's file names in the study folder.
SUMMARY_FILE = "summary.json"
FIGURE_FILE = "errors.png"
#: Figure size, inches, and resolution, dots per inch.
FIGURE_SIZE_IN = (9.0, 4.8)
FIGURE_DPI = 120
#: Floor of the log axis, m (a perfect run's error would not show on it).
LOG_FLOOR_M = 1e-5


def _group_key(row: dict) -> tuple[str, str, str]:
    return row["profile"], row["controller"], row["gains"]


def _stat(values: list[float], q: float | None = None) -> float | None:
    """A percentile (q) or the max of values; None when there are none."""
    if not values:
        return None
    arr = np.asarray(values, dtype=float)
    return float(arr.max() if q is None else np.percentile(arr, q))


def summarise(rows: list[dict], controllers: tuple[str, ...], gains: tuple[str, ...]) -> list[dict]:
    """One entry per profile x controller x gain set in the study's order: runs, diverged %, p50 / p95 / max of the
    max error (m) and the median RMS error (m) over the runs that did not diverge, the median control effort
    (total variation of the thrust, N/s, and of the torques, N m/s) and the median time in saturation (s)."""
    groups: dict[tuple[str, str, str], list[dict]] = {}
    for row in rows:
        groups.setdefault(_group_key(row), []).append(row)
    order = {name: i for i, name in enumerate(controllers)}
    gain_order = {name: i for i, name in enumerate(gains)}
    out = []
    for key in sorted(groups, key=lambda k: (k[0], order.get(k[1], len(order)), gain_order.get(k[2], len(gains)))):
        members = groups[key]
        ok = [r for r in members if not r["diverged"]]
        max_err = [r["max_error_m"] for r in ok]
        entry = {"profile": key[0], "controller": key[1], "gains": key[2], "runs": len(members),
                 "diverged": len(members) - len(ok), "diverged_pct": 100.0 * (len(members) - len(ok)) / len(members)}
        for q in PERCENTILES:
            entry[f"max_error_p{q}_m"] = _stat(max_err, q)
        entry["max_error_max_m"] = _stat(max_err)
        entry["rms_error_p50_m"] = _stat([r["rms_error_m"] for r in ok], 50)
        entry["thrust_variation_p50_n_per_s"] = _stat([r["thrust_variation_n_per_s"] for r in members], 50)
        entry["torque_variation_p50_n_m_per_s"] = _stat([r["torque_variation_n_m_per_s"] for r in members], 50)
        entry["saturation_p50_s"] = _stat([r["saturation_s"] for r in members], 50)
        out.append(entry)
    return out


def _cell(value: float | None, width: int) -> str:
    return ("-" if value is None or not math.isfinite(value) else f"{value:.3g}").rjust(width)


def format_summary(summary: list[dict]) -> str:
    """The summary as a text table (errors to the truth over the runs that did not diverge)."""
    lines = ["max error = largest |reference - truth| of any axis over the flight, m; p50 / p95 / max and the "
             "median RMS over the runs that did not diverge; TV = median total variation per second of the thrust "
             "(N/s) and torques (N m/s); sat = median time with a clipped command, s", "",
             f"{'profile':<8}{'ctrl':<5}{'gains':<14}{'runs':>6}{'div %':>7}{'p50 m':>9}{'p95 m':>9}{'max m':>9}"
             f"{'RMS m':>9}{'TV u1':>9}{'TV tau':>9}{'sat s':>8}"]
    for e in summary:
        gains = e["gains"] if len(e["gains"]) <= 13 else "..." + e["gains"][-10:]
        lines.append(f"{e['profile']:<8}{e['controller']:<5}{gains:<14}{e['runs']:>6}{e['diverged_pct']:>7.1f}"
                     f"{_cell(e['max_error_p50_m'], 9)}{_cell(e['max_error_p95_m'], 9)}"
                     f"{_cell(e['max_error_max_m'], 9)}{_cell(e['rms_error_p50_m'], 9)}"
                     f"{_cell(e['thrust_variation_p50_n_per_s'], 9)}{_cell(e['torque_variation_p50_n_m_per_s'], 9)}"
                     f"{_cell(e['saturation_p50_s'], 8)}")
    return "\n".join(lines)


def write_summary(out: Path, summary: list[dict], manifest: dict) -> Path:
    """summary.json in the study folder: the study's manifest and the summary's entries."""
    path = out / SUMMARY_FILE
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps({"study": manifest, "summary": summary}, indent=2) + "\n", encoding="utf-8")
    tmp.replace(path)
    return path


def draw_figure(out: Path, rows: list[dict], summary: list[dict]) -> Path:
    """errors.png: box plots of the max error (log scale) per controller and gain set, the diverged share under
    each label."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    data, labels = [], []
    for e in summary:
        values = [max(r["max_error_m"], LOG_FLOOR_M) for r in rows
                  if _group_key(r) == (e["profile"], e["controller"], e["gains"]) and not r["diverged"]]
        data.append(values or [math.nan])
        labels.append(f"{e['controller'].upper()}\n{e['gains']}\n{e['diverged_pct']:.0f}% div.")
    profiles = sorted({e["profile"] for e in summary})
    fig, ax = plt.subplots(figsize=FIGURE_SIZE_IN)
    ax.boxplot(data, whis=(5, 95), showfliers=True)
    ax.set_xticks(range(1, len(labels) + 1), labels, fontsize=8)
    ax.set_yscale("log")
    ax.set_ylabel("max |reference - truth| over the flight, m")
    ax.set_title(f"profile {', '.join(profiles)}: max tracking error of the runs that did not diverge "
                 "(box: quartiles, whiskers: 5-95 %)", fontsize=9)
    ax.grid(True, which="both", axis="y", alpha=0.3)
    fig.tight_layout()
    path = out / FIGURE_FILE
    tmp = path.with_name(path.stem + ".tmp.png")
    fig.savefig(tmp, dpi=FIGURE_DPI)
    plt.close(fig)
    tmp.replace(path)
    return path


__all__ = ["draw_figure", "format_summary", "summarise", "write_summary"]
