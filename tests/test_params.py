"""The parameter table and store (flightstack.params): declarations, PX4 names and defaults, controller-gain
parameters, PX4's int32-in-float wire encoding, set refusals, the "parameters updated" hook and param ids.

Every test is written GIVEN / WHEN / THEN.
"""

from __future__ import annotations

import math
import random
import struct

import pytest
from pymavlink import mavutil

from flightstack.control import GAIN_SETS, controller_modules
from flightstack.params import (
    ParamDef,
    ParamStore,
    ParamType,
    SetResult,
    declarations,
    decode_param_value,
    encode_param_value,
    normalize_param_id,
)

INT32, REAL32 = ParamType.INT32, ParamType.REAL32

# name: (type, default, minimum, maximum); None = range not pinned by the brief
PX4_EXPECTED = {
    "MIS_TAKEOFF_ALT": (REAL32, 2.5, 0.0, 80.0),
    "MPC_XY_CRUISE": (REAL32, 5.0, 3.0, 20.0),
    "MPC_XY_VEL_MAX": (REAL32, 12.0, None, None),
    "MPC_Z_VEL_MAX_UP": (REAL32, 3.0, None, None),
    "MPC_Z_VEL_MAX_DN": (REAL32, 1.5, None, None),
    "MPC_TKO_SPEED": (REAL32, 1.5, None, None),
    "MPC_LAND_SPEED": (REAL32, 0.7, None, None),
    "MPC_ACC_HOR": (REAL32, 3.0, None, None),
    "NAV_ACC_RAD": (REAL32, 2.0, None, None),
    "RTL_RETURN_ALT": (REAL32, 60.0, 0.0, 150.0),
    "RTL_DESCEND_ALT": (REAL32, 30.0, None, None),
    "RTL_LAND_DELAY": (REAL32, 0.0, -1.0, 300.0),
    "COM_OF_LOSS_T": (REAL32, 1.0, 0.0, 60.0),
    "COM_OBL_RC_ACT": (INT32, 0, 0, 7),
    "COM_DL_LOSS_T": (INT32, 10, 5, 300),
    "NAV_DLL_ACT": (INT32, 0, 0, 6),
    "COM_DISARM_LAND": (REAL32, 2.0, -1.0, 20.0),
    "COM_DISARM_PRFLT": (REAL32, 10.0, -1.0, 20.0),
    "MAV_SYS_ID": (INT32, 1, 1, 250),
    "MAV_COMP_ID": (INT32, 1, 1, 250),
    "SYS_AUTOSTART": (INT32, 10016, 0, 9999999),
    "SYS_HITL": (INT32, 0, -1, 2),
    "BAT_LOW_THR": (REAL32, 0.15, 0.12, 0.5),
    "BAT_CRIT_THR": (REAL32, 0.07, 0.05, 0.5),
    "BAT_EMERGEN_THR": (REAL32, 0.05, 0.03, 0.5),
    "COM_LOW_BAT_ACT": (INT32, 0, 0, 3),
    "GF_ACTION": (INT32, 2, 0, 5),
    "GF_MAX_HOR_DIST": (REAL32, 0.0, 0.0, 10000.0),
    "GF_MAX_VER_DIST": (REAL32, 0.0, 0.0, 10000.0),
    "CTRL_TYPE": (INT32, 0, 0, 2),
    "SIM_DRAG": (REAL32, 0.05, 0.0, 10.0),
}

INT32_EDGES = [0, 1, -1, 2, -2, 10016, 9999999, 2**31 - 1, -(2**31), 2**23, 2**24 + 1, 0x7F800000, 0x7F800001,
               0x7FBFFFFF, 0x7FC00000, 0x7FFFFFFF, -(2**31) + 1, 0xFF800001 - 2**32, 0xFFC00001 - 2**32, 0x00000001,
               0x007FFFFF, 0x00800000]


def _int_def() -> ParamDef:
    return ParamDef("T_INT", INT32, 0, -(2**31), 2**31 - 1, "", "test int32")


