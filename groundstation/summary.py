"""Flight metrics from a track, and the same metrics recomputed from a ground-station Rerun log (.rrd).

One function, `metrics_from_track`, computes the figures both live (from `FlightRecorder.track()`) and after the
flight (`summarize(path)`, from the logged data alone), so the two agree exactly: the recorder keeps its live
positions rounded to float32, as Rerun stores them, and its times as integer nanoseconds, as the file does.

Cross-track error: the distance of each position (local NED, m) to the analytic helix curve, which sits in the
simulator's z-up ENU world centred on home and is converted with `flightstack.frames.enu_to_ned`. The curve is
sampled densely (<= 2 mm spacing), a cKDTree finds the nearest sample and the distance is refined to the two
polyline segments next to it, so sampling costs well under a micrometre.

The helix window (`helix_window_from_events`) is chosen from what the recorder logs, first rule that applies:

1. markers: `FlightRecorder.mark_helix_start` / `mark_helix_end` (TextLog "helix start" / "helix end" on
   `status/helix`): from the first start marker to the first end marker after it (open if none);
2. mission items: with `helix_items=(first_seq, last_seq)` in the metadata, from MISSION_ITEM_REACHED(first_seq)
   to the first MISSION_ITEM_REACHED(last_seq) after it (open if not reached); for
   `groundstation.mission.helix_mission(helix, home, points)` that is `(2, points + 1)`;
3. modes: the first armed stretch in the mode that flies the helix (OFFBOARD for via "offboard", AUTO.MISSION
   for via "mission", either otherwise), up to the next logged mode change (open if none);
4. otherwise the whole track (window None).

A window is (t_start_s, t_end_s) with None for an open end; samples with t_start <= t <= t_end count.

Estimate and ground truth. The vehicle's telemetry (LOCAL_POSITION_NED, logged as `world/path`) is its estimate:
what it believes and flies on. On a realistic vehicle profile (`flightstack run --profile lab|field`) the simulated
truth comes only as HIL_STATE_QUATERNION, which the recorder logs, converted to the same local NED frame, as
`world/truth_path` (and the pose `world/truth`). `flight_metrics` computes both sets of figures over the same
helix window with the same `metrics_from_track`:

- the estimate keeps the plain keys (samples, duration_s, max_cross_track_m, rms_cross_track_m, ...): their names
  and meaning are unchanged, so a log without truth summarizes as before;
- the truth's figures are the same keys prefixed with `truth_` (truth_samples, truth_duration_s,
  truth_t_start_s, truth_t_end_s, truth_max_cross_track_m, truth_rms_cross_track_m, truth_mean_cross_track_m and,
  off a mission, truth_max_time_indexed_m / truth_rms_time_indexed_m), None (samples 0) without truth;
- truth_logged: whether the log holds any truth sample; truth_status: the ground station's one line on
  `status/truth` about the truth stream (asked for and accepted, refused, or accepted but never sent), None in
  logs written before it existed.
"""

from __future__ import annotations

import json
import math
import re
import warnings
from dataclasses import fields
from functools import lru_cache
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from flightstack import frames
from flightstack.reference.helix import Helix
from flightstack.reference.layout import R_POS

__all__ = [
    "LOG_FORMAT",
    "cross_track_m",
    "helix_from_meta",
    "helix_reference_ned",
    "helix_window_from_events",
    "flight_figures",
    "flight_metrics",
    "has_helix",
    "metrics_from_track",
    "mission_helix_items",
    "read_log",
    "summarize",
]

#: The `format` value of the metadata document the recorder writes on `meta`.
LOG_FORMAT = "flightstack-groundstation/1"
#: Largest spacing (m) of the dense helix samples used for the cross-track distance.
CURVE_SPACING_M = 0.002

# Text formats shared with groundstation.recorder (it writes them, read_log parses them).
MODE_TEXT = "{mode} {state}"  # state: "armed" / "disarmed"
REACHED_TEXT = "mission item {seq} reached"
HELIX_START_TEXT = "helix start"
HELIX_END_TEXT = "helix end"
_REACHED_RE = re.compile(r"mission item (\d+) reached")

