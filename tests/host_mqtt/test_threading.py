"""The bridge off the control loop: its own thread and event loop (`BridgeThread`, as
`attach_mqtt` runs it), TCP_NODELAY on its sockets, estops on a connection of their own."""

from __future__ import annotations

import asyncio
import contextlib
import json
import os
import socket
import threading
from pathlib import Path
from typing import Any

import pytest
import structlog

from host_daemon import integration
from host_daemon.commands import Command, ConfigTarget, Mode, ModeCommand
from host_daemon.config import load_config
from host_daemon.daemon import Daemon
from host_daemon.mqtt import BridgeThread, MqttBridge, MqttSettings
from tests.host_daemon.conftest import start_board

from .conftest import Broker
from .helpers import Observer, RecordingLogger, running, wait_until

BOARD = "t1"
BASE = f"aecom/{BOARD}"
FLOOD = 400


def settings(broker: Broker, **kw: object) -> MqttSettings:
    return MqttSettings.from_url(broker.url, board_id=BOARD, **kw)


@pytest.mark.parametrize("isolation", ["process", "thread"])
async def test_the_control_loop_never_runs_the_bridges_message_handling(
        tmp_path: Path, broker: Broker, monkeypatch: pytest.MonkeyPatch, isolation: str) -> None:
    """The whole daemon with attach_mqtt under a flood of valid and invalid commands, then an
    estop: every message is handled on the bridge's thread (with "thread") or in the bridge's
    process (with "process": none in this one), never on the control loop's; the accepted
    commands and the estop run on the control loop's."""
    handled: list[int] = []
    applied: list[int] = []
    estopped: list[int] = []
    on_message = MqttBridge._on_command_message

    def recording(self: MqttBridge, *args: Any) -> None:
        handled.append(threading.get_ident())
        on_message(self, *args)

    async def apply(daemon: Daemon, cmd: Command) -> None:
        applied.append(threading.get_ident())
        await apply_command(daemon, cmd)

    apply_command = integration.apply_command
    monkeypatch.setattr(MqttBridge, "_on_command_message", recording)
    monkeypatch.setattr(integration, "apply_command", apply)
    board = start_board(tmp_path)
    daemon = Daemon(board.url, load_config(), logger=structlog.get_logger("t"))
    estop_now = daemon.estop_now

    def recording_estop(source: str = "api") -> Any:
        estopped.append(threading.get_ident())
        return estop_now(source)

    daemon.estop_now = recording_estop  # type: ignore[method-assign]
    control = threading.get_ident()
    task: asyncio.Task[None] | None = None
    try:
        info = await daemon.start()
        base = f"aecom/{info.board_id:08x}"
        task = integration.attach_mqtt(daemon, broker.url, commands=True,
                                       log=structlog.get_logger("mqtt"), isolation=isolation)
        bridge = daemon.mqtt_bridge
        await wait_until(lambda: bridge.connected, 10, "bridge connected")
        if isolation == "thread":
            assert bridge.thread is not None and bridge.thread.ident not in (None, control)
        else:
            assert bridge.thread is None and bridge.pid not in (None, os.getpid())
        async with Observer(broker.port, [f"{base}/command/mode/result"]) as obs:
            valid = json.dumps({"config": {"theta_deg": 10, "phi_deg": 0}}).encode()
            for i in range(FLOOD):
                await obs.publish(f"{base}/command/target", valid if i % 2 else b"{no json")
            await obs.publish(f"{base}/command/mode", b'{"mode": "estop"}')
            await obs.wait_for(lambda ms: len(ms) >= 1, 20)

            def every_message_handled() -> bool:
                s = bridge.stats
                return (s.commands_accepted + s.commands_rejected + s.commands_rate_limited
                        + s.commands_dropped >= FLOOD + 1)

            await wait_until(every_message_handled, 20, "every message handled")
        assert obs.messages[0].json() == {"ok": True}
        s = bridge.stats
        assert s.estops == 1 and s.commands_rate_limited > 0
        if isolation == "thread":
            assert len(handled) >= FLOOD + 1
            assert set(handled) == {bridge.thread.ident}  # none of them on the control loop
        else:
            assert handled == []  # not one MQTT message handled in the daemon's process
        assert applied and set(applied) == {control}  # accepted commands: on the loop
        assert estopped == [control]
        assert daemon.run_mode == "estop"
    finally:
        if task is not None:
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await task
        await daemon.stop()
        board.stop()
    if isolation == "thread":
        assert bridge.thread is not None and bridge.thread.join(5.0)  # the thread has ended
    else:
        with pytest.raises(ProcessLookupError):  # the bridge's process has ended (and was reaped)
            os.kill(bridge.pid, 0)


