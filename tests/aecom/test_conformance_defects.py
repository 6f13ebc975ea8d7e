"""The defect matrix and the traceability of the spec's requirements.

Every defective board of `sim_board.defects` runs with `--only` the checks that cover the
requirement it breaks and must FAIL them (the reference board passing the full checker is
test_conformance.py's; every defect against every check is bench/bench_conformance_matrix.py).
Four rows also run a check the defect must not break, which must PASS (a checker that fails
every defective board for anything is no better than one that passes them). The boards run in
parallel threads, each board a process of its own forked from one that imported the board
(board_zygote.py), the checker in a process that stays up (checker_pool.py): the imports are
paid once, not per row; the matrix's time is printed.
Also: every MUST of protocol/PROTOCOL.md has a check, a daemon test or the page's
"not observable on the wire" mark; every checked MUST has a defect that breaks it; the SKIP
rules; the generated requirement table of docs/conformance.md."""

from __future__ import annotations

import re
import time
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

from aecom import conformance as c
from aecom.conformance.registry import ALL_CHECKS, requirements_table
from aecom.conformance.report import Recorder
from aecom.conformance.requirements import HOST_TESTS, load_requirements, parse_requirements
from sim_board.defects import BOARD_ARGS, BREAKS, DEFECTS, MUST_FAIL, defects_table
from tests.aecom.board_zygote import BoardZygote
from tests.aecom.checker_pool import CheckerPool
from tests.aecom.test_conformance import statuses

ROOT = Path(__file__).resolve().parents[2]
STUCK = ("--fault", "stuck_torque:channel=0@0.3")
STALLED = ("--fault", "motor_stall:channel=0")
#: boards run at once (each is a real-time process; the machine has 2 cores)
WORKERS = 3

#: defect -> (the checks that must FAIL on it, extra board arguments)
MATRIX: dict[str, tuple[str, tuple[str, ...]]] = {
    name: (",".join(checks), BOARD_ARGS.get(name, ())) for name, checks in MUST_FAIL.items()}

#: defect -> checks run on its row that must PASS: the defect breaks only what it claims to
#: (the cross product of bench/bench_conformance_matrix.py has every such cell)
MUST_PASS: dict[str, tuple[str, ...]] = {
    "bad-seq": ("integrity",),
    "bad-crc": ("sequence",),
    "no-nack": ("handshake",),
    "no-watchdog": ("ping",),
}


@dataclass
class Row:
    defect: str
    took_s: float
    #: what went wrong, or None
    wrong: str | None
    report: dict[str, Any] | None
    err: str


@dataclass
class Workers:
    """The checker processes and the board zygote the matrix's threads share."""

    checkers: CheckerPool
    boards: BoardZygote


def _run_defect(pool: Workers, defect: str) -> Row:
    """One defect's row, run again once when it did not fail (a board overloaded by this
    machine is not judged: SKIP)."""
    first = _run_defect_once(pool, defect)
    if first.wrong is None:
        return first
    again = _run_defect_once(pool, defect)
    again.took_s += first.took_s
    if again.wrong is not None:
        again.wrong = f"{first.wrong}; again: {again.wrong}"
    return again


def _run_defect_once(pool: Workers, defect: str) -> Row:
    only, extra = MATRIX[defect]
    fail = only.split(",")
    passing = list(MUST_PASS.get(defect, ()))
    start = time.monotonic()
    with pool.boards.board("--defect", defect, *extra) as url, \
            pool.checkers.checker() as checker:
        code, report, err = checker.run("--port", url, "--only", ",".join(fail + passing))
    row = Row(defect, time.monotonic() - start, None, report, err)
    if report is None:
        row.wrong = f"no report: {err[-400:]}"
        return row
    got = statuses(report)
    want = {name: "FAIL" for name in fail} | {name: "PASS" for name in passing}
    if code != 1 or got != want:
        row.wrong = f"exit {code}, {got}"
        return row
    for name in fail:
        if not re.search(rf"^FAIL {re.escape(name)}\s", err, re.M):
            row.wrong = f"no FAIL line for {name}"
            return row
    return row