# Entity paths (without the leading '/' that the reader adds).
E_META = "meta"
E_PATH = "world/path"
E_REFERENCE = "world/reference"
E_THRUST = "control/thrust_n"
E_TORQUE = "control/torque_n_m"
E_MODE = "status/mode"
E_TEXT = "status/text"
E_MISSION = "status/mission"
E_HELIX = "status/helix"
E_TRUTH = "world/truth"
E_TRUTH_PATH = "world/truth_path"
E_TRUTH_STATUS = "status/truth"
E_ERRORS = "errors/cross_track_m"
E_TRUTH_ERRORS = "errors/truth/cross_track_m"
E_VEHICLE = "world/vehicle"
E_SETPOINT = "world/setpoint"
E_POSITION = "position/ned"
E_SETPOINT_SERIES = "setpoint/ned"
E_TRUTH_SERIES = "truth/ned"
E_ATTITUDE = "attitude"  # /roll, /pitch, /yaw
E_RATES = "rates"  # /p, /q, /r
E_BATTERY_VOLTAGE = "battery/voltage_v"
E_BATTERY_REMAINING = "battery/remaining"
E_IMPORT = "status/import"  # groundstation import: what was not converted, and damage
#: Prefix of the truth's figures in a summary (flight_metrics).
TRUTH_PREFIX = "truth_"

Window = tuple[float | None, float | None]


# ---------------------------------------------------------------------------------------------------------------
# Metrics
# ---------------------------------------------------------------------------------------------------------------


def helix_reference_ned(helix: Helix | None, n: int = 2000) -> np.ndarray:
    """n points (n x 3) of the analytic helix in local NED metres (the helix is centred on home); none (0 x 3) for
    helix None (an imported flight that flew no helix)."""
    if helix is None:
        return np.zeros((0, 3))
    return frames.enu_to_ned(helix.curve(n))


@lru_cache(maxsize=16)
def _dense_curve(helix: Helix) -> tuple[np.ndarray, cKDTree]:
    coarse = helix.curve(2000)
    length = float(np.linalg.norm(np.diff(coarse, axis=0), axis=1).sum())
    n = int(min(2_000_000, max(4000, math.ceil(length / CURVE_SPACING_M) + 1)))
    curve = helix_reference_ned(helix, n)
    return curve, cKDTree(curve)


def cross_track_m(positions_ned_m: np.ndarray, helix: Helix) -> np.ndarray:
    """Distance (m) of each NED position (N x 3) to the analytic helix curve."""
    p = np.asarray(positions_ned_m, dtype=float).reshape(-1, 3)
    if p.shape[0] == 0:
        return np.zeros(0)
    curve, tree = _dense_curve(helix)
    _, k = tree.query(p)
    best = np.full(p.shape[0], np.inf)
    last = curve.shape[0] - 2
    for j in (np.clip(k - 1, 0, last), np.clip(k, 0, last)):
        a, ab = curve[j], curve[j + 1] - curve[j]
        u = np.clip(np.einsum("ij,ij->i", p - a, ab) / np.einsum("ij,ij->i", ab, ab), 0.0, 1.0)
        best = np.minimum(best, np.linalg.norm(p - (a + u[:, None] * ab), axis=1))
    return best


