"""--realtime-priority: SCHED_FIFO for the control loop's thread when the kernel allows it,
reset on fork; refused, a reason and the thread unchanged."""

from __future__ import annotations

import os
import subprocess
import sys
import threading

import pytest

from host_daemon import realtime

pytestmark = pytest.mark.skipif(not hasattr(os, "sched_setscheduler"), reason="Linux only")


def _in_thread(fn: object) -> list[object]:
    """Runs `fn` in a fresh thread (a priority change stays with that thread)."""
    out: list[object] = []
    t = threading.Thread(target=lambda: out.append(fn()))  # type: ignore[operator]
    t.start()
    t.join()
    return out


def test_fifo_when_allowed_else_a_reason_and_unchanged() -> None:
    def body() -> tuple[str | None, str, str]:
        before = realtime.current_policy()
        refused = realtime.set_realtime_priority(10)
        during = realtime.current_policy()
        child = subprocess.run([sys.executable, "-c", "import os; print(os.sched_getscheduler(0))"],
                               capture_output=True, text=True, check=True).stdout.strip()
        realtime.set_realtime_priority(0)
        return refused, f"{before}|{during}", child

    ((refused, policies, child),) = _in_thread(body)  # type: ignore[misc]
    before, during = policies.split("|")
    if refused is None:
        assert during == "SCHED_FIFO 10"
        assert child == str(os.SCHED_OTHER)  # SCHED_RESET_ON_FORK: children run normally
    else:
        assert "CAP_SYS_NICE" in refused and during == before


def test_out_of_range_is_refused() -> None:
    with pytest.raises(ValueError, match=r"0\.\.99"):
        realtime.set_realtime_priority(100)
