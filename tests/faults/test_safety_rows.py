"""The campaign's safety rows (aecom/campaign_safety.py, docs/safety.md), each end to end: the
emulated board as a real-time process, the real daemon (in this process, or `aecom-daemon` /
`aecom run` as a process), a real mosquitto for the MQTT rows. Each test asserts the row's
safety outcome (its counts and states); the estop's latency is a figure, reported in the row,
so that row may be `degraded` but never `fail`."""

from __future__ import annotations

import asyncio
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from aecom import campaign
from aecom import campaign_safety as cs
from aecom.campaign_model import DEGRADED, FAIL, OUTCOMES, PASS, outcome_of
from aecom.campaign_mqtt import Mosquitto, find_mosquitto
from aecom.campaign_safety_mqtt import estop_flood_row, latch_row, retained_row

pytestmark = pytest.mark.timeout(180)


@pytest.fixture
def broker(tmp_path: Path) -> Iterator[Mosquitto]:
    if find_mosquitto() is None:
        pytest.skip("mosquitto not installed")
    (tmp_path / "mqtt").mkdir()
    b = Mosquitto(tmp_path / "mqtt")
    b.start()
    try:
        yield b
    finally:
        b.stop()


def passed(row: dict[str, Any]) -> None:
    assert str(row["outcome"]) == PASS, row


def test_latch_holds_against_a_run_flood(tmp_path: Path, broker: Mosquitto) -> None:
    row = asyncio.run(latch_row(tmp_path / "r", broker, True))
    passed(row)
    assert row["lost"] == "10/10 runs refused" and "board ESTOP" in row["notes"]


def test_an_estop_lands_under_a_flood(tmp_path: Path, broker: Mosquitto) -> None:
    row = asyncio.run(estop_flood_row(tmp_path / "r", broker, True))
    outcome = str(row["outcome"]).split(":")[0]
    assert outcome in (PASS, DEGRADED), row  # degraded: later than the latency target only
    assert "rate-limited" in row["notes"]


def test_retained_commands_are_not_executed(tmp_path: Path, broker: Mosquitto) -> None:
    passed(asyncio.run(retained_row(tmp_path / "r", broker, True)))


@pytest.mark.parametrize("level", ["schema 0xDEADBEEF", "major 7", "mid-session BOARD_INFO"])
def test_a_foreign_board_is_refused(tmp_path: Path, level: str) -> None:
    row = cs.foreign_row(tmp_path / "r", level)
    passed(row)
    assert row["notes"].startswith("exit 2: aecom-daemon:")


def test_a_killed_board_fails_the_run(tmp_path: Path) -> None:
    passed(cs.killed_in_run_row(tmp_path / "r"))
    row = cs.killed_under_daemon_row(tmp_path / "d")
    passed(row)
    assert row["notes"].startswith("exit 3")


def test_a_ping_flood_leaves_the_telemetry(tmp_path: Path) -> None:
    r = asyncio.run(cs.ping_flood_run(tmp_path / "r", 2.0))
    assert r["injected"] >= 0.9 * 2.0 * r["per_s"], r  # it was a flood at line rate
    assert r["delivered"] >= cs.TELEMETRY_DELIVERED_MIN, r
    assert r["holds"] == 0 and r["ready"] and r["pongs_dropped"] > 0, r


def test_absurd_parameters_are_refused(tmp_path: Path) -> None:
    passed(cs.config_slip_row(tmp_path / "c"))
    passed(asyncio.run(cs.absurd_on_the_line_row(tmp_path / "l")))


def test_one_outcome_vocabulary() -> None:
    assert OUTCOMES == ("pass", "degraded", "fail", "skipped")
    assert outcome_of([], []) == PASS and outcome_of([], ["slow"]) == DEGRADED
    assert outcome_of(["broke"], ["slow"]) == FAIL
    rows = cs.safety_rows(True, only=["latch"], progress=lambda s: None) \
        if find_mosquitto() is None else []
    assert all(str(r["outcome"]).split(":")[0] in OUTCOMES for r in rows)


def test_only_takes_the_safety_rows_names() -> None:
    args = campaign.build_parser().parse_args(["--only", "latch", "--only", "ping-flood"])
    assert args.only == ["latch", "ping-flood"]
    with pytest.raises(SystemExit) as e:
        campaign.build_parser().parse_args(["--only", "bogus"])
    assert e.value.code == 2
