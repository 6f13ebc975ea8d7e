"""Small helpers shared by the daemon's modules (and aecom through them): enum names that never
raise, and JSON that has no NaN."""

from __future__ import annotations

from enum import IntFlag
from typing import Any

from protocol.names import enum_name, finite

__all__ = ["enum_name", "finite", "flag_names", "json_default"]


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
