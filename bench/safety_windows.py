"""bench_safety.py's (b): the missed-cycles ratio from interleaved quiet and flooded windows,
with a band, and what each window cost (where the flooded windows' stalls come from).

A *missed cycle* is a deadline of the daemon's timer that passed without its cycle running
(`TimerStats.missed`); a *stall* is one late wake-up, which misses one deadline or more. Per
stall the probe reads the loop thread's schedstat before and after, so each stall is split
into the time the thread ran (the daemon busy: Python, a GC pause), the time it was runnable
but waiting for the CPU (another process on its core) and the rest (asleep: the wake-up
itself came late, or the loop was blocked in a system call).
"""

from __future__ import annotations

import gc
import math
import os
import random
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

#: the band's level (two-sided)
LEVEL = 0.90


# ------------------------------------------------------------------------------ intervals


def _log_binom_pmf(k: int, n: int, p: float) -> float:
    if p <= 0.0:
        return 0.0 if k == 0 else -math.inf
    if p >= 1.0:
        return 0.0 if k == n else -math.inf
    return (math.lgamma(n + 1) - math.lgamma(k + 1) - math.lgamma(n - k + 1)
            + k * math.log(p) + (n - k) * math.log1p(-p))


def _binom_cdf(k: int, n: int, p: float) -> float:
    """P(X <= k), X ~ Binomial(n, p)."""
    if k < 0:
        return 0.0
    if k >= n:
        return 1.0
    return min(1.0, sum(math.exp(_log_binom_pmf(i, n, p)) for i in range(k + 1)))


def _bisect(f: Callable[[float], float], target: float) -> float:
    """p in [0, 1] with f(p) = target, f decreasing in p."""
    lo, hi = 0.0, 1.0
    for _ in range(60):
        mid = (lo + hi) / 2
        if f(mid) > target:
            lo = mid
        else:
            hi = mid
    return (lo + hi) / 2


def clopper_pearson(x: int, n: int, level: float = LEVEL) -> tuple[float, float]:
    """The exact (Clopper-Pearson) two-sided interval of a binomial proportion x/n."""
    if n == 0:
        return 0.0, 1.0
    a = (1 - level) / 2
    # lo: P(X >= x) = a, i.e. P(X <= x - 1) = 1 - a; hi: P(X <= x) = a
    lo = 0.0 if x == 0 else _bisect(lambda p: _binom_cdf(x - 1, n, p), 1 - a)
    hi = 1.0 if x == n else _bisect(lambda p: _binom_cdf(x, n, p), a)
    return lo, hi


def rate_ratio(x_f: int, c_f: int, x_q: int, c_q: int) -> float:
    """(x_f / c_f) / (x_q / c_q): misses per cycle flooded over quiet (0/0 is 1, x/0 inf)."""
    if c_f <= 0 or c_q <= 0:
        return math.nan
    if x_q == 0:
        return 1.0 if x_f == 0 else math.inf
    return (x_f / c_f) / (x_q / c_q)


def poisson_band(x_f: int, c_f: int, x_q: int, c_q: int,
                 level: float = LEVEL) -> tuple[float, float]:
    """The exact conditional interval of a ratio of two Poisson rates: given n = x_f + x_q,
    x_f is Binomial(n, pi) with pi = R c_f / (R c_f + c_q); Clopper-Pearson on pi, mapped to
    R. It assumes independent misses, which stalls (one stall, several misses) are not: read
    it as the narrowest band the counts allow, and the bootstrap over pairs as the honest one."""
    n = x_f + x_q
    if n == 0 or c_f <= 0 or c_q <= 0:
        return 0.0, math.inf
    lo, hi = clopper_pearson(x_f, n, level)

    def r(p: float) -> float:
        return math.inf if p >= 1.0 else p / (1 - p) * c_q / c_f

    return r(lo), r(hi)


def bootstrap_band(pairs: Sequence[tuple[int, int, int, int]], level: float = LEVEL,
                   resamples: int = 4000, seed: int = 1) -> tuple[float, float]:
    """The percentile bootstrap over window pairs ((x_q, c_q, x_f, c_f) each: one quiet and
    one flooded window of the same minute) of the ratio of summed rates; keeps whatever makes
    one pair's windows alike (the machine's load that minute, bursts of misses)."""
    if not pairs:
        return math.nan, math.nan
    rng = random.Random(seed)
    rs: list[float] = []
    for _ in range(resamples):
        pick = [pairs[rng.randrange(len(pairs))] for _ in pairs]
        rs.append(rate_ratio(sum(p[2] for p in pick), sum(p[3] for p in pick),
                             sum(p[0] for p in pick), sum(p[1] for p in pick)))
    rs.sort()
    a = (1 - level) / 2
    return rs[int(a * (len(rs) - 1))], rs[int((1 - a) * (len(rs) - 1))]


