"""Periodic wake-ups at absolute deadlines, counting missed cycles instead of bursting.

On Linux a `timerfd` (CLOCK_MONOTONIC, absolute first expiry, fixed interval) is read from the
asyncio event loop: the kernel keeps the deadlines `start + k * period` (no drift), and one
read returns how many deadlines passed since the last one, so a late wake-up counts the
missed cycles and runs the cycle once (as ros2_control does). asyncio's own `call_at` is
millisecond-grained on Linux (its selector timeout is rounded), which a timerfd is not; it is
the fallback where timerfd is unavailable.
"""

from __future__ import annotations

import asyncio
import ctypes
import ctypes.util
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field

_CLOCK_MONOTONIC = 1
_TFD_NONBLOCK = 0o4000
_TFD_CLOEXEC = 0o2000000
_TFD_TIMER_ABSTIME = 1


class _Timespec(ctypes.Structure):
    _fields_ = [("tv_sec", ctypes.c_long), ("tv_nsec", ctypes.c_long)]


class _Itimerspec(ctypes.Structure):
    _fields_ = [("it_interval", _Timespec), ("it_value", _Timespec)]


def _libc() -> ctypes.CDLL | None:
    try:
        lib = ctypes.CDLL(ctypes.util.find_library("c") or None, use_errno=True)
        lib.timerfd_create  # noqa: B018  (probe the symbol)
        return lib
    except (OSError, AttributeError):
        return None


_LIBC = _libc()


def timerfd_available() -> bool:
    return _LIBC is not None


@dataclass
class TimerStats:
    cycles: int = 0
    #: deadlines that passed without their cycle running (the wake-up came too late)
    missed: int = 0
    #: wake-up delay after the deadline of the last cycle, seconds
    last_latency_s: float = 0.0
    #: (monotonic time, deadlines missed) of the first late wake-ups, to tell when they were
    late_wakeups: list[tuple[float, int]] = field(default_factory=list)


class PeriodicTimer:
    """Calls `callback()` once per period at absolute deadlines from the event loop."""

    def __init__(self, period_s: float, callback: Callable[[], None], *,
                 use_timerfd: bool = True) -> None:
        if period_s <= 0:
            raise ValueError("period_s must be > 0")
        self.period_s = period_s
        self.callback = callback
        self.stats = TimerStats()
        self.use_timerfd = use_timerfd and timerfd_available()
        self._fd: int | None = None
        self._handle: asyncio.TimerHandle | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._start = 0.0
        #: monotonic time of start()
        self.started_at = 0.0
        self._k = 0

    def start(self) -> None:
        self._loop = asyncio.get_running_loop()
        self.started_at = time.monotonic()
        self._start = self.started_at + self.period_s
        self._k = 0
        if self.use_timerfd:
            assert _LIBC is not None
            fd = _LIBC.timerfd_create(_CLOCK_MONOTONIC, _TFD_NONBLOCK | _TFD_CLOEXEC)
            if fd < 0:
                raise OSError(ctypes.get_errno(), "timerfd_create failed")
            self._fd = fd
            self._arm()
            self._loop.add_reader(fd, self._on_timerfd)
        else:
            self._schedule()

    def _arm(self) -> None:
        """(Re)programs the timerfd: first expiry at deadline k, then every period."""
        assert _LIBC is not None and self._fd is not None
        first = self._deadline(self._k)
        spec = _Itimerspec()
        spec.it_value.tv_sec = int(first)
        spec.it_value.tv_nsec = int((first % 1.0) * 1e9)
        spec.it_interval.tv_sec = int(self.period_s)
        spec.it_interval.tv_nsec = int((self.period_s % 1.0) * 1e9)
        if _LIBC.timerfd_settime(self._fd, _TFD_TIMER_ABSTIME, ctypes.byref(spec), None) != 0:
            raise OSError(ctypes.get_errno(), "timerfd_settime failed")

    def shift_phase(self, delta_s: float) -> None:
        """Moves every future deadline by delta_s (|delta| < one period): phase-locks the loop
        to an outside clock (the board's telemetry) without a burst or a skipped count."""
        delta_s = (delta_s + self.period_s / 2) % self.period_s - self.period_s / 2
        self._start += delta_s
        if self._fd is not None:
            self._arm()
        elif self._handle is not None:
            self._handle.cancel()
            self._schedule()

    def phase_of(self, t: float) -> float:
        """Where monotonic time t falls within the timer's period, in [0, period)."""
        return (t - self._start) % self.period_s

    def _deadline(self, k: int) -> float:
        return self._start + k * self.period_s

    def _on_timerfd(self) -> None:
        assert self._fd is not None
        try:
            expirations = int.from_bytes(os.read(self._fd, 8), "little")
        except BlockingIOError:
            return
        self._k += expirations
        self._run(expirations)

    def _schedule(self) -> None:
        assert self._loop is not None
        # call_at takes the loop's clock, which is time.monotonic() on Linux
        self._handle = self._loop.call_at(self._deadline(self._k), self._on_call_at)

    def _on_call_at(self) -> None:
        now = time.monotonic()
        expirations = int((now - self._deadline(self._k)) // self.period_s) + 1
        self._k += expirations
        self._run(expirations)
        self._schedule()

    def _run(self, expirations: int) -> None:
        st = self.stats
        st.cycles += 1
        st.missed += expirations - 1
        if expirations > 1 and len(st.late_wakeups) < 1000:
            st.late_wakeups.append((time.monotonic(), expirations - 1))
        st.last_latency_s = time.monotonic() - self._deadline(self._k - 1)
        self.callback()

    def stop(self) -> None:
        if self._fd is not None:
            assert self._loop is not None
            self._loop.remove_reader(self._fd)
            os.close(self._fd)
            self._fd = None
        if self._handle is not None:
            self._handle.cancel()
            self._handle = None