def _real_def() -> ParamDef:
    return ParamDef("T_REAL", REAL32, 0.0, -1e30, 1e30, "", "test real32")


@pytest.fixture
def store() -> ParamStore:
    return ParamStore()


# ------------------------------------------------------------------------------------------------ table


@pytest.mark.parametrize("gain_set", GAIN_SETS)
def test_every_declaration_is_valid(gain_set):
    """GIVEN the declarations of either gain set
    WHEN each is inspected
    THEN names are unique, upper case, <= 16 chars, the table is sorted by name, INT32 values are ints and
    every default lies in its finite range."""
    defs = declarations(gain_set)
    names = [d.name for d in defs]
    assert len(set(names)) == len(names)
    assert names == sorted(names)
    for d in defs:
        assert 1 <= len(d.name) <= 16 and d.name == d.name.upper(), d.name
        assert d.type in (INT32, REAL32)
        assert d.minimum <= d.default <= d.maximum, d.name
        assert all(math.isfinite(v) for v in (d.default, d.minimum, d.maximum)), d.name
        if d.type is INT32:
            assert all(type(v) is int for v in (d.default, d.minimum, d.maximum)), d.name
        else:
            assert all(type(v) is float for v in (d.default, d.minimum, d.maximum)), d.name
        assert d.description, d.name


def test_param_type_matches_mavlink():
    """GIVEN ParamType
    WHEN compared with pymavlink's MAV_PARAM_TYPE enum
    THEN INT32 = 6 and REAL32 = 9 as in MAVLink."""
    assert ParamType.INT32 == mavutil.mavlink.MAV_PARAM_TYPE_INT32 == 6
    assert ParamType.REAL32 == mavutil.mavlink.MAV_PARAM_TYPE_REAL32 == 9


@pytest.mark.parametrize("name", sorted(PX4_EXPECTED))
def test_px4_and_own_params_have_px4_types_and_defaults(name):
    """GIVEN the PX4 (and our own) parameter names
    WHEN looked up in a fresh store
    THEN each exists with the declared type, default, value and range."""
    s = ParamStore()
    ptype, default, lo, hi = PX4_EXPECTED[name]
    d = s.definition(name)
    assert d.type is ptype
    assert d.default == default and type(d.default) is type(default)
    assert s.get(name) == default
    if lo is not None:
        assert (d.minimum, d.maximum) == (lo, hi)


def test_sys_autostart_is_non_zero(store):
    """GIVEN a fresh store
    WHEN SYS_AUTOSTART is read
    THEN it is non-zero (QGroundControl reports missing parameters otherwise)."""
    assert store.get("SYS_AUTOSTART") != 0


def test_ctrl_type_covers_every_controller(store):
    """GIVEN the discovered controllers
    WHEN CTRL_TYPE is inspected
    THEN its range has one value per controller and the default selects pd."""
    d = store.definition("CTRL_TYPE")
    assert d.maximum == len(controller_modules()) - 1
    assert store.active_controller() == "pd"
    assert store.set("CTRL_TYPE", 2).accepted
    assert store.active_controller() == list(controller_modules())[2]


@pytest.mark.parametrize("gain_set", GAIN_SETS)
@pytest.mark.parametrize("controller", ["pd", "smc", "bsc"])
def test_gain_params_follow_the_gain_tables(controller, gain_set):
    """GIVEN a controller's GainTable and a store built with a gain set
    WHEN its gain parameters are read
    THEN there is one REAL32 parameter per gain, named CONTROLLER_GAIN, with the gain set's value, range and
    unit, and gains_for returns exactly the table's values."""
    module = controller_modules()[controller]
    s = ParamStore(gain_set)
    values = module.GAINS.values(gain_set)
    for g in module.GAINS.gains:
        d = s.definition(f"{controller.upper()}_{g.name.upper()}")
        assert d.type is REAL32
        assert d.default == values[g.name]
        assert (d.minimum, d.maximum, d.unit, d.description) == (g.minimum, g.maximum, g.unit, g.description)
    assert s.gains_for(controller) == module.GAINS.values(gain_set)


