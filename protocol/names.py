"""Names of enum values that never raise, and JSON's finite numbers: the one copy for every room
(host_daemon re-exports them from `host_daemon.util`, the conformance checker imports them here).
Stdlib only, like the rest of `protocol`."""

from __future__ import annotations

import math
from collections.abc import Mapping
from enum import IntEnum, IntFlag
from typing import Any

#: how `enum_name` writes a value the enum does not define (``{value}`` is the number)
UNKNOWN = "UNKNOWN({value})"


def enum_name(enum: type[IntEnum] | type[IntFlag], value: int, unknown: str = UNKNOWN) -> str:
    """The member name of `value`, or `unknown` formatted with it (``UNKNOWN(value)``): a board
    may send values this host does not know (a newer minor version adds enum values; a fuzzer
    or a bad link sends any), and naming one for a log must never raise."""
    try:
        name = enum(value).name
    except ValueError:
        return unknown.format(value=value)
    return name if name is not None else unknown.format(value=value)


def finite(obj: Any) -> Any:
    """`obj` with every non-finite float (NaN, inf) replaced by None, recursively (JSON has no
    such numbers)."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, Mapping):
        return {k: finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [finite(v) for v in obj]
    return obj
