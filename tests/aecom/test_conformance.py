"""`aecom-conformance` against the emulated board (a separate process behind a pty or TCP, in
real time): it passes on the reference board, speaks TCP too, and exits 2 on a port that is
not a board. The defective boards of `sim_board.defects` failing the right check (and only that
one, for four of them) is test_conformance_defects.py's matrix."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import pytest

from aecom import conformance as c
from aecom.boardproc import launch_board
from firmware_py import config as fw_config
from firmware_py.modes import ALLOWED_TRANSITIONS
from protocol import messages as m

ROOT = Path(__file__).resolve().parents[2]


@contextmanager
def board(*args: str) -> Iterator[str]:
    """An emulated board process; yields the URL it prints first."""
    with launch_board(*args, cwd=ROOT) as proc:
        url = proc.url
        assert url.startswith(("/dev/", "socket://")), url
        yield url


def conformance(*args: str, timeout: float = 60) -> tuple[int, dict[str, Any] | None, str]:
    """Runs the checker; returns its exit code, the JSON report (from stdout) and stderr."""
    proc = subprocess.run([sys.executable, "-m", "aecom.conformance", "--json", "-", *args],
                          capture_output=True, text=True, timeout=timeout, cwd=ROOT)
    report = json.loads(proc.stdout) if proc.stdout.strip() else None
    return proc.returncode, report, proc.stderr


def statuses(report: dict[str, Any]) -> dict[str, str]:
    return {check["name"]: check["status"] for check in report["checks"]}


def overloaded(check: dict[str, Any]) -> bool:
    """The emulated board flagged missed ticks: its host (this machine) was too loaded to keep
    real time, so its telemetry timing says little about the checker."""
    return any(v.get("missed_tick_intervals", 0) for v in check["data"].values()
               if isinstance(v, dict))


def test_the_reference_board_passes_every_check() -> None:
    with board() as url:
        code, report, err = conformance("--port", url)
        assert report is not None, err
        checks = {ch["name"]: ch for ch in report["checks"]}
        rate_check = checks["telemetry-rate"]
        for _ in range(2):  # a loaded machine: measure the timing again, on the same board
            if rate_check["status"] == "PASS" or not overloaded(rate_check):
                break
            again, rerun, err2 = conformance("--port", url, "--only", "telemetry-rate")
            assert rerun is not None, err2
            rate_check = rerun["checks"][0]
            if again == 0:
                checks["telemetry-rate"] = rate_check
                code = 0 if all(ch["status"] == "PASS" for ch in checks.values()) else code
    checks["telemetry-rate"] = rate_check
    # a board that still says it is overloaded (this machine's load, 3 tries) is not judged on
    # its timing: the checker's SKIP is its right answer, and nothing else may be off
    excused = rate_check["status"] == "SKIP" and overloaded(rate_check)
    failed = {name: [i for i in ch["items"] if i["status"] != "PASS"]
              for name, ch in checks.items() if ch["status"] != "PASS"
              and not (name == "telemetry-rate" and excused)}
    assert not failed, failed
    if excused:
        print("telemetry-rate: the board reported missed ticks in every try (machine "
              "overloaded): SKIP accepted")
    assert code == (3 if excused and report["summary"]["skip"] == 1 else 0), err
    assert list(checks) == list(c.CHECKS)
    assert report["summary"]["link_error"] is None
    assert report["board_info"]["schema_hash"] == m.SCHEMA_HASH
    print(f"full checker on the reference board: {report['duration_s']:.1f} s")  # reported
    # the text report went to stderr, one line per check
    for name in c.CHECKS:
        assert re.search(rf"^(PASS|FAIL|SKIP) {re.escape(name)}\s", err, re.M), err
    # the measurements are in the report
    rate = checks["telemetry-rate"]["data"]
    assert rate["500_hz"]["board_median_period_us"] == pytest.approx(2000, rel=0.01)
    assert rate["100_hz"]["board_median_period_us"] == pytest.approx(10000, rel=0.01)
    wd = checks["watchdog"]["data"]
    assert 0.100 <= wd["100_ms"]["board_s"] <= 0.110
    assert 0.050 <= wd["50_ms"]["board_s"] <= 0.060
    assert checks["sequence"]["data"]["wraps"] >= 1


def test_it_speaks_to_a_board_on_a_tcp_socket() -> None:
    with board("--tcp", "127.0.0.1:0") as url:
        code, report, err = conformance("--port", url, "--only", "ping,handshake,reset")
    assert code == 0, err
    assert report is not None and set(statuses(report).values()) == {"PASS"}


def test_a_port_that_does_not_open_exits_2() -> None:
    code, report, err = conformance("--port", "/dev/does-not-exist-aecom")
    assert code == 2 and report is None
    assert "cannot open /dev/does-not-exist-aecom" in err
    code, _, err = conformance("--port", "socket://127.0.0.1:1")
    assert code == 2 and "cannot open socket://127.0.0.1:1" in err


def test_a_port_with_no_board_behind_it_exits_2() -> None:
    master, slave = os.openpty()
    try:
        code, report, err = conformance("--port", os.ttyname(slave))
    finally:
        os.close(master)
        os.close(slave)
    assert code == 2 and report is None
    assert "no valid frame" in err


def test_usage_errors_exit_2() -> None:
    code, _, err = conformance("--port", "/dev/null", "--only", "bogus")
    assert code == 2 and "unknown check(s) bogus" in err
    code, _, err = conformance("--only", "ping")
    assert code == 2 and "--port" in err


def test_the_transition_table_is_the_documented_one() -> None:
    """The checker's copy of the mode table equals docs/firmware.md (and the firmware's)."""
    text = (ROOT / "docs" / "firmware.md").read_text()
    header = next(line for line in text.splitlines() if line.startswith("| from \\ to"))
    cols = [cell.strip(" `") for cell in header.strip("|").split("|")[1:]]
    table: dict[int, frozenset[int]] = {}
    for line in text.splitlines():
        cells = [cell.strip(" `") for cell in line.strip().strip("|").split("|")]
        if len(cells) == len(cols) + 1 and cells[0] in m.Mode.__members__:
            table[int(m.Mode[cells[0]])] = frozenset(
                int(m.Mode[col]) for col, yes in zip(cols, cells[1:], strict=True)
                if yes == "yes")
    assert table == c.TRANSITIONS
    assert {k: frozenset(v) for k, v in ALLOWED_TRANSITIONS.items()} == c.TRANSITIONS


def test_the_documented_defaults_are_the_firmware_defaults() -> None:
    assert c.DOCUMENTED_DEFAULTS.to_dict() == fw_config.FirmwareConfig().defaults


def test_the_checker_never_imports_the_board() -> None:
    code = ("import sys, aecom.conformance; "
            "bad = [n for n in sys.modules if n.split('.')[0] in ('firmware_py', 'sim_board')]; "
            "sys.exit(1 if bad else 0)")
    assert subprocess.run([sys.executable, "-c", code], cwd=ROOT).returncode == 0
