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

import os

#: the highest priority the flag accepts (Linux: 1..99)
MAX_PRIORITY = 99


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