def test_seed_and_tuned_defaults_differ_where_the_tables_do():
    """GIVEN stores for the seed and the tuned gain set
    WHEN PD_KP_X is read
    THEN they hold the seed (4) and tuned (49) values of the pd table."""
    assert ParamStore("seed").get("PD_KP_X") == 4.0
    assert ParamStore("tuned").get("PD_KP_X") == 49.0
    with pytest.raises(ValueError):
        declarations("best")


def test_every_discovered_controller_has_gain_params(store):
    """GIVEN every module controller_modules() finds
    WHEN the store is searched
    THEN each gain of each has a parameter (a new controller needs no edit of params.py)."""
    for name, module in controller_modules().items():
        assert set(store.gains_for(name)) == {g.name for g in module.GAINS.gains}
    with pytest.raises(ValueError):
        store.gains_for("pid")


@pytest.mark.parametrize("bad", [
    dict(name="lower_case"), dict(name="A" * 17), dict(name="1ABC"), dict(name=""),
    dict(default=5, minimum=0, maximum=3), dict(type=INT32, default=1.5), dict(default=math.nan),
    dict(maximum=math.inf), dict(type=7),
])
def test_invalid_declarations_are_rejected(bad):
    """GIVEN a ParamDef with a bad name, a default out of range, a float INT32, NaN/inf or an unknown type
    WHEN it is built
    THEN ValueError."""
    fields = dict(name="GOOD", type=REAL32, default=1.0, minimum=0.0, maximum=2.0, unit="", description="x")
    fields.update(bad)
    with pytest.raises(ValueError):
        ParamDef(**fields)


def test_index_and_lookup(store):
    """GIVEN a store
    WHEN parameters are looked up by index and name
    THEN index = position in the sorted declarations, lookups agree and unknown ones raise."""
    assert len(store) == len(declarations())
    assert store.names() == tuple(d.name for d in declarations())
    for i, name in enumerate(store.names()):
        assert store.index_of(name) == i
        assert store.def_by_index(i) is store.definition(name)
    assert list(store.values()) == list(store.names())
    with pytest.raises(KeyError):
        store.index_of("NOPE")
    with pytest.raises(KeyError):
        store.get("NOPE")
    with pytest.raises(IndexError):
        store.def_by_index(len(store))
    with pytest.raises(IndexError):
        store.def_by_index(-1)


# ------------------------------------------------------------------------------------------------ wire


def test_10016_encodes_to_its_int_bytes():
    """GIVEN SYS_AUTOSTART = 10016 (INT32)
    WHEN encoded for the wire
    THEN the float's little-endian float32 bytes are struct.pack('<i', 10016) (a denormal), and it decodes
    back to 10016."""
    d = ParamStore().definition("SYS_AUTOSTART")
    wire = encode_param_value(d, 10016)
    assert struct.pack("<f", wire) == struct.pack("<i", 10016)
    assert 0.0 < wire < 1e-38
    assert decode_param_value(d, wire) == 10016


@pytest.mark.parametrize("value", INT32_EDGES)
def test_int32_round_trips_edge_values(value):
    """GIVEN an int32 edge value (0, +-1, 10016, extremes, patterns that read as inf, quiet and signalling NaN,
    denormals)
    WHEN encoded and decoded
    THEN the same int comes back, of type int."""
    d = _int_def()
    back = decode_param_value(d, encode_param_value(d, value))
    assert back == value and type(back) is int


def test_int32_round_trips_random_values():
    """GIVEN 20000 random int32 (uniform over the bit patterns)
    WHEN encoded and decoded
    THEN every one comes back."""
    d = _int_def()
    rng = random.Random(7)
    for _ in range(20000):
        v = rng.randint(-(2**31), 2**31 - 1)
        assert decode_param_value(d, encode_param_value(d, v)) == v


def test_int32_wire_float_through_float32_bytes():
    """GIVEN int32 values whose pattern is not a signalling NaN
    WHEN the wire float is packed as float32 (what pymavlink does) and read back
    THEN decode still gives the int."""
    d = _int_def()
    for v in [0, 1, -1, 10016, 2**31 - 1, -(2**31), 0x7FC00001]:
        wire = struct.unpack("<f", struct.pack("<f", encode_param_value(d, v)))[0]
        assert decode_param_value(d, wire) == v


