"""The daemon's loop statistics: counters and bounded rings of per-cycle timings."""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from typing import Any, SupportsIndex, overload

import numpy as np

from host_daemon.control import SLACK_MASK
from protocol import messages as m

#: samples kept per statistic (the percentiles of `summary` are over the newest ones):
#: one minute at 1 kHz
STATS_WINDOW = 60_000


class Ring:
    """A bounded ring of float samples, preallocated: one float64 array of `maxlen` allocated
    at construction (8 B a sample), so the process's memory does not grow as it fills and the
    garbage collector has no per-sample objects to traverse (a deque of Python floats costs
    ~32 B a sample, allocated as it fills). Iterates and indexes oldest first; a slice is a list.
    `total` counts every sample appended, also those overwritten since."""

    __slots__ = ("_buf", "_len", "_next", "maxlen", "total")

    def __init__(self, maxlen: int = STATS_WINDOW, items: Iterable[float] = ()) -> None:
        if maxlen < 1:
            raise ValueError("maxlen must be >= 1")
        self.maxlen = maxlen
        self._buf = np.empty(maxlen, dtype=np.float64)
        self._buf.fill(0.0)  # touched now: its pages are resident from the start
        self._next = 0
        self._len = 0
        self.total = 0
        for x in items:
            self.append(x)

    def append(self, x: float) -> None:
        self._buf[self._next] = x
        self._next = self._next + 1 if self._next + 1 < self.maxlen else 0
        if self._len < self.maxlen:
            self._len += 1
        self.total += 1

    def since(self, mark: int) -> list[float]:
        """The samples appended after `total` was `mark`, oldest first (those the ring still
        holds: at most `maxlen`)."""
        fresh = min(max(0, self.total - mark), self._len)
        return self[self._len - fresh:] if fresh else []

    def clear(self) -> None:
        self._next = self._len = 0

    def __len__(self) -> int:
        return self._len

    def __bool__(self) -> bool:
        return self._len > 0

    def values(self) -> np.ndarray[Any, np.dtype[np.float64]]:
        """The samples, oldest first (a new array)."""
        if self._len < self.maxlen:
            return self._buf[:self._len].copy()
        return np.concatenate((self._buf[self._next:], self._buf[:self._next]))

    def __iter__(self) -> Iterator[float]:
        return iter(self.values().tolist())

    @overload
    def __getitem__(self, i: SupportsIndex) -> float: ...
    @overload
    def __getitem__(self, i: slice) -> list[Any]: ...  # floats (Any: callers' int lists)

    def __getitem__(self, i: SupportsIndex | slice) -> float | list[Any]:
        if isinstance(i, slice):
            return list(self.values()[i].tolist())
        k = i.__index__()
        if k < 0:
            k += self._len
        if not 0 <= k < self._len:
            raise IndexError("Ring index out of range")
        return float(self._buf[(self._next - self._len + k) % self.maxlen])

    def percentile(self, q: float) -> float | None:
        """The sample at rank int(q * n) of the n held (sorted), or None when empty."""
        if not self._len:
            return None
        k = min(self._len - 1, int(q * self._len))
        return float(np.partition(self._buf[:self._len], k)[k])

    def __repr__(self) -> str:
        return f"Ring(maxlen={self.maxlen}, len={self._len}, total={self.total})"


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
            return xs.percentile(q)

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
