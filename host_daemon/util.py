"""Small helpers shared by the daemon's modules (and aecom through them): enum names that never
raise, and JSON that has no NaN."""

from __future__ import annotations

import math
from collections.abc import Mapping
from enum import IntEnum, IntFlag
from typing import Any


def enum_name(enum: type[IntEnum] | type[IntFlag], value: int) -> str:
    """The member name of `value`, or ``UNKNOWN(value)``: a board may send values this host
    does not know (a newer minor version adds enum values; a fuzzer or a bad link sends any),
    and naming one for a log must never raise."""
    try:
        name = enum(value).name
    except ValueError:
        return f"UNKNOWN({value})"
    return name if name is not None else f"UNKNOWN({value})"


def flag_names(enum: type[IntFlag], flags: int) -> str:
    """The names of the bits of `enum` set in `flags` joined by "+", "none" when none, and
    ``UNKNOWN(0x....)`` for bits the enum does not define."""
    known = 0
    names = []
    for f in enum:
        known |= int(f)
        if flags & f:
            names.append(f.name or str(int(f)))
    unknown = flags & ~known
    if unknown:
        names.append(f"UNKNOWN(0x{unknown:04X})")
    return "+".join(names) if names else "none"


def json_default(obj: Any) -> Any:
    """`json.dumps(default=...)`: numpy arrays and scalars, sets and tuples as lists."""
    tolist = getattr(obj, "tolist", None)  # numpy arrays and scalars
    if callable(tolist):
        return tolist()
    if isinstance(obj, (set, frozenset, tuple)):
        return list(obj)
    raise TypeError(f"{type(obj).__name__} is not JSON serialisable")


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