async def test_a_bridge_thread_publishes_offers_from_the_control_loop(broker: Broker) -> None:
    """offer_state / offer_event from the control loop's thread reach the broker through the
    bridge thread; cancelling serve() publishes offline and ends the thread."""
    bridge = MqttBridge(settings(broker, state_rate_hz=50), RecordingLogger(),
                        control_loop=asyncio.get_running_loop())
    thread = BridgeThread(bridge)
    async with Observer(broker.port, [f"{BASE}/#"]) as obs:
        task = asyncio.create_task(thread.serve())
        await wait_until(lambda: bridge.connected, 10, "bridge connected")
        for n in range(20):
            bridge.offer_state({"n": n})
            await asyncio.sleep(0.01)
        bridge.offer_event("mode", {"to": "run"})
        await obs.wait_for(lambda ms: any(m.topic == f"{BASE}/event/mode" for m in ms)
                           and any(m.topic == f"{BASE}/state" for m in ms), 10)
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task
        await obs.wait_for(lambda ms: ms[-1].topic == f"{BASE}/availability"
                           and ms[-1].payload == b"offline", 10)
    assert obs.on(f"{BASE}/event/mode")[0].json() == {"to": "run"}
    assert thread.join(5.0)


async def test_a_bridge_thread_reraises_what_ended_it(broker: Broker) -> None:
    bridge = MqttBridge(settings(broker, commands_enabled=True), RecordingLogger())
    with pytest.raises(ValueError, match="on_command"):
        await BridgeThread(bridge).serve()


async def test_the_broker_sockets_have_nodelay_and_estops_their_own_connection(
        broker: Broker) -> None:
    """Both connections (commands, and the estop connection subscribed to command/mode only)
    set TCP_NODELAY; an estop is acted on once, its one reply; other mode commands keep
    their order with the other kinds (the main connection reads them)."""
    got: list[object] = []
    estops: list[int] = []
    bridge = MqttBridge(settings(broker, commands_enabled=True), RecordingLogger(),
                        on_command=got.append, on_estop=lambda: estops.append(1))
    async with running(bridge), Observer(broker.port, [f"{BASE}/command/+/result"]) as obs:
        assert len(bridge.clients) == 2
        for client in bridge.clients:
            sock = client._client.socket()
            assert isinstance(sock, socket.socket)
            assert sock.getsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY) == 1
        await obs.publish(f"{BASE}/command/mode", json.dumps({"mode": "run"}))
        await obs.publish(f"{BASE}/command/target",
                          json.dumps({"config": {"theta_deg": 5, "phi_deg": 0}}))
        await obs.publish(f"{BASE}/command/mode", json.dumps({"mode": "hold"}))
        await obs.wait_for(lambda ms: len(ms) >= 3)
        await obs.publish(f"{BASE}/command/mode", json.dumps({"mode": "estop"}))
        await obs.wait_for(lambda ms: len(ms) >= 4)
        await asyncio.sleep(0.3)  # a second (duplicate) reply would arrive by now
    assert got == [ModeCommand(Mode.RUN), ConfigTarget(5.0, 0.0), ModeCommand(Mode.HOLD)]
    assert estops == [1] and bridge.stats.estops == 1
    assert [m.json() for m in obs.on(f"{BASE}/command/mode/result")] == [{"ok": True}] * 3
    log = broker.log()
    estop_id = f"{bridge.settings.identifier}-estop"
    assert f"Received SUBSCRIBE from {estop_id}" in log
    assert f"{BASE}/command/mode" in log.split(f"Received SUBSCRIBE from {estop_id}")[1][:200]


async def test_without_the_estop_connection_one_connection_reads_everything(
        broker: Broker) -> None:
    estops: list[int] = []
    got: list[object] = []
    bridge = MqttBridge(settings(broker, commands_enabled=True, estop_connection=False),
                        RecordingLogger(), on_command=got.append,
                        on_estop=lambda: estops.append(1))
    async with running(bridge), Observer(broker.port, [f"{BASE}/command/+/result"]) as obs:
        assert len(bridge.clients) == 1
        await obs.publish(f"{BASE}/command/mode", json.dumps({"mode": "run"}))
        await obs.publish(f"{BASE}/command/mode", json.dumps({"mode": "estop"}))
        await obs.wait_for(lambda ms: len(ms) >= 2)
    assert got == [ModeCommand(Mode.RUN)] and estops == [1]
    assert "-estop" not in broker.log()


@pytest.mark.parametrize("estop_connection", [True, False], ids=["two", "one"])
async def test_a_stop_is_a_stop_even_when_the_disconnect_fails(
        broker: Broker, monkeypatch: pytest.MonkeyPatch, estop_connection: bool) -> None:
    """A client whose graceful disconnect raises MqttError during the stop (so the stop's
    CancelledError is replaced) used to make the bridge reconnect and never end: the bridge
    ends, and the broker sees no reconnect."""
    import aiomqtt

    async def failing_exit(self: aiomqtt.Client, *exc: object) -> None:
        if self._lock.locked():
            self._lock.release()
        raise aiomqtt.MqttError("disconnect failed")

    bridge = MqttBridge(settings(broker, commands_enabled=True, estop_connection=estop_connection),
                        RecordingLogger(), on_command=lambda c: None,
                        control_loop=asyncio.get_running_loop())
    thread = BridgeThread(bridge)
    monkeypatch.setattr(aiomqtt.Client, "__aexit__", failing_exit)  # looked up at entry
    task = asyncio.create_task(thread.serve())
    await wait_until(lambda: bridge.connected, 10, "bridge connected")
    task.cancel()
    with contextlib.suppress(asyncio.CancelledError):
        await asyncio.wait_for(task, 10)
    assert thread.join(5.0)
    assert bridge.stats.reconnects == 0