def verdict(lo: float, hi: float, target: float) -> str:
    """met: the whole band at or below the target; NOT met: the whole band above it."""
    if hi <= target:
        return "met"
    if lo > target:
        return "NOT met"
    return "undecided (the band straddles the target: run longer)"


# ---------------------------------------------------------------------------------- probe


def _schedstat(fd: int) -> tuple[int, int]:
    """(ns on the CPU, ns runnable but waiting) of the thread whose schedstat fd is."""
    fields = os.pread(fd, 128, 0).split()
    return int(fields[0]), int(fields[1])


def cpu_s(pid: int | None) -> float:
    """A process's user + system CPU time (all its threads), seconds; nan when gone."""
    if pid is None:
        return math.nan
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return math.nan
    rest = stat[stat.rindex(")") + 2:].split()
    return (int(rest[11]) + int(rest[12])) / os.sysconf("SC_CLK_TCK")


@dataclass
class Stall:
    t: float
    missed: int
    wall_s: float
    ran_s: float
    waited_s: float
    gc_s: float


@dataclass
class Probe:
    """Counts in the daemon's process: its timer's stalls (split by schedstat), GC pauses, the
    messages from the bridge process. Install once; `snapshot()` at each window's edges."""

    period_s: float
    stalls: list[Stall] = field(default_factory=list)
    gc_pauses: list[tuple[float, float, int]] = field(default_factory=list)
    bridge_messages: int = 0
    _gc_t0: float = 0.0
    _fd: int = -1
    _last: tuple[float, int, int, int] = (0.0, 0, 0, 0)
    _restore: Callable[[], None] = lambda: None

    def install(self, daemon: Any) -> None:
        timer = daemon._timer
        assert timer is not None
        tid = getattr(os, "gettid", os.getpid)()
        self._fd = os.open(f"/proc/self/task/{tid}/schedstat", os.O_RDONLY)
        inner = timer.callback
        stats = timer.stats

        def callback() -> None:
            now = time.monotonic()
            ran, waited = _schedstat(self._fd)
            t_last, ran_last, waited_last, missed_last = self._last
            if stats.missed > missed_last and t_last:
                since = now - t_last
                gc_s = sum(min(e, now) - max(s, t_last) for s, e, _ in self.gc_pauses[-8:]
                           if e > t_last and s < now)
                self.stalls.append(Stall(now, stats.missed - missed_last, since,
                                         (ran - ran_last) * 1e-9, (waited - waited_last) * 1e-9,
                                         gc_s))
            inner()
            # after the cycle's own work: the next interval is the loop's idle time + wake-up
            ran, waited = _schedstat(self._fd)
            self._last = (time.monotonic(), ran, waited, stats.missed)

        timer.callback = callback
        self._restore = lambda: setattr(timer, "callback", inner)
        gc.callbacks.append(self._on_gc)
        bridge = getattr(daemon, "mqtt_bridge", None)
        if bridge is not None and hasattr(bridge, "_handle"):
            self.count_bridge(bridge)

    def count_bridge(self, bridge: Any) -> None:
        handle = bridge._handle

        def counted(message: tuple[Any, ...]) -> None:
            self.bridge_messages += 1
            handle(message)

        bridge._handle = counted

    def _on_gc(self, phase: str, info: dict[str, Any]) -> None:
        if phase == "start":
            self._gc_t0 = time.monotonic()
        else:
            self.gc_pauses.append((self._gc_t0, time.monotonic(), int(info["generation"])))
            if len(self.gc_pauses) > 100_000:
                del self.gc_pauses[:50_000]

    def uninstall(self) -> None:
        self._restore()
        if self._on_gc in gc.callbacks:
            gc.callbacks.remove(self._on_gc)
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1

    def between(self, t0: float, t1: float) -> dict[str, Any]:
        """What happened in [t0, t1): stalls (count, misses, largest, their split), GC."""
        st = [s for s in self.stalls if t0 <= s.t < t1]
        gp = [(e - s, g) for s, e, g in self.gc_pauses if t0 <= s < t1]
        return {
            "stalls": len(st), "stall_misses": sum(s.missed for s in st),
            "largest": max((s.missed for s in st), default=0),
            "stall_ran_s": sum(s.ran_s for s in st), "stall_waited_s": sum(s.waited_s for s in st),
            "stall_wall_s": sum(s.wall_s for s in st), "stall_gc_s": sum(s.gc_s for s in st),
            "by_waiting": sum(s.waited_s > max(s.ran_s, s.wall_s / 2) for s in st),
            "by_running": sum(s.ran_s > max(s.waited_s, s.wall_s / 2) for s in st),
            "gc": [sum(1 for _, g in gp if g == k) for k in range(3)],
            "gc_max_ms": max((d for d, _ in gp), default=0.0) * 1e3,
            "gc_total_ms": sum(d for d, _ in gp) * 1e3,
        }
