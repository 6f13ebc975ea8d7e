"""Real-time scheduling for the control loop's thread, as ros2_control does for its
controller manager (`thread_priority`): SCHED_FIFO at a priority above every normal process,
so the loop's wake-ups are not queued behind the broker, the MQTT bridge or a compiler on
the same core. Needs CAP_SYS_NICE (root, or `ulimit -r` / `/etc/security/limits.conf`'s
`rtprio` for the user); refused, the daemon says so and runs as before.

`SCHED_RESET_ON_FORK` is set with it: the processes the daemon starts (the MQTT bridge's fork
server, a board in tests) run with normal scheduling. Threads the loop's thread starts later
inherit it (the event loop's executor threads; the MQTT bridge's thread with
`isolation="thread"`, which is one more reason the bridge is a process by default).
Linux's real-time throttling (`/proc/sys/kernel/sched_rt_runtime_us`, 95 % by default) keeps
a runaway loop from locking the machine.
"""

from __future__ import annotations

import ctypes
import os
from typing import Any

#: the highest priority the flag accepts (Linux: 1..99)
MAX_PRIORITY = 99
#: `--realtime-priority auto` (the default) on a wall-clock loop: ros2_control's default
#: `thread_priority`
AUTO_PRIORITY = 50


def loop_priority(requested: int | None, telemetry_driven: bool) -> int:
    """The loop thread's SCHED_FIFO priority (0: normal scheduling): `requested` when given,
    else (auto) AUTO_PRIORITY when the loop keeps real-time deadlines and 0 when the board's
    lockstep telemetry drives it (no deadline to keep; the run is deterministic anyway)."""
    if requested is not None:
        return requested
    return 0 if telemetry_driven else AUTO_PRIORITY


def parse_priority(text: str) -> int | None:
    """`--realtime-priority`: "auto" (None) or an integer 0..MAX_PRIORITY; ValueError else."""
    if text.strip().lower() == "auto":
        return None
    try:
        value = int(text)
    except ValueError:
        raise ValueError(f"not an integer or auto: {text!r}") from None
    if not 0 <= value <= MAX_PRIORITY:
        raise ValueError(f"must be 0..{MAX_PRIORITY} or auto, not {value}")
    return value


def set_realtime_priority(priority: int) -> str | None:
    """SCHED_FIFO at `priority` (1..99) for the calling thread, or back to normal scheduling
    for 0; returns None when done, else why the kernel refused (the thread is unchanged)."""
    if not 0 <= priority <= MAX_PRIORITY:
        raise ValueError(f"realtime priority must be 0..{MAX_PRIORITY}, not {priority}")
    if not hasattr(os, "sched_setscheduler"):
        return "this platform has no sched_setscheduler"
    try:
        if priority == 0:
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
        else:
            os.sched_setscheduler(0, os.SCHED_FIFO | os.SCHED_RESET_ON_FORK,
                                  os.sched_param(priority))
    except OSError as e:
        return f"{e.strerror or e} (needs CAP_SYS_NICE or an rtprio limit)"
    return None


def current_policy() -> str:
    """The calling thread's scheduling policy and priority, for the log."""
    policy = os.sched_getscheduler(0) & ~getattr(os, "SCHED_RESET_ON_FORK", 0)
    name = {os.SCHED_OTHER: "SCHED_OTHER", os.SCHED_FIFO: "SCHED_FIFO",
            os.SCHED_RR: "SCHED_RR"}.get(policy, str(policy))
    return f"{name} {os.sched_getparam(0).sched_priority}"


# ------------------------------------------------------------------------------------------
# a short EEVDF slice: no privilege, normal scheduling
# ------------------------------------------------------------------------------------------

#: the loop thread's requested slice under normal scheduling (Linux >= 6.12's EEVDF takes a
#: fair task's `sched_attr.sched_runtime` as its slice): shorter than the default (0.75 ms x
#: (1 + log2 CPUs)), so its wake-up gets an earlier virtual deadline and preempts the task
#: running on its core (PREEMPT_SHORT) instead of waiting for that task's slice to end
LOOP_SLICE_S = 0.0002
#: the kernel's bounds of a custom slice (0.1 ms .. 100 ms)
MIN_SLICE_S, MAX_SLICE_S = 0.0001, 0.1
#: sched_setattr / sched_getattr by machine (glibc has no wrapper)
_SYSCALLS = {"x86_64": (314, 315), "aarch64": (274, 275), "armv7l": (380, 381),
             "armv6l": (380, 381), "i686": (351, 352)}


class _SchedAttr(ctypes.Structure):
    _fields_ = [("size", ctypes.c_uint32), ("policy", ctypes.c_uint32),
                ("flags", ctypes.c_uint64), ("nice", ctypes.c_int32),
                ("priority", ctypes.c_uint32), ("runtime_ns", ctypes.c_uint64),
                ("deadline_ns", ctypes.c_uint64), ("period_ns", ctypes.c_uint64),
                ("util_min", ctypes.c_uint32), ("util_max", ctypes.c_uint32)]


def _sched_attr(pid: int = 0) -> tuple[Any, tuple[int, int], _SchedAttr] | str:
    numbers = _SYSCALLS.get(os.uname().machine) if hasattr(os, "uname") else None
    if numbers is None:
        return "no sched_setattr on this machine"
    try:
        libc = ctypes.CDLL(None, use_errno=True)
    except OSError as e:
        return f"no libc: {e}"
    attr = _SchedAttr()
    if libc.syscall(numbers[1], pid, ctypes.byref(attr), ctypes.sizeof(attr), 0) != 0:
        return f"sched_getattr: {os.strerror(ctypes.get_errno())}"
    return libc, numbers, attr


def fair_slice_s(pid: int = 0) -> float | None:
    """The slice of the calling thread (or thread `pid`) under normal scheduling (its
    sched_runtime: 0 is the kernel's default), or None when it cannot be read."""
    got = _sched_attr(pid)
    return None if isinstance(got, str) else got[2].runtime_ns * 1e-9


def set_fair_slice(slice_s: float = LOOP_SLICE_S, pid: int = 0) -> str | None:
    """Asks for an EEVDF slice of `slice_s` (0: the kernel's default) for the calling thread
    (or thread `pid`) when it is under normal scheduling (SCHED_OTHER; its nice and policy
    unchanged; no privilege needed for one's own); returns None when done, else why not (an
    older kernel, another policy): the thread is unchanged. Inherited by fork."""
    if slice_s != 0 and not MIN_SLICE_S <= slice_s <= MAX_SLICE_S:
        raise ValueError(f"slice must be {MIN_SLICE_S * 1e3:g}..{MAX_SLICE_S * 1e3:g} ms, "
                         f"not {slice_s * 1e3:g} ms")
    got = _sched_attr(pid)
    if isinstance(got, str):
        return got
    libc, numbers, attr = got
    if attr.policy != os.SCHED_OTHER:
        return f"the thread is not under normal scheduling (policy {attr.policy})"
    attr.size = ctypes.sizeof(attr)
    attr.flags = 0  # the nice value read back is kept: sched_setattr sets it too
    attr.runtime_ns = round(slice_s * 1e9)
    if libc.syscall(numbers[0], pid, ctypes.byref(attr), 0) != 0:
        return f"sched_setattr: {os.strerror(ctypes.get_errno())}"
    after = fair_slice_s(pid)
    if slice_s and (after is None or abs(after - slice_s) > 1e-6):
        return "the kernel ignored the slice (EEVDF custom slices need Linux >= 6.12)"
    return None