def metrics_from_track(times_s, positions_ned_m, helix: Helix, helix_window: Window | None = None) -> dict:
    """Tracking figures of a flown track against the analytic helix.

    times_s (N,) sim seconds, positions_ned_m (N x 3) local NED m; helix_window (t_start_s, t_end_s) or None
    (None ends are open) selects the samples. Returns samples, duration_s (first to last selected sample),
    t_start_s / t_end_s of the selection, max / rms / mean cross-track (m); with a window start also the
    time-indexed error (distance to the helix reference at t - t_start) max / rms. Figures are None without
    samples. The result does not depend on the order of the samples.
    """
    t = np.asarray(times_s, dtype=float).reshape(-1)
    p = np.asarray(positions_ned_m, dtype=float).reshape(-1, 3)
    if t.shape[0] != p.shape[0]:
        raise ValueError(f"{t.shape[0]} times for {p.shape[0]} positions")
    order = np.lexsort((p[:, 2], p[:, 1], p[:, 0], t))
    t, p = t[order], p[order]
    start, end = helix_window if helix_window is not None else (None, None)
    keep = np.isfinite(t) & np.all(np.isfinite(p), axis=1)
    if start is not None:
        keep &= t >= start
    if end is not None:
        keep &= t <= end
    t, p = t[keep], p[keep]
    out = {
        "samples": int(t.shape[0]),
        "duration_s": float(t[-1] - t[0]) if t.shape[0] else 0.0,
        "t_start_s": float(t[0]) if t.shape[0] else None,
        "t_end_s": float(t[-1]) if t.shape[0] else None,
        "helix_window_s": None if helix_window is None else [start, end],
        "max_cross_track_m": None,
        "rms_cross_track_m": None,
        "mean_cross_track_m": None,
        "max_time_indexed_m": None,
        "rms_time_indexed_m": None,
    }
    if not t.shape[0]:
        return out
    d = cross_track_m(p, helix)
    out["max_cross_track_m"] = float(d.max())
    out["rms_cross_track_m"] = float(np.sqrt(np.mean(d * d)))
    out["mean_cross_track_m"] = float(d.mean())
    if start is not None:
        ref = frames.enu_to_ned(helix.sample(t - start)[:, R_POS:R_POS + 3])
        e = np.linalg.norm(p - ref, axis=1)
        out["max_time_indexed_m"] = float(e.max())
        out["rms_time_indexed_m"] = float(np.sqrt(np.mean(e * e)))
    return out


def flight_metrics(times_s, positions_ned_m, truth_times_s, truth_positions_ned_m, helix: Helix,
                   helix_window: Window | None, via: str = "", truth_status: str | None = None) -> dict:
    """The summary's figures: the estimate's metrics_from_track (local NED m, sim s) plus the truth's, prefixed.

    Both tracks (N x 3 and M x 3, local NED m; times sim s) are measured over the same helix_window; a mission
    ("mission" in via) has no time-indexed error (it is not flown on the helix's clock). The keys are those of the
    module docstring (estimate unprefixed, truth with TRUTH_PREFIX, truth_logged, truth_status).
    """
    mission = via == "mission"
    out = metrics_from_track(times_s, positions_ned_m, helix, helix_window)
    truth = metrics_from_track(truth_times_s, truth_positions_ned_m, helix, helix_window)
    for key, value in truth.items():
        if key != "helix_window_s":
            out[TRUTH_PREFIX + key] = value
    if mission:
        out = {k: v for k, v in out.items() if "time_indexed" not in k}
    out["truth_logged"] = bool(np.asarray(truth_times_s).size)
    out["truth_status"] = truth_status
    return out


def mission_helix_items(points: int | None = None) -> tuple[int, int]:
    """(first, last) seq of the helix waypoints of groundstation.mission.helix_mission(helix, home, points)."""
    from groundstation.mission import DEFAULT_POINTS

    n = DEFAULT_POINTS if points is None else int(points)
    return 2, n + 1


def helix_window_from_events(mode_changes, reached, markers, helix_items=None, via: str = "") -> tuple[Window | None,
                                                                                                         str]:
    """(window, rule) by the rules of the module docstring.

    mode_changes: [(t_s, mode, armed)] as logged (only changes); reached: [(t_s, seq)]; markers: [(t_s, "start" |
    "end")]; helix_items: (first_seq, last_seq) or None; via: the recorder's `via`. rule is "markers",
    "mission items", "mode" or "all".
    """
    starts = [t for t, kind in markers if kind == "start"]
    if starts:
        t0 = starts[0]
        ends = [t for t, kind in markers if kind == "end" and t >= t0]
        return (t0, ends[0] if ends else None), "markers"
    if helix_items is not None:
        first, last = int(helix_items[0]), int(helix_items[1])
        t0 = next((t for t, seq in reached if seq == first), None)
        if t0 is not None:
            t1 = next((t for t, seq in reached if seq == last and t >= t0), None)
            return (t0, t1), "mission items"
    v = (via or "").lower()
    wanted = {"OFFBOARD"} if "offboard" in v else {"AUTO.MISSION"} if "mission" in v else {"OFFBOARD", "AUTO.MISSION"}
    for i, (t, mode, armed) in enumerate(mode_changes):
        if armed and mode in wanted:
            return (t, mode_changes[i + 1][0] if i + 1 < len(mode_changes) else None), "mode"
    return None, "all"


