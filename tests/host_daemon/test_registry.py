"""The controller registry: a controller added in one module (tests/fixtures/
sample_controller.py) plus one `register` line is selectable by name through the config, the
CLI, MQTT and the gains command, and drives a fake board; and the daemon's per-frame
`CycleSample`s carry what its controller used."""

from __future__ import annotations

import asyncio
import math
import subprocess
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from host_daemon import cli, controllers, lockstep
from host_daemon.commands import (
    CONTROLLER_SCHEMA,
    ControllerCommand,
    ControllerKind,
    GainsCommand,
    parse_command,
)
from host_daemon.config import CONTROLLERS, RULES, SECTIONS, ConfigError, load_config
from host_daemon.daemon import Daemon
from host_daemon.integration import apply_command
from host_daemon.kinematics import ERROR_FORMS
from host_daemon.sample import CycleSample
from host_daemon.trajectory import Hold
from protocol import messages as m
from tests.fixtures import sample_controller
from tests.host_daemon.fakeboard import FakeBoard, telemetry

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture
def sample() -> Iterator[str]:
    controllers.register(sample_controller.SPEC)  # the one registration line
    yield sample_controller.NAME
    controllers.unregister(sample_controller.NAME)


def test_the_sample_controller_touches_only_its_own_file_and_one_line() -> None:
    """Adding a controller: the fixture module and the line that registers it; no source file
    of the stack names it."""
    out = subprocess.run(["git", "grep", "--untracked", "-l", sample_controller.NAME, "--", "."],
                         cwd=ROOT, capture_output=True, text=True)
    files = set(out.stdout.split())
    assert files == {"tests/fixtures/sample_controller.py", "tests/host_daemon/test_registry.py"}
    lines = [ln for ln in (ROOT / "tests/host_daemon/test_registry.py").read_text().splitlines()
             if ln.lstrip().startswith("controllers.register(")]
    assert len(lines) == 1


def test_registered_controller_is_in_config_cli_and_mqtt(sample: str, tmp_path: Path) -> None:
    assert sample in CONTROLLERS and sample in SECTIONS and set(RULES[sample]) == {
        "k_cp", "bias_torque_nm"}
    assert sample in RULES["loop"]["controller"].choices
    path = tmp_path / "c.toml"
    path.write_text(f'[loop]\ncontroller = "{sample}"\n[{sample}]\nk_cp = 0.8\n')
    cfg = load_config(path)
    assert cfg.loop.controller == sample and cfg.controllers[sample].k_cp == 0.8
    assert getattr(cfg, sample).bias_torque_nm == 0.06  # the spec's default
    path.write_text(f"[{sample}]\nk_cp = -1\n")
    with pytest.raises(ConfigError, match=rf"\[{sample}\] k_cp must be within"):
        load_config(path)
    action = next(a for a in cli.build_parser()._actions if "--controller" in a.option_strings)
    assert action.choices is not None and sample in action.choices
    assert sample in CONTROLLER_SCHEMA["properties"]["controller"]["enum"]
    assert parse_command("controller", f'{{"controller": "{sample}"}}'.encode()) == \
        ControllerCommand(sample)


def test_unregistered_controller_is_refused_everywhere(tmp_path: Path) -> None:
    assert sample_controller.NAME not in CONTROLLERS
    assert sample_controller.NAME not in CONTROLLER_SCHEMA["properties"]["controller"]["enum"]
    with pytest.raises(Exception, match="is not one of"):
        parse_command("controller", b'{"controller": "fixture_pi"}')
    path = tmp_path / "c.toml"
    path.write_text('[loop]\ncontroller = "fixture_pi"\n')
    with pytest.raises(ConfigError, match="must be one of"):
        load_config(path)


def test_vocabularies_come_from_the_registry() -> None:
    assert tuple(c.value for c in ControllerKind) == controllers.names() == tuple(CONTROLLERS)
    assert CONTROLLER_SCHEMA["properties"]["controller"]["enum"] == list(controllers.names())
    for spec in controllers.specs():
        assert set(RULES[spec.name]) == set(spec.config_cls.__dataclass_fields__)


