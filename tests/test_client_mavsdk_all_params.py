"""The real MAVSDK's whole-list parameter download against a real `flightstack run` that sends PX4's
_HASH_CHECK before the parameters. GIVEN / WHEN / THEN; the session tears everything down."""

from __future__ import annotations

import pytest

from flightstack.params import ParamStore, ParamType
from tests.support.mavsdk_session import await_bounded, mavsdk_session, run

pytestmark = pytest.mark.timeout(90)


def test_mavsdk_get_all_params_is_every_parameter_without_the_hash():
    """GIVEN a connected vehicle WHEN MAVSDK downloads every parameter (param.get_all_params) THEN it gets exactly
    the vehicle's parameters, REAL32 ones as floats and INT32 ones as ints, and not PX4's _HASH_CHECK."""
    store = ParamStore()
    floats = {n for n in store.names() if store.definition(n).type is ParamType.REAL32}
    ints = set(store.names()) - floats

    async def scenario():
        async with mavsdk_session(3.0) as s:
            got = await await_bounded(s.param.get_all_params(), 30, "get_all_params")
            assert {p.name for p in got.float_params} == floats
            assert {p.name for p in got.int_params} == ints

    run(scenario(), 60)