# ---------------------------------------------------------------------------------------------------------------
# Reading a log back
# ---------------------------------------------------------------------------------------------------------------


def helix_from_meta(meta: dict) -> Helix:
    """The Helix stored in the metadata (ValueError if absent or invalid)."""
    params = meta.get("helix")
    if not isinstance(params, dict):
        raise ValueError("the log's metadata has no helix parameters")
    names = {f.name for f in fields(Helix)}
    try:
        return Helix(**{k: float(v) for k, v in params.items() if k in names})
    except (TypeError, ValueError) as exc:
        raise ValueError(f"the log's helix parameters are invalid: {exc}") from None


def _ns(col) -> np.ndarray:
    import pyarrow as pa

    return np.asarray(col.cast(pa.int64()).to_numpy(zero_copy_only=False), dtype=np.int64)


def _tables(path: Path) -> tuple[dict, bool]:
    """{entity path without '/': pyarrow Table sorted by sim_time (static chunks: 'static:' prefix)}, footer."""
    import pyarrow as pa
    import rerun as rr

    if not path.is_file():
        raise ValueError(f"Rerun log {path} not found" if not path.exists() else f"{path} is not a file")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            chunks = list(rr.chunk.RrdReader(str(path)).stream().collect().stream().to_chunks())
        except Exception as exc:  # the reader raises ValueError / RuntimeError with its own message
            raise ValueError(f"cannot read Rerun log {path}: {exc}") from None
    footer = not any("no footer" in str(w.message) for w in caught)
    batches: dict[str, list] = {}
    for c in chunks:
        key = ("static:" if c.is_static else "") + c.entity_path.lstrip("/")
        batches.setdefault(key, []).append(c.to_record_batch())
    out = {}
    for key, group in batches.items():
        try:
            table = pa.Table.from_batches(group)
        except pa.ArrowInvalid:  # different component sets on one entity: unify the schemas
            table = pa.concat_tables([pa.Table.from_batches([b]) for b in group], promote_options="default")
        if "sim_time" in table.column_names:
            table = table.sort_by([("sim_time", "ascending"), ("rerun.controls.RowId", "ascending")])
        out[key] = table
    return out, footer


def _vectors(table, column: str) -> tuple[np.ndarray, np.ndarray]:
    """(sim ns, N x 3 float64) of a one-point-per-row column such as Points3D:positions."""
    col = table[column].combine_chunks()
    mask = np.asarray(col.is_valid().to_numpy(zero_copy_only=False), dtype=bool)
    t = _ns(table["sim_time"])[mask]
    values = col.drop_null() if mask.size and not mask.all() else col
    flat = values.flatten().flatten().to_numpy(zero_copy_only=False)
    return t, np.asarray(flat, dtype=np.float32).astype(np.float64).reshape(-1, 3)


def _scalars(table) -> tuple[np.ndarray, np.ndarray]:
    """(sim s, N x k values) of a Scalars entity."""
    col = table["Scalars:scalars"].combine_chunks()
    mask = np.asarray(col.is_valid().to_numpy(zero_copy_only=False), dtype=bool)
    t = _ns(table["sim_time"])[mask] / 1e9
    values = col.drop_null() if mask.size and not mask.all() else col
    flat = np.asarray(values.flatten().to_numpy(zero_copy_only=False), dtype=np.float64)
    k = flat.size // max(1, t.size)
    return t, flat.reshape(t.size, k) if t.size else flat.reshape(0, max(k, 1))