def test_int32_encode_refuses_non_int32():
    """GIVEN an INT32 declaration
    WHEN a value outside int32 or a non-integer is encoded
    THEN ValueError."""
    d = _int_def()
    for bad in (2**31, -(2**31) - 1, 1.5):
        with pytest.raises(ValueError):
            encode_param_value(d, bad)


@pytest.mark.parametrize("value", [0.0, -0.0, 1.0, 2.5, -1.0, 0.15, 0.05, 1e-40, 123456.789, 3.4e38, -1e-30])
def test_real32_round_trips_as_float32(value):
    """GIVEN a REAL32 value
    WHEN encoded and decoded
    THEN the float32 nearest the value comes back, and encoding that is stable."""
    d = _real_def()
    f32 = struct.unpack("<f", struct.pack("<f", value))[0]
    wire = encode_param_value(d, value)
    assert wire == f32
    assert decode_param_value(d, wire) == f32
    assert encode_param_value(d, decode_param_value(d, wire)) == f32
    assert math.copysign(1.0, wire) == math.copysign(1.0, value)


def test_real32_beyond_float32_range_encodes_as_inf():
    """GIVEN a REAL32 value beyond float32's range
    WHEN encoded
    THEN +-inf, as a C cast gives (no exception)."""
    d = _real_def()
    assert encode_param_value(d, 1e39) == math.inf
    assert encode_param_value(d, -1e39) == -math.inf


# ------------------------------------------------------------------------------------------------ set


def test_set_accepts_in_range_values(store):
    """GIVEN a store
    WHEN in-range values are set (an int for a REAL32, an integral float for an INT32)
    THEN each is accepted, held with the declared type and reported in the result."""
    r = store.set("MIS_TAKEOFF_ALT", 10)
    assert r == SetResult(True, 10.0, "")
    assert type(store.get("MIS_TAKEOFF_ALT")) is float
    r = store.set("COM_DL_LOSS_T", 30.0)
    assert r.accepted and store.get("COM_DL_LOSS_T") == 30 and type(store.get("COM_DL_LOSS_T")) is int
    assert store.set("RTL_RETURN_ALT", 150.0).accepted  # the bound itself
    assert store.seconds("COM_DL_LOSS_T") == 30.0


@pytest.mark.parametrize("name,value", [
    ("MIS_TAKEOFF_ALT", math.nan), ("MIS_TAKEOFF_ALT", math.inf), ("MIS_TAKEOFF_ALT", -math.inf),
    ("MIS_TAKEOFF_ALT", 80.5), ("MIS_TAKEOFF_ALT", -0.1), ("COM_DL_LOSS_T", 4), ("COM_DL_LOSS_T", 301),
    ("COM_DL_LOSS_T", 10.5), ("COM_DL_LOSS_T", math.nan), ("SYS_AUTOSTART", 2**40), ("BAT_LOW_THR", 0.1),
    ("PD_EXACT", 2.0), ("PD_KP_X", -1.0), ("MIS_TAKEOFF_ALT", "5"), ("MIS_TAKEOFF_ALT", None),
])
def test_set_refusals_leave_the_value_unchanged(store, name, value):
    """GIVEN a store
    WHEN NaN, inf, an out-of-range value, a non-integer for an INT32 or a non-number is set
    THEN the set is refused with a reason and the value held is unchanged."""
    before = store.values()
    r = store.set(name, value)
    assert not r.accepted and r.reason
    assert r.value == before[name]
    assert store.values() == before


def test_set_unknown_name_is_refused(store):
    """GIVEN a store
    WHEN an unknown name is set
    THEN refused, value None, nothing changes."""
    before = store.values()
    r = store.set("NOT_A_PARAM", 1.0)
    assert r.accepted is False and r.value is None and "unknown" in r.reason
    assert store.values() == before


