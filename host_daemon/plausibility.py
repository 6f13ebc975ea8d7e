"""Plausibility of a telemetry frame: what cannot be physical on this arm, and when a run of
such frames puts the arm in HOLD."""

from __future__ import annotations

import itertools
import math
from typing import Any

from protocol import messages as m

#: an accelerometer whose norm is outside these bounds cannot be on this arm, even on a flying
#: base (free fall is 0 g; a multirotor's hardest manoeuvres stay well under 3 g)
ACCEL_NORM_MIN_G = 0.2
ACCEL_NORM_MAX_G = 3.5
#: board time implausible frames must last, without one plausible frame between, before the
#: daemon puts the arm in HOLD (as the board does for a stuck sensor)
IMPLAUSIBLE_HOLD_S = 0.1
#: board time of plausible frames, without an implausible one between, after which an
#: initialization that such a HOLD stopped carries on (a RUN stays held for the operator)
IMPLAUSIBLE_RESUME_INIT_S = 1.0
ACCEL_LSB_PER_G = 8192  # MPU-6050 at +-4 g (PROTOCOL.md section 3)
_MODE_MAX = max(int(x) for x in m.Mode)
_STATUS_BITS = sum(int(f) for f in m.StatusFlag)
_FAULT_BITS = sum(int(f) for f in m.FaultFlag)


def implausible(t: m.Telemetry) -> str | None:
    """Why this telemetry frame cannot be physical, or None: an IMU axis at its rail
    (+-32767 / -32768), an accelerometer norm outside ACCEL_NORM_MIN_G..ACCEL_NORM_MAX_G,
    a mode beyond the catalogue's, or status/fault bits the catalogue does not define."""
    for name, accel, gyro in (("ee", t.ee_accel, t.ee_gyro), ("base", t.base_accel,
                                                               t.base_gyro)):
        for v in itertools.chain(accel, gyro):
            if v >= 32767 or v <= -32768:
                return f"{name}_imu_saturated"
        norm_g = math.sqrt(accel[0] ** 2 + accel[1] ** 2 + accel[2] ** 2) / ACCEL_LSB_PER_G
        if not ACCEL_NORM_MIN_G <= norm_g <= ACCEL_NORM_MAX_G:
            return f"{name}_accel_norm"
    if t.mode > _MODE_MAX:
        return "mode"
    if t.status_flags & ~_STATUS_BITS or t.fault_flags & ~_FAULT_BITS:
        return "flags"
    return None


class PlausibilityWatch:
    """Says when implausible frames have lasted IMPLAUSIBLE_HOLD_S of board time without a
    plausible frame between (the daemon then holds a running arm); counts them in `stats`
    (host_daemon.stats.CycleStats); `plausible_since_s` says for how long they have been
    plausible again."""

    def __init__(self) -> None:
        self.since_s: float | None = None
        #: the first of the plausible frames since the last implausible one (None after an
        #: implausible frame)
        self.plausible_since_s: float | None = None

    def observe(self, why: str | None, now_s: float, stats: Any) -> tuple[bool, bool]:
        """(log it: the first of an episode, every 1000th; hold now) for one frame's verdict."""
        if why is None:
            self.since_s = None
            if self.plausible_since_s is None:
                self.plausible_since_s = now_s
            return False, False
        self.plausible_since_s = None
        stats.implausible_frames += 1
        stats.implausible_by_reason[why] = stats.implausible_by_reason.get(why, 0) + 1
        if self.since_s is None:
            self.since_s = now_s
            n = stats.implausible_frames
            return n == 1 or n % 1000 == 0, False
        return False, now_s - self.since_s >= IMPLAUSIBLE_HOLD_S