def _texts(table) -> list[tuple[float, str, str]]:
    if "TextLog:text" not in table.column_names:
        return []
    t = _ns(table["sim_time"]) / 1e9
    texts = table["TextLog:text"].to_pylist()
    levels = table["TextLog:level"].to_pylist() if "TextLog:level" in table.column_names else [None] * len(texts)
    return [(float(ti), tx[0], (lv or [""])[0]) for ti, tx, lv in zip(t, texts, levels, strict=True) if tx]


def parse_mode_text(text: str) -> tuple[str, bool] | None:
    """(mode, armed) of a status/mode text, None if it is not one."""
    mode, _, state = text.rpartition(" ")
    if not mode or state not in ("armed", "disarmed"):
        return None
    return mode, state == "armed"


def read_log(path) -> dict:
    """A ground-station .rrd read back with Rerun's reader; ValueError if missing, corrupt or not ours.

    Returns a dict (entity paths without the leading '/'):
      meta: the metadata document (controller, via, helix parameters, helix_items, ...);
      times_s (N,), positions_ned_m (N x 3, float32 values as float64): `world/path` on sim_time, sorted;
      wall_time_s (N,): the same samples on wall_time (NaN if absent);
      truth_times_s (M,), truth_positions_ned_m (M x 3): the ground truth `world/truth_path` (empty if absent);
      truth_status: the last `status/truth` text (None if absent);
      reference_ned_m (M x 3): `world/reference`;
      control: {times_s, thrust_n (N,), torque_times_s, torque_n_m (N x 3)};
      series: {entity: (times_s, values N x k)} for every Scalars entity;
      mode_changes [(t_s, mode, armed)], reached [(t_s, seq)], helix_markers [(t_s, "start" | "end")],
      texts {entity: [(t_s, text, level)]} for every TextLog entity;
      complete: False when the file has no footer (the writer was killed; the data read so far is returned).
    """
    path = Path(path)
    tables, footer = _tables(path)
    return _read(tables, footer, path)


def swarm_entity(system_id: int, path: str) -> str:
    """Where a single vehicle's entity goes in a swarm's recording: world/X -> world/vehicles/<id>/X (the 3D
    scene), anything else -> vehicles/<id>/<path> (time series, status); `world` itself is shared."""
    p = path.lstrip("/")
    if p == "world":
        return p
    if p.startswith("world/"):
        return f"world/vehicles/{system_id}/{p[len('world/'):]}"
    return f"vehicles/{system_id}/{p}"


def _vehicle_tables(tables: dict, system_id: int) -> dict:
    """A swarm log's tables of one vehicle, under the single-vehicle entity paths (the inverse of swarm_entity)."""
    scene, own = f"world/vehicles/{system_id}/", f"vehicles/{system_id}/"
    out = {}
    for key, table in tables.items():
        static = "static:" if key.startswith("static:") else ""
        name = key[len(static):]
        if name.startswith(scene):
            out[static + "world/" + name[len(scene):]] = table
        elif name.startswith(own):
            out[static + name[len(own):]] = table
    return out


def swarm_ids(path) -> list[int] | None:
    """The system ids of a swarm log (groundstation fly --vehicles), None for a single vehicle's log."""
    tables, _ = _tables(Path(path))
    return _swarm_ids(tables)


def _swarm_ids(tables: dict) -> list[int] | None:
    meta_table = tables.get("static:" + E_META)
    if meta_table is None or "TextDocument:text" not in meta_table.column_names:
        return None
    try:
        meta = json.loads(meta_table["TextDocument:text"].to_pylist()[-1][0])
    except (TypeError, ValueError, IndexError):
        return None
    ids = meta.get("swarm") if isinstance(meta, dict) and meta.get("format") == LOG_FORMAT else None
    if not isinstance(ids, list) or not all(isinstance(v, int) for v in ids):
        return None
    return ids


