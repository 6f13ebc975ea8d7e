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


def test_a_short_fair_slice_when_the_kernel_has_custom_slices_nice_kept() -> None:
    def body() -> tuple[str | None, float | None, float | None, int, int, str | None]:
        nice0 = os.nice(0)
        refused = realtime.set_fair_slice(0.0003)
        during = realtime.fair_slice_s()
        nice1 = os.nice(0)
        reset = realtime.set_fair_slice(0)
        return refused, during, realtime.fair_slice_s(), nice0, nice1, reset

    ((refused, during, after, nice0, nice1, reset),) = _in_thread(body)  # type: ignore[misc]
    assert nice1 == nice0  # sched_setattr sets the nice value too: the one read back is kept
    if refused is None:
        assert during == pytest.approx(0.0003) and reset is None
        assert after is not None and after != pytest.approx(0.0003)  # the kernel's default
    else:
        assert isinstance(refused, str) and refused


def test_a_slice_out_of_the_kernels_bounds_is_refused() -> None:
    for bad in (0.00005, 0.2, -1.0):
        with pytest.raises(ValueError, match="slice must be"):
            realtime.set_fair_slice(bad)


def test_no_short_slice_under_fifo() -> None:
    def body() -> tuple[str | None, str | None]:
        refused = realtime.set_realtime_priority(10)
        try:
            return refused, realtime.set_fair_slice()
        finally:
            realtime.set_realtime_priority(0)

    ((fifo_refused, slice_refused),) = _in_thread(body)  # type: ignore[misc]
    if fifo_refused is None:
        assert slice_refused is not None and "normal scheduling" in slice_refused
