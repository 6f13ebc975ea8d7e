"""What a config key accepts (`Rule`): shared by `host_daemon.config` and the controllers'
own sections (`host_daemon.controllers`)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from protocol import messages as m


@dataclass(frozen=True)
class Rule:
    """What one config key accepts: a type, a range (or choices), a unit; for [board] keys the
    SET_PARAMETERS field whose hardware limit (protocol.messages.PARAMETER_LIMITS) bounds it."""

    kind: type
    lo: float = -math.inf
    hi: float = math.inf
    lo_open: bool = False
    unit: str = ""
    choices: tuple[str, ...] = ()
    field: str | None = None

    def span(self) -> str:
        u = f" {self.unit}" if self.unit else ""
        return f"{'(' if self.lo_open else '['}{self.lo:g}, {self.hi:g}]{u}"


def hw_rule(field_name: str, unit: str) -> Rule:
    """A [board] key bounded by the board design's hardware limit of `field_name`."""
    lo, hi = m.PARAMETER_LIMITS[field_name]
    s = m.SetParameters.SCALE[field_name]
    kind = int if s == 1.0 else float
    return Rule(kind, lo * s, hi * s, unit=unit, field=field_name)


#: the largest tendon torque this board design allows, N*m (the torque ceiling's limit)
TORQUE_MAX_NM = m.PARAMETER_LIMITS["torque_ceiling"][1] * m.SetParameters.SCALE["torque_ceiling"]