def _read(tables: dict, footer: bool, path: Path) -> dict:
    """read_log's work on the tables of one vehicle."""
    meta_table = tables.get("static:" + E_META)
    if meta_table is None or "TextDocument:text" not in meta_table.column_names:
        raise ValueError(f"{path} is not a flightstack ground-station log (no /{E_META} document)")
    try:
        meta = json.loads(meta_table["TextDocument:text"].to_pylist()[-1][0])
    except (TypeError, ValueError, IndexError) as exc:
        raise ValueError(f"{path}: unreadable /{E_META} document: {exc}") from None
    if not isinstance(meta, dict) or meta.get("format") != LOG_FORMAT:
        raise ValueError(f"{path} is not a flightstack ground-station log (format {meta.get('format')!r})")

    out: dict = {"path": str(path), "meta": meta, "complete": footer}
    times, positions, wall = np.zeros(0), np.zeros((0, 3)), np.zeros(0)
    path_table = tables.get(E_PATH)
    if path_table is not None and "Points3D:positions" in path_table.column_names:
        t_ns, positions = _vectors(path_table, "Points3D:positions")
        times = t_ns / 1e9
        if "wall_time" in path_table.column_names:
            col = path_table["Points3D:positions"].combine_chunks()
            mask = np.asarray(col.is_valid().to_numpy(zero_copy_only=False), dtype=bool)
            wall = _ns(path_table["wall_time"])[mask] / 1e9
        else:
            wall = np.full(times.shape, np.nan)
    out.update(times_s=times, positions_ned_m=positions, wall_time_s=wall)
    truth_table = tables.get(E_TRUTH_PATH)
    truth_t, truth_p = np.zeros(0), np.zeros((0, 3))
    if truth_table is not None and "Points3D:positions" in truth_table.column_names:
        t_ns, truth_p = _vectors(truth_table, "Points3D:positions")
        truth_t = t_ns / 1e9
    out.update(truth_times_s=truth_t, truth_positions_ned_m=truth_p)

    ref = tables.get("static:" + E_REFERENCE)
    if ref is not None and "LineStrips3D:strips" in ref.column_names:
        strips = ref["LineStrips3D:strips"].combine_chunks()
        flat = strips.flatten().flatten().flatten().to_numpy(zero_copy_only=False)
        out["reference_ned_m"] = np.asarray(flat, dtype=np.float64).reshape(-1, 3)
    else:
        out["reference_ned_m"] = np.zeros((0, 3))

    series = {}
    for key, table in tables.items():
        if not key.startswith("static:") and "Scalars:scalars" in table.column_names and "sim_time" in \
                table.column_names:
            series[key] = _scalars(table)
    out["series"] = series
    empty1, empty3 = (np.zeros(0), np.zeros((0, 1))), (np.zeros(0), np.zeros((0, 3)))
    thrust_t, thrust = series.get(E_THRUST, empty1)
    torque_t, torque = series.get(E_TORQUE, empty3)
    out["control"] = {"times_s": thrust_t, "thrust_n": thrust[:, 0] if thrust.size else np.zeros(0),
                      "torque_times_s": torque_t, "torque_n_m": torque}

    texts = {key: _texts(table) for key, table in tables.items()
             if not key.startswith("static:") and "TextLog:text" in table.column_names}
    out["texts"] = texts
    modes = []
    for t, text, _level in texts.get(E_MODE, []):
        parsed = parse_mode_text(text)
        if parsed is not None:
            modes.append((t, parsed[0], parsed[1]))
    out["mode_changes"] = modes
    reached = []
    for t, text, _level in texts.get(E_MISSION, []):
        m = _REACHED_RE.fullmatch(text)
        if m:
            reached.append((t, int(m.group(1))))
    out["reached"] = reached
    markers = {HELIX_START_TEXT: "start", HELIX_END_TEXT: "end"}
    out["helix_markers"] = [(t, markers[text]) for t, text, _ in texts.get(E_HELIX, []) if text in markers]
    truth_texts = texts.get(E_TRUTH_STATUS, [])
    out["truth_status"] = truth_texts[-1][1] if truth_texts else None
    return out


