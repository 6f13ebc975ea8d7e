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


def test_auto_is_fifo_50_on_a_wall_clock_loop_and_normal_in_lockstep() -> None:
    assert realtime.loop_priority(None, telemetry_driven=False) == realtime.AUTO_PRIORITY == 50
    assert realtime.loop_priority(None, telemetry_driven=True) == 0
    assert realtime.loop_priority(0, telemetry_driven=False) == 0  # asked for normal
    assert realtime.loop_priority(20, telemetry_driven=True) == 20  # asked: always
    assert realtime.parse_priority("auto") is None and realtime.parse_priority(" AUTO") is None
    assert realtime.parse_priority("0") == 0 and realtime.parse_priority("99") == 99
    for bad, why in (("100", r"0\.\.99 or auto"), ("-1", r"0\.\.99"), ("fifo", "not an integer"),
                     ("", "not an integer")):
        with pytest.raises(ValueError, match=why):
            realtime.parse_priority(bad)


class _Log:
    def __init__(self) -> None:
        self.events: list[tuple[str, str, dict[str, object]]] = []

    def info(self, event: str, **kw: object) -> None:
        self.events.append(("info", event, kw))

    def warning(self, event: str, **kw: object) -> None:
        self.events.append(("warning", event, kw))


def test_the_cli_applies_auto_after_the_session_and_says_what_it_got() -> None:
    """`aecom-daemon` (default auto): a wall-clock loop's thread SCHED_FIFO 50, or one warning
    naming the refusal; a lockstep loop's thread untouched, no log line."""
    from types import SimpleNamespace

    from host_daemon.cli import apply_realtime

    def body(telemetry_driven: bool) -> tuple[bool, str, list[tuple[str, str, dict[str, object]]]]:
        log = _Log()
        daemon: object = SimpleNamespace(telemetry_driven=telemetry_driven)
        changed = apply_realtime(None, daemon, log)  # type: ignore[arg-type]
        policy = realtime.current_policy()
        realtime.set_realtime_priority(0)
        return changed, policy, log.events

    ((changed, policy, events),) = _in_thread(lambda: body(False))  # type: ignore[misc]
    if changed:
        assert policy == "SCHED_FIFO 50" and events[0][:2] == ("info", "realtime_priority")
    else:
        assert policy.startswith("SCHED_OTHER")
        assert [e[:2] for e in events] == [("warning", "realtime_priority_refused")]
        assert "normal scheduling" in str(events[0][2]["note"])
    ((changed, policy, events),) = _in_thread(lambda: body(True))  # type: ignore[misc]
    assert not changed and policy.startswith("SCHED_OTHER") and events == []