def test_set_from_wire_decodes_with_declared_type(store):
    """GIVEN PARAM_SET floats as a GCS sends them (REAL32 plain, INT32 bit for bit, NUL-padded bytes id)
    WHEN applied
    THEN the values are set, and the echo (wire_value) is the float that was sent."""
    r = store.set_from_wire(b"MIS_TAKEOFF_ALT\x00", 7.5, mavutil.mavlink.MAV_PARAM_TYPE_REAL32)
    assert r.accepted and store.get("MIS_TAKEOFF_ALT") == 7.5
    wire = struct.unpack("<f", struct.pack("<i", 4001))[0]
    r = store.set_from_wire("SYS_AUTOSTART", wire, mavutil.mavlink.MAV_PARAM_TYPE_INT32)
    assert r.accepted and store.get("SYS_AUTOSTART") == 4001
    assert store.wire_value("SYS_AUTOSTART") == (wire, INT32)
    r = store.set_from_wire("SYS_HITL", encode_param_value(store.definition("SYS_HITL"), -1), 6)
    assert r.accepted and store.get("SYS_HITL") == -1


def test_set_from_wire_accepts_float32_rounded_bounds(store):
    """GIVEN BAT_LOW_THR with minimum 0.12, which float32 cannot hold exactly
    WHEN a GCS sends the float32 nearest 0.12 (just below it)
    THEN the set is accepted and the bound itself is held."""
    wire = struct.unpack("<f", struct.pack("<f", 0.12))[0]
    assert wire < 0.12
    r = store.set_from_wire("BAT_LOW_THR", wire, 9)
    assert r.accepted and store.get("BAT_LOW_THR") == 0.12


@pytest.mark.parametrize("name,wire,wire_type", [
    ("SYS_AUTOSTART", 4001.0, 9),  # INT32 sent as REAL32
    ("MIS_TAKEOFF_ALT", 5.0, 6),  # REAL32 sent as INT32
    ("MIS_TAKEOFF_ALT", 5.0, 2),  # MAV_PARAM_TYPE_INT8
    ("MIS_TAKEOFF_ALT", math.nan, 9),
    ("MIS_TAKEOFF_ALT", 1000.0, 9),
    ("COM_DL_LOSS_T", struct.unpack("<f", struct.pack("<i", 1))[0], 6),  # below 5
    ("NO_SUCH_PARAM", 1.0, 9),
    ("A_VERY_LONG_PARAM_NAME", 1.0, 9),
])
def test_set_from_wire_refusals(store, name, wire, wire_type):
    """GIVEN a store
    WHEN a PARAM_SET of the wrong type, NaN, out of range, unknown or over-long name arrives
    THEN it is refused with a reason and nothing changes."""
    before = store.values()
    r = store.set_from_wire(name, wire, wire_type)
    assert not r.accepted and r.reason
    assert store.values() == before


def test_update_is_all_or_nothing(store):
    """GIVEN a store
    WHEN several values are set at once and one is refused
    THEN none is applied; when all are valid, all are."""
    before = store.values()
    results = store.update({"PD_KP_X": 10.0, "PD_KP_Y": -5.0})
    assert not any(r.accepted for r in results.values())
    assert store.values() == before
    results = store.update({"PD_KP_X": 10.0, "PD_KP_Y": 11.0})
    assert all(r.accepted for r in results.values())
    assert (store.get("PD_KP_X"), store.get("PD_KP_Y")) == (10.0, 11.0)


# ------------------------------------------------------------------------------------------------ hook


