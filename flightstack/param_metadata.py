"""Component metadata from the one parameter table (`flightstack.params`): what QGroundControl downloads over
MAVLink FTP at connect, and PX4's parameter hash.

- :func:`parameter_metadata`: QGC's parameter metadata JSON (``{"version": 1, "parameters": [...]}``, the keys of
  PX4's generated ``parameters.json`` that QGC's FactMetaData reads: name, type ``Float`` / ``Int32``, default,
  min, max, units, shortDesc, longDesc, group, category, decimalPlaces, rebootRequired). The group comes from the
  name's prefix (``PD_*`` -> the PD inner loop), so every gain shows in QGC's editor with meaning, unit and range.
- :func:`general_metadata`: the COMP_METADATA_TYPE_GENERAL file (``{"version": 1, "metadataTypes": [{"type",
  "uri", "fileCrc"}]}``, CompInfoGeneral's keys) naming the parameter file by its mftp:// URI and CRC.
- :func:`metadata_fs`: both files in a :class:`flightstack.mavlink.ftp.VirtualFs`.
- :func:`param_hash`: PX4's ``param_hash_check()`` (parameters.cpp): crc32part over every parameter in index
  order, its name (strlen bytes) then its 4 value bytes (int32, or the float32's bits), starting from 0.

Files are plain JSON (sorted keys, compact), so their bytes and CRCs are the same for the same table.
"""

from __future__ import annotations

import json
import math
import struct

from flightstack.mavlink.ftp import VirtualFs, crc32_px4
from flightstack.params import ParamDef, ParamStore, ParamType, declarations, gain_param_name

COMP_METADATA_TYPE_GENERAL = 0
COMP_METADATA_TYPE_PARAMETER = 1
METADATA_DIR = "metadata"
GENERAL_PATH = f"{METADATA_DIR}/general.json"
PARAMETERS_PATH = f"{METADATA_DIR}/parameters.json"


def mftp_uri(path: str, component_id: int = 1) -> str:
    """The mftp:// URI QGC's FTPManager parses for a file of component component_id."""
    return f"mftp://[;comp={component_id}]/{path}"


#: PX4's parameter groups by name prefix (as PX4's parameters.json groups them).
_GROUPS = {
    "BAT": "Battery Calibration", "COM": "Commander", "CTRL": "Flight Stack Controller", "GF": "Geofence",
    "MAV": "MAVLink", "MIS": "Mission", "MPC": "Multicopter Position Control", "NAV": "Mission",
    "RTL": "Return Mode", "SIM": "Simulator", "SYS": "System",
}


def _gain_info() -> dict[str, tuple[str, object]]:
    """Parameter name -> (controller title, Gain) for every controller gain."""
    from flightstack.control import controller_modules

    out = {}
    for module in controller_modules().values():
        for gain in module.GAINS.gains:
            out[gain_param_name(module.NAME, gain.name)] = (f"{module.TITLE.split(' (')[0]} inner loop", gain)
    return out


def _decimals(pdef: ParamDef) -> int:
    values = [abs(float(v)) for v in (pdef.default, pdef.minimum, pdef.maximum) if v != 0]
    if not values:
        return 2
    smallest = min(values)
    return int(min(7, max(2, 2 - math.floor(math.log10(smallest)))))


def _entry(pdef: ParamDef, gains: dict) -> dict:
    prefix = pdef.name.split("_", 1)[0].rstrip("0123456789")
    unit = pdef.unit
    short = pdef.description.split(". ")[0].strip().rstrip(".")
    long = pdef.description
    if pdef.name in gains:
        title, gain = gains[pdef.name]
        group = title[:1].upper() + title[1:]
        long = (f"{gain.description}. Gain {gain.name!r} of the {title}; published (seed) value {gain.seed:g}, "
                f"tuned value {gain.tuned:g}{(' ' + unit) if unit else ''}. Takes effect at once, in flight.")
    else:
        group = _GROUPS.get(prefix, prefix)
    entry = {
        "name": pdef.name,
        "type": "Int32" if pdef.type is ParamType.INT32 else "Float",
        "default": pdef.default,
        "min": pdef.minimum,
        "max": pdef.maximum,
        "shortDesc": short or pdef.name,
        "longDesc": long or short or pdef.name,
        "group": group,
        "category": "Standard",
        "rebootRequired": False,
    }
    if unit:
        entry["units"] = unit
    if pdef.type is ParamType.REAL32:
        entry["decimalPlaces"] = _decimals(pdef)
    return entry


def parameter_metadata(gain_set: str = "tuned", defs: tuple[ParamDef, ...] | None = None) -> dict:
    """QGC's parameter metadata document for every parameter of the table (defaults of gain_set)."""
    gains = _gain_info()
    table = declarations(gain_set) if defs is None else defs
    return {"version": 1, "parameters": [_entry(d, gains) for d in table]}


def _dump(doc: dict) -> bytes:
    return json.dumps(doc, sort_keys=True, separators=(",", ":")).encode()


def general_metadata(parameters_file: bytes, component_id: int = 1) -> dict:
    """The general metadata document naming the parameter file (its URI and PX4-style CRC32)."""
    return {"version": 1, "metadataTypes": [
        {"type": COMP_METADATA_TYPE_PARAMETER, "uri": mftp_uri(PARAMETERS_PATH, component_id),
         "fileCrc": crc32_px4(parameters_file)},
    ]}


def metadata_fs(gain_set: str = "tuned", component_id: int = 1,
                defs: tuple[ParamDef, ...] | None = None) -> tuple[VirtualFs, bytes]:
    """(the FTP file system with the general and the parameter metadata, the general file's bytes)."""
    params = _dump(parameter_metadata(gain_set, defs))
    general = _dump(general_metadata(params, component_id))
    fs = VirtualFs()
    fs.add(GENERAL_PATH, general)
    fs.add(PARAMETERS_PATH, params)
    return fs, general


def value_bytes(pdef: ParamDef, value: int | float) -> bytes:
    """The 4 bytes PX4 hashes for a value: int32 little-endian, or the float32 (rounded) little-endian."""
    if pdef.type is ParamType.INT32:
        return struct.pack("<i", int(value))
    try:
        return struct.pack("<f", float(value))
    except OverflowError:
        return struct.pack("<f", math.copysign(math.inf, float(value)))


def param_hash(store: ParamStore) -> int:
    """PX4's param_hash_check() of the store's current values (uint32)."""
    crc = 0
    for index, name in enumerate(store.names()):
        crc = crc32_px4(name.encode(), crc)
        crc = crc32_px4(value_bytes(store.def_by_index(index), store.get(name)), crc)
    return crc


def write_metadata(path: str, gain_set: str = "tuned") -> None:
    """Write the parameter metadata JSON (indented) to path."""
    with open(path, "w", encoding="utf-8") as f:
        json.dump(parameter_metadata(gain_set), f, indent=1, sort_keys=True)
        f.write("\n")
