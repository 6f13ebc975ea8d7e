"""The defect matrix and the traceability of the spec's requirements.

Every defective board of `sim_board.defects` runs with `--only` the checks that cover the
requirement it breaks and must FAIL them (the reference board passing the full checker is
test_conformance.py's; every defect against every check is bench/bench_conformance_matrix.py).
The boards run in parallel threads (each a process of its own), the matrix's time is printed.
Also: every MUST of protocol/PROTOCOL.md has a check, a daemon test or the page's
"not observable on the wire" mark; every checked MUST has a defect that breaks it; the SKIP
rules; the generated requirement table of docs/conformance.md."""

from __future__ import annotations

import re
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from aecom import conformance as c
from aecom.conformance.registry import ALL_CHECKS, requirements_table
from aecom.conformance.report import Recorder
from aecom.conformance.requirements import HOST_TESTS, load_requirements, parse_requirements
from sim_board.defects import BOARD_ARGS, BREAKS, DEFECTS, MUST_FAIL, defects_table
from tests.aecom.test_conformance import board, conformance, statuses

ROOT = Path(__file__).resolve().parents[2]
STUCK = ("--fault", "stuck_torque:channel=0@0.3")
STALLED = ("--fault", "motor_stall:channel=0")
#: boards run at once (each is a real-time process; the machine has 2 cores)
WORKERS = 3

#: defect -> (the checks that must FAIL on it, extra board arguments)
MATRIX: dict[str, tuple[str, tuple[str, ...]]] = {
    name: (",".join(checks), BOARD_ARGS.get(name, ())) for name, checks in MUST_FAIL.items()}


def _run_defect(defect: str) -> tuple[str, float, str | None]:
    """One defect's row, run again once when it did not fail (a board overloaded by this
    machine is not judged: SKIP); returns (defect, seconds, what went wrong or None)."""
    first = _run_defect_once(defect)
    if first[2] is None:
        return first
    again = _run_defect_once(defect)
    return defect, first[1] + again[1], None if again[2] is None else \
        f"{first[2]}; again: {again[2]}"


def _run_defect_once(defect: str) -> tuple[str, float, str | None]:
    only, extra = MATRIX[defect]
    start = time.monotonic()
    with board("--defect", defect, *extra) as url:
        code, report, err = conformance("--port", url, "--only", only)
    took = time.monotonic() - start
    if report is None:
        return defect, took, f"no report: {err[-400:]}"
    got = statuses(report)
    if code != 1 or set(got) != set(only.split(",")) or \
            any(s != "FAIL" for s in got.values()):
        return defect, took, f"exit {code}, {got}"
    for name in got:
        if not re.search(rf"^FAIL {re.escape(name)}\s", err, re.M):
            return defect, took, f"no FAIL line for {name}"
    return defect, took, None


def test_the_defect_matrix() -> None:
    """Each defect fails every check of its row (in parallel; the time is printed)."""
    start = time.monotonic()
    with ThreadPoolExecutor(max_workers=WORKERS) as pool:
        rows = list(pool.map(_run_defect, MATRIX))
    total = time.monotonic() - start
    slowest = sorted(rows, key=lambda r: -r[1])[:3]
    print(f"defect matrix: {len(rows)} defects in {total:.1f} s with {WORKERS} workers "
          f"(slowest: {', '.join(f'{d} {t:.1f} s' for d, t, _ in slowest)})")
    wrong = {d: why for d, _, why in rows if why is not None}
    assert not wrong, wrong


def test_every_defect_is_in_the_matrix_and_breaks_named_requirements() -> None:
    assert set(DEFECTS) == set(MATRIX) == set(BREAKS)
    reqs = load_requirements()
    for defect, (only, _) in MATRIX.items():
        broken = set(BREAKS[defect])
        assert broken <= set(reqs), defect
        for name in only.split(","):
            # a row's checks verify (at least one of) the requirements the defect breaks
            assert broken & set(ALL_CHECKS[name].requirements), (defect, name)


def test_every_must_is_traced() -> None:
    """A MUST of the page has a check (board) or a daemon test (host), or the page says why it
    is not observable on the wire; every checked MUST has a defect that breaks it."""
    reqs = load_requirements()
    assert len(reqs) >= 60
    checked = {rid for check in ALL_CHECKS.values() for rid in check.requirements}
    assert checked <= set(reqs), checked - set(reqs)
    broken = {rid for ids in BREAKS.values() for rid in ids}
    untraced = []
    for rid, req in reqs.items():
        if not req.must:
            continue
        traced = rid in checked if req.board else bool(HOST_TESTS.get(rid))
        if not traced and not req.not_observable:
            untraced.append(rid)
        if req.board and rid in checked:
            assert rid in broken, f"{rid} is checked but no defect breaks it"
    assert not untraced, f"MUSTs with neither a check nor a reason: {untraced}"
    assert set(HOST_TESTS) <= {r for r in reqs if not reqs[r].board}


def test_the_host_tests_named_exist() -> None:
    for rid, tests in HOST_TESTS.items():
        for test in tests:
            path, name = test.split("::")
            text = (ROOT / path).read_text()
            assert re.search(rf"^(async )?def {name}\(", text, re.M), (rid, test)


def test_the_requirement_parser() -> None:
    text = ("intro\n- **BRD-X-1** The board MUST do it.\n  *Not observable on the wire:* a "
            "reason.\n- **HST-X-2** A host MAY.\n\n- **BRD-X-3** MUST\n  go on\n\nprose\n")
    reqs = parse_requirements(text)
    assert list(reqs) == ["BRD-X-1", "HST-X-2", "BRD-X-3"]
    assert reqs["BRD-X-1"].not_observable == "a reason."
    assert not reqs["HST-X-2"].must and reqs["BRD-X-3"].text == "MUST go on"
    try:
        parse_requirements("- **BRD-X-1** a\n- **BRD-X-1** b\n")
    except ValueError as e:
        assert "twice" in str(e)
    else:
        raise AssertionError("a duplicate ID must be refused")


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


def test_every_check_names_requirements() -> None:
    for check in c.ALL_CHECKS.values():
        assert check.requirements, check.name
        assert set(check.requirements) <= set(c.REQUIREMENTS), check.name


def test_the_docs_carry_the_generated_tables() -> None:
    text = (ROOT / "docs" / "conformance.md").read_text()
    assert requirements_table() in text, "regenerate: python -m aecom.conformance.registry"
    assert defects_table() in text, "regenerate: python -m sim_board.defects"