def test_hook_fires_once_per_accepted_change_only(store):
    """GIVEN a subscriber
    WHEN an accepted change, refused sets, a set to the current value, and a multi-name update happen
    THEN it is called once per accepted change with the store and the changed names, never for refusals or
    no-ops; after unsubscribing it is not called."""
    calls = []
    unsubscribe = store.subscribe(lambda s, names: calls.append((s, names)))
    assert store.set("MIS_TAKEOFF_ALT", 12.0).accepted
    assert calls == [(store, frozenset({"MIS_TAKEOFF_ALT"}))]
    assert isinstance(calls[0][1], frozenset)
    store.set("MIS_TAKEOFF_ALT", math.nan)
    store.set("MIS_TAKEOFF_ALT", 1000.0)
    store.set("NOPE", 1.0)
    store.set_from_wire("MIS_TAKEOFF_ALT", 3.0, 6)
    assert len(calls) == 1
    assert store.set("MIS_TAKEOFF_ALT", 12.0).accepted  # no change
    assert len(calls) == 1
    store.update({"PD_KP_X": 1.0, "PD_KD_X": 2.0})
    assert calls[-1] == (store, frozenset({"PD_KP_X", "PD_KD_X"})) and len(calls) == 2
    unsubscribe()
    store.set("MIS_TAKEOFF_ALT", 13.0)
    assert len(calls) == 2


def test_hook_sees_the_new_value(store):
    """GIVEN a subscriber that reads the store
    WHEN a value is set
    THEN the subscriber sees the new value (it is called after the change)."""
    seen = []
    store.subscribe(lambda s, names: seen.append({n: s.get(n) for n in names}))
    store.set_from_wire("RTL_RETURN_ALT", 42.0, 9)
    assert seen == [{"RTL_RETURN_ALT": 42.0}]


def test_gains_for_reflects_a_set_gain(store):
    """GIVEN a component that refreshes its pd gains through the hook
    WHEN PD_KP_X is set
    THEN gains_for('pd') holds the new kp_x and the other gains unchanged."""
    got = {}

    def on_update(s, names):
        if any(n.startswith("PD_") for n in names):
            got.update(s.gains_for("pd"))

    store.subscribe(on_update)
    tuned = controller_modules()["pd"].GAINS.values("tuned")
    assert store.set("PD_KP_X", 36.0).accepted
    assert got == {**tuned, "kp_x": 36.0}
    assert store.gains_for("pd") == got


def test_reset_restores_defaults(store):
    """GIVEN a store with changed values
    WHEN reset
    THEN every value is its default again."""
    store.set("PD_KP_X", 1.0)
    store.set("GF_ACTION", 4)
    store.reset()
    assert store.values() == {d.name: d.default for d in declarations()}


# ------------------------------------------------------------------------------------------------ ids


@pytest.mark.parametrize("raw,expected", [
    (b"MIS_TAKEOFF_ALT\x00", "MIS_TAKEOFF_ALT"),
    ("MIS_TAKEOFF_ALT\x00", "MIS_TAKEOFF_ALT"),
    (b"SYS_AUTOSTART\x00\x00\x00", "SYS_AUTOSTART"),
    (b"MPC_Z_VEL_MAX_UP", "MPC_Z_VEL_MAX_UP"),  # 16 chars, no terminator
    ("COM_DISARM_PRFLT", "COM_DISARM_PRFLT"),
    (" GF_ACTION \n", "GF_ACTION"),
    (bytearray(b"GF_ACTION\x00junk"), "GF_ACTION"),
    (b"", ""),
])
def test_normalize_param_id(raw, expected):
    """GIVEN a param_id as it may come off the wire
    WHEN normalised
    THEN NULs and whitespace are stripped and bytes decoded."""
    assert normalize_param_id(raw) == expected


def test_normalize_param_id_refuses_long_and_replaces_non_ascii():
    """GIVEN a 17-char id and non-ASCII bytes
    WHEN normalised
    THEN the long one raises ValueError and the bytes are replaced, not raised on."""
    with pytest.raises(ValueError):
        normalize_param_id("A" * 17)
    assert normalize_param_id(b"AB\xffC") == "AB\ufffdC"


def test_sixteen_char_ids_are_found(store):
    """GIVEN the 16-char names MPC_Z_VEL_MAX_UP and COM_DISARM_PRFLT padded as on the wire
    WHEN looked up through normalize_param_id
    THEN they are found."""
    for name in ("MPC_Z_VEL_MAX_UP", "COM_DISARM_PRFLT"):
        assert len(name) == 16
        assert store.index_of(normalize_param_id(name.encode())) == store.index_of(name)