async def test_sample_controller_runs_a_fake_board_and_takes_gains(sample: str, log: Any
                                                                   ) -> None:
    samples: list[CycleSample] = []
    with FakeBoard() as board:
        daemon = Daemon(board.path, load_config(), logger=log, controller=sample)
        daemon.subscribe(samples.append)
        await daemon.start()
        try:
            daemon.set_target(Hold(math.radians(20), 0.0))
            await apply_command(daemon, parse_command("mode", b'{"mode": "run"}'))
            assert board.mode == m.Mode.TORQUE
            assert await daemon.wait_for(
                lambda: sum(isinstance(x, m.TorqueSetpoint) for x in board.received) >= 5, 10)
            await apply_command(daemon, GainsCommand(k_cp=2.0, k_lambda=0.1))
            assert daemon.controller.cfg.k_cp == 2.0 == daemon.cfg.controllers[sample].k_cp
            n = len(samples)
            assert await daemon.wait_for(lambda: len(samples) > n + 5, 10)
        finally:
            await daemon.stop()
    ran = [s for s in samples if isinstance(s.command, m.TorqueSetpoint)]
    assert ran and all(s.controller == sample and s.run_mode == "run" for s in ran)
    last = ran[-1]
    assert last.target == pytest.approx((math.radians(20), 0.0))
    # the error recorded is the one the controller used, in the [loop] error form
    assert last.error == ERROR_FORMS["rotation"](last.state.theta_rad, last.state.phi_rad,
                                                 *last.target)
    assert last.command.telemetry_seq == last.seq


def _fake_link(daemon: Daemon) -> list[bytes]:
    sent: list[bytes] = []

    class Sink:
        tx_dropped_bytes = 0

        def write(self, data: bytes) -> None:
            sent.append(data)

        def close(self) -> None:
            pass

    daemon._telemetry_driven = True
    daemon.session._transport = Sink()  # type: ignore[assignment]
    daemon.session.ready = True
    return sent


async def test_wait_for_waits_in_board_time_when_telemetry_driven(
        log: Any, monkeypatch: pytest.MonkeyPatch) -> None:
    # the feeder below never lets the loop go idle, so every frame waits out OrderedInbox's
    # spin cap: a smaller cap runs the same path (the handler after the cap) 150x faster
    monkeypatch.setattr(lockstep, "MAX_SPINS", 64)
    daemon = Daemon("/dev/null", load_config(), logger=log)
    _fake_link(daemon)
    board_us = 1_000_000
    daemon._on_telemetry(0, telemetry(board_us), 0.0)
    t0 = daemon.state.time_s
    seen: list[int] = []

    def reached() -> bool:
        if daemon.state.time_s - t0 >= 0.1:
            seen.append(daemon.state.samples)
            return True
        return False

    async def feed(until: asyncio.Task[bool]) -> int:
        nonlocal board_us
        k = 0
        while not until.done():
            k += 1
            board_us += 4000
            daemon._on_telemetry(k & 0xFF, telemetry(board_us), 0.0)
            await asyncio.sleep(0)
        return k

    waiting = asyncio.ensure_future(daemon.wait_for(reached, 30))
    await asyncio.sleep(0)
    k = await feed(waiting)
    assert waiting.result() is True
    assert seen == [1 + 25]  # resolved at the very frame that reached 0.1 s of board time
    assert 25 <= k <= 30  # (the waiting task needs a few loop turns to return)
    # the timeout counts board time: 2 s of it pass in far less wall time than 30 s
    t1 = daemon.state.time_s
    waiting = asyncio.ensure_future(daemon.wait_for(lambda: False, 2.0))
    await asyncio.sleep(0)
    await feed(waiting)
    assert waiting.result() is False
    # (the waiting task returns a few frames after the one that passed the deadline)
    assert 2.0 - 1e-9 <= daemon.state.time_s - t1 <= 2.0 + 4 * 0.004
    await daemon.stop()


def test_recording_keeps_the_error_the_controller_used(log: Any, tmp_path: Path) -> None:
    """The recording's /aecom/controller e_x, e_y are the controller's own (rotation form by
    default), not recomputed in the projection form."""
    from aecom.replay import load_recording
    from host_daemon.recording import Recorder

    daemon = Daemon("/dev/null", load_config(), logger=log)
    _fake_link(daemon)
    rec = Recorder(tmp_path / "r.mcap")
    rec.attach(daemon)
    samples: list[CycleSample] = []
    daemon.subscribe(samples.append)
    daemon.run_mode = "run"
    daemon.set_target(Hold(math.radians(60), 0.5))
    for k in range(40):
        daemon._on_telemetry(k, telemetry(4000 * (k + 1), mode=m.Mode.TORQUE,
                                          ee_accel=(4000, 0, -7000)), 0.0)
    rec.close()
    arr = load_recording(tmp_path / "r.mcap")
    used = [s.error for s in samples]
    assert all(e is not None for e in used)
    assert arr["controller.e_x"].tolist() == [e[0] for e in used if e is not None]
    proj = ERROR_FORMS["projection"](samples[-1].state.theta_rad, samples[-1].state.phi_rad,
                                     math.radians(60), 0.5)
    assert abs(arr["controller.e_x"][-1] - proj[0]) > 1e-3  # not the projection form
