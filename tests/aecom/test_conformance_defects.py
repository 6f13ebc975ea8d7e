"""The defect matrix: each defective board of `sim_board.defects` run with `--only` the checks
that cover it must FAIL them (the reference board passing the full checker is
test_conformance.py's). Also the SKIP rules and the requirement -> check table."""

from __future__ import annotations

import re
import time
from pathlib import Path

import pytest

from aecom import conformance as c
from aecom.conformance.registry import NOT_ON_THE_WIRE, requirements_table
from aecom.conformance.report import Recorder
from sim_board.defects import DEFECTS
from tests.aecom.test_conformance import board, conformance, statuses

ROOT = Path(__file__).resolve().parents[2]
STUCK = ("--fault", "stuck_torque:channel=0@0.3")
STALLED = ("--fault", "motor_stall:channel=0")

#: defect -> (the checks that must FAIL on it, extra board arguments)
MATRIX: dict[str, tuple[str, tuple[str, ...]]] = {
    "flags-clamp-without-clamping": ("out-of-range", ()),
    "ignores-velocity-limit": ("velocity-limit", ()),
    "ignores-slew-limit": ("slew-limit", ()),
    "hold-winds-out": ("hold", ()),
    "watchdog-late": ("watchdog", ()),
    "watchdog-early": ("watchdog", ()),
    "clears-latch-while-cause-persists": ("stuck-sensor", STUCK),
    "accepts-parameters-beyond-limits": ("limits", ()),
    "no-lockout": ("lockout", STALLED),
    "pong-flood-starves-telemetry": ("ping-flood", ()),
}


@pytest.mark.parametrize("defect", list(MATRIX))
def test_each_defect_fails_the_checks_that_cover_it(defect: str) -> None:
    only, extra = MATRIX[defect]
    start = time.monotonic()
    with board("--defect", defect, *extra) as url:
        code, report, err = conformance("--port", url, "--only", only)
    print(f"{defect}: {time.monotonic() - start:.1f} s")  # the matrix's budget, reported
    assert report is not None, err
    assert code == 1, err
    got = statuses(report)
    assert set(got) == set(only.split(","))
    assert all(s == "FAIL" for s in got.values()), err
    for name in got:
        assert re.search(rf"^FAIL {re.escape(name)}\s", err, re.M), err


def test_every_new_defect_is_in_the_matrix() -> None:
    old = {"no-watchdog", "bad-seq", "bad-crc", "no-nack"}  # test_conformance.py's
    assert set(DEFECTS) - old == set(MATRIX)


def test_the_good_board_with_a_stuck_sensor_keeps_the_latch() -> None:
    """R2 on the wire: the hostile host's clears are all refused (needs the firmware's R1/R2)."""
    with board(*STUCK) as url:
        code, report, err = conformance("--port", url, "--only", "stuck-sensor")
    assert report is not None, err
    failed = [i for i in report["checks"][0]["items"] if i["status"] != "PASS"]
    assert code == 0 and not failed, failed


def test_the_good_board_with_a_stalled_motor_locks_out() -> None:
    """R3 on the wire: three provoked stalls, LOCKOUT (needs the firmware's R3)."""
    with board(*STALLED) as url:
        code, report, err = conformance("--port", url, "--only", "lockout")
    assert report is not None, err
    failed = [i for i in report["checks"][0]["items"] if i["status"] != "PASS"]
    assert code == 0 and not failed, failed


def test_a_check_that_cannot_judge_is_a_skip_and_fails_the_run() -> None:
    """No sensor fault to check against: SKIP (not PASS), counted, exit 3 unless --allow-skip."""
    with board() as url:
        code, report, err = conformance("--port", url, "--only", "stuck-sensor")
        again, report2, _ = conformance("--port", url, "--only", "stuck-sensor", "--allow-skip")
    assert report is not None and report2 is not None, err
    assert statuses(report) == {"stuck-sensor": "SKIP"}
    assert report["summary"]["skip"] == 1 and code == 3, err
    assert "stuck_torque" in report["checks"][0]["items"][0]["expected"]
    assert again == 0 and report2["exit_code"] == 0


def test_the_result_model() -> None:
    r = Recorder("x", "")
    r.item("a", True, "", "")
    assert r.result("").status == "PASS"
    r.item("b", None, "no reply", "")
    res = r.result("")
    assert res.status == "SKIP" and "b: no reply" in res.measured
    r.item("c", False, "", "")
    assert r.result("").status == "FAIL"
    assert Recorder("y", "").result("").status == "SKIP"  # nothing judged


def test_every_check_names_requirements_and_every_requirement_has_a_check() -> None:
    covered = {rid for check in c.ALL_CHECKS.values() for rid in check.requirements}
    for check in c.ALL_CHECKS.values():
        assert check.requirements, check.name
        assert set(check.requirements) <= set(c.REQUIREMENTS), check.name
    missing = set(c.REQUIREMENTS) - covered
    assert missing == set(NOT_ON_THE_WIRE), missing
    assert not covered & set(NOT_ON_THE_WIRE)


def test_the_docs_carry_the_generated_requirement_table() -> None:
    text = (ROOT / "docs" / "conformance.md").read_text()
    assert requirements_table() in text, "regenerate: python -m aecom.conformance.registry"