def flight_figures(times_s, positions_ned_m, mode_changes) -> dict:
    """What a flight was, helix or not: samples, duration_s and t_start_s / t_end_s (sim s), distance_m (the
    length of the flown track, local NED m), max_altitude_m (highest -down, m above the local origin) and modes (each
    mode flown, in order of first appearance)."""
    t = np.asarray(times_s, dtype=float).reshape(-1)
    p = np.asarray(positions_ned_m, dtype=float).reshape(-1, 3)
    keep = np.isfinite(t) & np.all(np.isfinite(p), axis=1)
    order = np.argsort(t[keep], kind="stable")
    t, p = t[keep][order], p[keep][order]
    modes: list[str] = []
    for _t, mode, _armed in mode_changes:
        if mode not in modes:
            modes.append(mode)
    return {
        "samples": int(t.size),
        "duration_s": float(t[-1] - t[0]) if t.size else 0.0,
        "t_start_s": float(t[0]) if t.size else None,
        "t_end_s": float(t[-1]) if t.size else None,
        "distance_m": float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum()) if t.size > 1 else 0.0,
        "max_altitude_m": float(-p[:, 2].min()) if t.size else None,
        "modes": modes,
    }


def has_helix(meta: dict) -> bool:
    """Whether a log's metadata names a helix (an imported flight that flew none has an empty one)."""
    return isinstance(meta.get("helix"), dict) and bool(meta["helix"])


def summarize(path) -> dict:
    """Metrics recomputed from the log alone (helix and window from what was logged); ValueError if unreadable.

    The dict is `flight_metrics`'s (the estimate's figures, the truth's prefixed truth_) plus window_rule,
    controller, via, complete and path, and flight_figures' distance_m, max_altitude_m and modes; helix says whether
    the log has one. A log without a helix (`groundstation import` of any other flight) has flight_figures' keys,
    max_cross_track_m None and window_rule None.
    """
    tables, footer = _tables(Path(path))
    ids = _swarm_ids(tables)
    if ids is not None:
        return _summarize_swarm(tables, footer, Path(path), ids)
    return _summarize(_read(tables, footer, Path(path)))


def _summarize_swarm(tables: dict, footer: bool, path: Path, ids: list[int]) -> dict:
    """A swarm log: every vehicle's summary (by_sysid) and the swarm's worst and median max cross-track (m)."""
    by = {}
    for sysid in ids:
        try:
            by[str(sysid)] = _summarize(_read(_vehicle_tables(tables, sysid), footer, path))
        except ValueError as exc:  # a vehicle that never got as far as its metadata (it never answered)
            by[str(sysid)] = {"error": str(exc)}
    worst = [v["max_cross_track_m"] for v in by.values() if v.get("max_cross_track_m") is not None]
    return {"swarm": True, "vehicles": len(ids), "with_helix": len(worst), "complete": footer, "path": str(path),
            "worst_max_cross_track_m": max(worst) if worst else None,
            "median_max_cross_track_m": float(np.median(worst)) if worst else None, "by_sysid": by}


def _summarize(log: dict) -> dict:
    """summarize's work on one vehicle's log (read_log's dict)."""
    meta = log["meta"]
    figures = flight_figures(log["times_s"], log["positions_ned_m"], log["mode_changes"])
    common = {"controller": meta.get("controller", ""), "via": meta.get("via", ""), "complete": log["complete"],
              "path": log["path"], "source": meta.get("source")}
    if not has_helix(meta):
        out = dict(figures, helix=False, window_rule=None, max_cross_track_m=None, rms_cross_track_m=None,
                   mean_cross_track_m=None, truth_logged=bool(log["truth_times_s"].size),
                   truth_status=log["truth_status"])
        out.update(common)
        return out
    helix = helix_from_meta(meta)
    window, rule = helix_window_from_events(log["mode_changes"], log["reached"], log["helix_markers"],
                                            meta.get("helix_items"), meta.get("via", ""))
    out = flight_metrics(log["times_s"], log["positions_ned_m"], log["truth_times_s"], log["truth_positions_ned_m"],
                         helix, window, meta.get("via", ""), log["truth_status"])
    out.update(window_rule=rule, helix=True, distance_m=figures["distance_m"],
               max_altitude_m=figures["max_altitude_m"], modes=figures["modes"], **common)
    return out
