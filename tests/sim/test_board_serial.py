"""The emulated board as a separate process, driven by a scripted host over pyserial:
through its pty and through socket://, in real time."""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

import pytest

from aecom.boardproc import launch_board
from protocol import messages as m
from tests.sim.scripted_host import ScriptedHost


@pytest.fixture(params=["pty", "tcp"])
def board(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[tuple[str, Path]]:
    truth = tmp_path / "truth.jsonl"
    args = ["--seed", "2", "--payload-kg", "0.26"]
    if request.param == "tcp":
        args += ["--tcp", "127.0.0.1:0"]
    with launch_board(*args, truth=truth) as proc:
        url = proc.url
        assert url.startswith("/dev/") or url.startswith("socket://"), url
        yield url, truth


def test_scripted_host_bends_the_arm_with_torques(board: tuple[str, Path]) -> None:
    url, truth_path = board
    host = ScriptedHost(url)
    try:
        info = host.handshake()
        assert info.schema_hash == m.SCHEMA_HASH and info.tick_rate_hz == 1000
        host.send(m.SetMode(mode=m.Mode.TORQUE))
        host.wait_for(m.Ack)
        # T1 pulls harder than its antagonist T3: the arm bends toward +x (phi = 0)
        host.hold_torques([1500, 300, 300, 300], 3.0)
        tele = host.last_telemetry
        assert tele is not None and tele.mode == m.Mode.TORQUE
        torque_nm = tele.physical()["tendon_torque"]
        assert torque_nm[0] == pytest.approx(0.15, abs=0.03)
        assert all(t == pytest.approx(0.03, abs=0.02) for t in torque_nm[1:])
        assert not tele.status_flags & 0b1111  # no slack flag
        assert host.dec.stats.rejected == 0
    finally:
        host.close()
    lines = truth_path.read_text().splitlines()
    last = json.loads(lines[-1])
    assert last["theta_rad"] > 0.1
    assert abs(last["phi_rad"]) < 0.35


def test_board_goes_to_hold_when_the_host_goes_quiet(board: tuple[str, Path]) -> None:
    url, _ = board
    host = ScriptedHost(url)
    try:
        host.handshake()
        host.send(m.SetMode(mode=m.Mode.TORQUE))
        host.wait_for(m.Ack)
        host.hold_torques([400, 400, 400, 400], 0.5)
        event = host.wait_for(m.FaultEvent, timeout_s=2.0)
        assert isinstance(event, m.FaultEvent) and event.fault_code == m.FaultCode.WATCHDOG
        host.poll()
        assert host.last_telemetry is not None
        host.wait_for(m.Telemetry)
        assert host.last_telemetry.mode == m.Mode.HOLD
    finally:
        host.close()