#: the good board's runs that share the matrix's workers: name -> (board arguments, the
#: checker's arguments of each run against that one board)
GOOD_RUNS: dict[str, tuple[tuple[str, ...], tuple[tuple[str, ...], ...]]] = {
    "stuck": (STUCK, (("--only", "stuck-sensor"),)),
    "stalled": (STALLED, (("--only", "lockout"),)),
    "no-fault": ((), (("--only", "stuck-sensor"), ("--only", "stuck-sensor", "--allow-skip"))),
}
Run = tuple[int, dict[str, Any] | None, str]


def _good_runs(pool: Workers, name: str) -> list[Run]:
    board_args, runs = GOOD_RUNS[name]
    with pool.boards.board(*board_args) as url, pool.checkers.checker() as checker:
        return [checker.run("--port", url, *args) for args in runs]


@dataclass
class Matrix:
    rows: dict[str, Row]
    good: dict[str, list[Run]]


@pytest.fixture(scope="module")
def matrix() -> Iterator[Matrix]:
    """Every row of the matrix and the good board's runs, run once (WORKERS boards at a time)
    for the tests of this module."""
    start = time.monotonic()
    pool = Workers(CheckerPool(WORKERS), BoardZygote())
    try:
        with ThreadPoolExecutor(max_workers=WORKERS) as ex:
            good = {name: ex.submit(_good_runs, pool, name) for name in GOOD_RUNS}
            rows = list(ex.map(lambda d: _run_defect(pool, d), MATRIX))
            good_runs = {name: f.result() for name, f in good.items()}
    finally:
        pool.checkers.close()
        pool.boards.close()
    total = time.monotonic() - start
    slowest = sorted(rows, key=lambda r: -r.took_s)[:3]
    print(f"defect matrix: {len(rows)} defects (and {len(GOOD_RUNS)} good boards) in "
          f"{total:.1f} s with {WORKERS} workers "
          f"(slowest: {', '.join(f'{r.defect} {r.took_s:.1f} s' for r in slowest)})")
    yield Matrix({r.defect: r for r in rows}, good_runs)


def test_the_defect_matrix(matrix: Matrix) -> None:
    """Each defect fails every check of its row (in parallel; the time is printed), and the
    rows of MUST_PASS pass the check they do not break."""
    assert set(matrix.rows) == set(MATRIX)
    wrong = {r.defect: r.wrong for r in matrix.rows.values() if r.wrong is not None}
    assert not wrong, wrong


def test_the_defect_failures_say_what_was_wrong(matrix: Matrix) -> None:
    """The FAIL items of no-nack's row name the command, what came back and what was due."""
    report = matrix.rows["no-nack"].report
    assert report is not None
    (check,) = [ch for ch in report["checks"] if ch["name"] == "out-of-range"]
    items = {i["what"]: i for i in check["items"]}
    item = items["SET_PARAMETERS telemetry_rate_hz = 0"]
    assert item["status"] == "FAIL"
    assert item["measured"] == "ACK"
    assert "NACK OUT_OF_RANGE (detail 5" in item["expected"]
    assert items["SET_MODE 9"]["status"] == "FAIL"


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


def test_the_good_board_with_a_stuck_sensor_keeps_the_latch(matrix: Matrix) -> None:
    """R2 on the wire: the hostile host's clears are all refused (needs the firmware's R1/R2)."""
    ((code, report, err),) = matrix.good["stuck"]
    assert report is not None, err
    failed = [i for i in report["checks"][0]["items"] if i["status"] != "PASS"]
    assert code == 0 and not failed, failed


def test_the_good_board_with_a_stalled_motor_locks_out(matrix: Matrix) -> None:
    """R3 on the wire: three provoked stalls, LOCKOUT (needs the firmware's R3)."""
    ((code, report, err),) = matrix.good["stalled"]
    assert report is not None, err
    failed = [i for i in report["checks"][0]["items"] if i["status"] != "PASS"]
    assert code == 0 and not failed, failed


def test_a_check_that_cannot_judge_is_a_skip_and_fails_the_run(matrix: Matrix) -> None:
    """No sensor fault to check against: SKIP (not PASS), counted, exit 3 unless --allow-skip."""
    (code, report, err), (again, report2, _) = matrix.good["no-fault"]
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
