"""docs/mqtt.md's quick start is generated from the code and true: every command of it runs
against a real mosquitto, an emulated board and the daemon, and does what the docs say."""

from __future__ import annotations

import json
import re
import shlex
import shutil
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from host_daemon.commands import parse_command
from host_daemon.integration import (
    DOC_BASE_TOPIC,
    DOC_BEGIN,
    DOC_COMMANDS,
    DOC_END,
    doc_examples,
    doc_examples_markdown,
)
from tests.host_daemon.conftest import BoardProcess, start_board
from tests.host_mqtt.conftest import Broker
from tests.liveview.daemonproc import DaemonProcess

DOC = Path(__file__).resolve().parents[2] / "docs" / "mqtt.md"
EXAMPLE = re.compile(r"^# example:(\w+)\n(.+)$", re.M)
CLIENTS = shutil.which("mosquitto_sub") and shutil.which("mosquitto_pub")
requires_clients = pytest.mark.skipif(
    not CLIENTS, reason="mosquitto_sub/mosquitto_pub not installed (apt-get install -y "
    "mosquitto-clients)")


def doc_commands() -> dict[str, list[str]]:
    """name -> argv of each example as docs/mqtt.md prints it."""
    return {name: shlex.split(line) for name, line in EXAMPLE.findall(DOC.read_text())}


def test_the_generated_section_is_current() -> None:
    text = DOC.read_text()
    section = DOC_BEGIN + text.split(DOC_BEGIN, 1)[1].split(DOC_END, 1)[0] + DOC_END
    assert section == doc_examples_markdown(), (
        "docs/mqtt.md's quick start is stale: paste `python -m host_daemon.integration`")
    assert {n: " ".join(a) for n, a in doc_commands().items()} == {
        n: " ".join(shlex.split(c)) for n, c in doc_examples().items()}


def test_the_example_commands_are_valid_commands() -> None:
    for kind, payload in DOC_COMMANDS.items():
        parse_command(kind, json.dumps(payload).encode())  # raises on a schema violation


@pytest.fixture
def board(tmp_path: Path) -> Iterator[BoardProcess]:
    b = start_board(tmp_path, "--clock", "lockstep", "--seed", "2")
    yield b
    b.stop()


def on_broker(argv: list[str], broker: Broker) -> list[str]:
    """A mosquitto client's argv aimed at the test broker (-h localhost -> 127.0.0.1 -p PORT);
    a subscriber gives up after 30 s (-W)."""
    out = list(argv)
    i = out.index("-h")
    out[i + 1:i + 2] = ["127.0.0.1", "-p", str(broker.port)]
    if out[0] == "mosquitto_sub":
        out += ["-W", "30"]
    return out


@requires_clients
def test_the_docs_examples_work(tmp_path: Path, broker: Broker, board: BoardProcess) -> None:
    cmds = doc_commands()
    daemon_argv = cmds["daemon"]
    assert daemon_argv[0] == "aecom-daemon"
    args = daemon_argv[1:]
    args[args.index("--port") + 1] = board.url
    args[args.index("--mqtt") + 1] = broker.url
    daemon = DaemonProcess(*args)
    results: subprocess.Popen[str] | None = None
    try:
        daemon.wait_event("mqtt.connected", 60)
        online = subprocess.run(on_broker(cmds["availability"], broker), capture_output=True,
                                text=True, timeout=60)
        assert online.stdout.strip() == "online", online.stderr
        state = subprocess.run(on_broker(cmds["state"], broker), capture_output=True,
                               text=True, timeout=60)
        assert {"theta_deg", "run_mode", "torque_nm"} <= set(json.loads(state.stdout))
        n_cmds = len(DOC_COMMANDS)
        results = subprocess.Popen([*on_broker(cmds["results"], broker), "-C", str(n_cmds)],
                                   stdout=subprocess.PIPE, text=True)
        # mosquitto_sub has no "subscribed" signal: a first reply proves the subscription
        for kind in DOC_COMMANDS:
            pub = subprocess.run(on_broker(cmds[kind], broker), capture_output=True, text=True,
                                 timeout=30)
            assert pub.returncode == 0, pub.stderr
            if kind == next(iter(DOC_COMMANDS)):
                daemon.wait_event("run_mode", 30)
        out, _ = results.communicate(timeout=60)
        replies = [line.split(" ", 1) for line in out.splitlines()]
        # the first reply may have been sent before mosquitto_sub subscribed: at least the last
        assert replies and all(json.loads(r[1]) == {"ok": True} for r in replies), out
        assert replies[-1][0] == f"{DOC_BASE_TOPIC}/command/{list(DOC_COMMANDS)[-1]}/result"
        assert any(e.get("event") == "run_mode" and e.get("to") == "init"
                   for e in daemon.events)
        found = subprocess.run(on_broker(cmds["discover"], broker), capture_output=True,
                               text=True, timeout=60)
        assert found.stdout.strip() == f"{DOC_BASE_TOPIC}/availability online"
    finally:
        if results is not None and results.poll() is None:
            results.kill()
            results.wait(5)
        daemon.stop()


def test_print_config_dumps_the_effective_configuration(tmp_path: Path) -> None:
    user = tmp_path / "lab.toml"
    user.write_text("[mqtt]\nstate_rate_hz = 5.0\n[frames]\nworld = \"map\"\n")
    out = subprocess.run([sys.executable, "-m", "host_daemon.cli", "--config", str(user),
                          "--mqtt-base-topic", "aecom/arm1", "--rate", "100", "--print-config"],
                         capture_output=True, text=True, cwd=Path(__file__).resolve().parents[2])
    assert out.returncode == 0 and out.stderr == ""
    dumped = tmp_path / "effective.toml"
    dumped.write_text(out.stdout)
    from host_daemon.config import load_config

    cfg = load_config(dumped)  # what it prints loads back
    assert (cfg.mqtt.base_topic, cfg.mqtt.state_rate_hz) == ("aecom/arm1", 5.0)
    assert (cfg.loop.rate_hz, cfg.frames.world, cfg.frames.base) == (100.0, "map", "B")
    assert cfg.board == load_config().board and "[cascaded]" in out.stdout
    # the default: the board's id fills the base topic (docs' last example)
    assert "aecom/{board_id}" in subprocess.run(
        [sys.executable, "-m", "host_daemon.cli", "--print-config"], capture_output=True,
        text=True, cwd=Path(__file__).resolve().parents[2]).stdout
    assert load_config().mqtt.resolved_base_topic(0xEC78AA56) == "aecom/ec78aa56"


async def test_the_bridge_takes_its_topics_and_rate_from_the_config() -> None:
    import asyncio
    import contextlib
    import dataclasses

    import structlog

    from host_daemon.config import MqttConfig, load_config
    from host_daemon.daemon import Daemon
    from host_daemon.integration import attach_mqtt

    cfg = dataclasses.replace(load_config(), mqtt=MqttConfig("lab/{board_id}/arm", 7.5))
    daemon = Daemon("/dev/aecom-no-such-port", cfg, logger=structlog.get_logger("t"))
    task = attach_mqtt(daemon, "mqtt://127.0.0.1:1", commands=False,
                       log=structlog.get_logger("t"))
    try:
        s = daemon.mqtt_bridge.settings
        assert (s.base, s.state_rate_hz) == ("lab/board0/arm", 7.5)  # no board known yet
        assert s.state_topic == "lab/board0/arm/state"
    finally:
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task
