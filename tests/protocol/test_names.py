"""protocol.names: the one enum-name helper (re-exported by host_daemon.util) and finite."""

from __future__ import annotations

import math

from host_daemon import session, util
from protocol import messages as m
from protocol.names import enum_name, finite


def test_enum_name_names_known_and_unknown_values() -> None:
    assert enum_name(m.Mode, int(m.Mode.LOCKOUT)) == "LOCKOUT"
    assert enum_name(m.Mode, 200) == "UNKNOWN(200)"
    assert enum_name(m.Error, 77, "error {value}") == "error 77"


def test_host_names_are_the_protocol_one() -> None:
    assert util.enum_name is enum_name and session.enum_name is enum_name
    assert util.finite is finite


def test_finite_nulls_nan_and_inf_recursively() -> None:
    assert finite({"a": [1.0, math.nan, (math.inf, 2)], "b": "x"}) == \
        {"a": [1.0, None, [None, 2]], "b": "x"}
