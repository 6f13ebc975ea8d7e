"""The daemon's loop statistics: counters and bounded rings of per-cycle timings."""

from __future__ import annotations

from collections import deque
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any, SupportsIndex, overload

from host_daemon.control import SLACK_MASK
from protocol import messages as m

#: samples kept per statistic (the percentiles of `summary` are over the newest ones):
#: one minute at 1 kHz
STATS_WINDOW = 60_000


class Ring(deque[Any]):
    """A bounded ring of samples (collections.deque with maxlen) that also slices."""

    def __init__(self, maxlen: int = STATS_WINDOW, items: Iterable[Any] = ()) -> None:
        super().__init__(items, maxlen)

    @overload
    def __getitem__(self, i: SupportsIndex) -> Any: ...
    @overload
    def __getitem__(self, i: slice) -> list[Any]: ...

    def __getitem__(self, i: SupportsIndex | slice) -> Any:
        if isinstance(i, slice):
            return list(self)[i]
        return super().__getitem__(i)


def _ring() -> Ring:
    return Ring()


@dataclass
class CycleStats:
    cycles: int = 0
    sent: int = 0
    #: wall clock: cycles run as their period's telemetry was read, and cycles run at a
    #: deadline because no telemetry came in its period (on the last sample)
    arrival_cycles: int = 0
    deadline_cycles: int = 0
    #: host compute per cycle (estimation is per telemetry and counted separately), us
    compute_us: Ring = field(default_factory=_ring)
    estimate_us: Ring = field(default_factory=_ring)
    #: the board's own measurement of telemetry-out to command-in, per telemetry frame, us
    round_trip_us: Ring = field(default_factory=_ring)
    #: wall clock: from the read that brought a period's telemetry to the write of its answer
    #: (the host's share of the round trip), us
    answer_us: Ring = field(default_factory=_ring)
    #: rising edges of a tendon's slack flag; from the board's start (its tendons start
    #: slack, and their flags flicker while INIT takes them up) and after initialization
    slack_events: int = 0
    slack_events_after_init: int = 0
    watchdog_holds: int = 0
    #: telemetry frames that cannot be physical (`plausibility.implausible`), by reason, and
    #: the HOLDs they caused (sustained for IMPLAUSIBLE_HOLD_S)
    implausible_frames: int = 0
    implausible_by_reason: dict[str, int] = field(default_factory=dict)
    implausible_holds: int = 0
    _last_slack: int = 0

    def observe(self, t: m.Telemetry, initialized: bool) -> None:
        """The per-frame statistics of one telemetry frame (a `CycleSample`'s `telemetry` and
        `initialized`): the board's round trip, slack onsets."""
        if t.round_trip_us:
            self.round_trip_us.append(t.round_trip_us)
        slack = t.status_flags & SLACK_MASK
        if slack & ~self._last_slack:
            self.slack_events += 1
            if initialized:
                self.slack_events_after_init += 1
        self._last_slack = slack

    def keep_last(self) -> None:
        """(The rings are bounded by construction; kept for callers.)"""

    def rings(self) -> dict[str, Ring]:
        return {"compute_us": self.compute_us, "estimate_us": self.estimate_us,
                "round_trip_us": self.round_trip_us, "answer_us": self.answer_us}

    def summary(self) -> dict[str, Any]:
        def pct(xs: Ring, q: float) -> float | None:
            if not xs:
                return None
            ys = sorted(xs)
            return float(ys[min(len(ys) - 1, int(q * len(ys)))])

        return {
            "cycles": self.cycles, "sent": self.sent, "arrival_cycles": self.arrival_cycles,
            "deadline_cycles": self.deadline_cycles, "slack_events": self.slack_events,
            "slack_events_after_init": self.slack_events_after_init,
            "watchdog_holds": self.watchdog_holds,
            "implausible_frames": self.implausible_frames,
            "implausible_by_reason": dict(self.implausible_by_reason),
            "implausible_holds": self.implausible_holds,
            "stats_window": STATS_WINDOW,
            "compute_us": {"p50": pct(self.compute_us, 0.5), "p99": pct(self.compute_us, 0.99)},
            "estimate_us": {"p50": pct(self.estimate_us, 0.5),
                            "p99": pct(self.estimate_us, 0.99)},
            "answer_us": {"p50": pct(self.answer_us, 0.5), "p99": pct(self.answer_us, 0.99)},
            "round_trip_us": {"n": len(self.round_trip_us),
                              "p50": pct(self.round_trip_us, 0.5),
                              "p99": pct(self.round_trip_us, 0.99),
                              "p999": pct(self.round_trip_us, 0.999)},
        }
