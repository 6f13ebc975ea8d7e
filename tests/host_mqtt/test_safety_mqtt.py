"""Issue 10 against a real mosquitto: retained commands refused on live delivery too (MQTT v5
retain-as-published), estops ahead of a flood, TLS/plain mismatches named in the log."""

from __future__ import annotations

import asyncio
import json

from host_daemon.commands import Mode, ModeCommand
from host_daemon.mqtt import MqttBridge, MqttSettings

from .conftest import Broker
from .helpers import Observer, RecordingLogger, running, wait_until

BOARD = "t1"
BASE = f"aecom/{BOARD}"


def settings(broker: Broker, **kw: object) -> MqttSettings:
    return MqttSettings.from_url(broker.url, board_id=BOARD, **kw)


async def test_a_retained_command_published_while_connected_is_not_executed(
        broker: Broker) -> None:
    got: list[object] = []
    bridge = MqttBridge(settings(broker, commands_enabled=True), RecordingLogger(),
                        on_command=got.append)
    async with running(bridge), Observer(broker.port, [f"{BASE}/command/+/result"]) as obs:
        await obs.publish(f"{BASE}/command/mode", b'{"mode": "run"}', retain=True)
        await obs.wait_for(lambda ms: len(ms) >= 1)
        await obs.publish(f"{BASE}/command/mode", b'{"mode": "hold"}')  # live, not retained
        await obs.wait_for(lambda ms: len(ms) >= 2)
        await obs.publish(f"{BASE}/command/mode", b"", retain=True)  # clear it
    assert got == [ModeCommand(Mode.HOLD)]
    first, second = (x.json() for x in obs.on(f"{BASE}/command/mode/result"))
    assert first["ok"] is False and "retained" in first["error"]
    assert second == {"ok": True}


async def test_an_estop_overtakes_a_flood_of_commands(broker: Broker) -> None:
    """Slow commands (each takes 50 ms) flood the queue; an estop published behind them is
    handled as it is read: on_estop runs before the second queued command has finished."""
    order: list[str] = []

    async def slow(cmd: object) -> None:
        order.append("command")
        await asyncio.sleep(0.05)

    bridge = MqttBridge(settings(broker, commands_enabled=True), RecordingLogger(),
                        on_command=slow, on_estop=lambda: order.append("estop"))
    async with running(bridge), Observer(broker.port, [f"{BASE}/command/+/result"]) as obs:
        for _ in range(200):
            await obs.publish(f"{BASE}/command/target",
                              json.dumps({"config": {"theta_deg": 10, "phi_deg": 0}}))
        await obs.publish(f"{BASE}/command/mode", b'{"mode": "estop"}')
        await wait_until(lambda: "estop" in order, 10, "the estop")
        await obs.wait_for(lambda ms: any(x.topic.endswith("mode/result") for x in ms), 10)
    s = bridge.stats
    # the estop did not wait behind the queued commands: those still queued were dropped
    assert s.estops == 1 and order.count("command") < 40, order
    assert s.commands_dropped >= 1
    assert s.commands_rate_limited + s.commands_dropped >= 150  # bounded, counted
    assert [x.json() for x in obs.on(f"{BASE}/command/mode/result")] == [{"ok": True}]


async def test_plain_client_on_a_tls_port_logs_a_mismatch(tls_broker: Broker) -> None:
    log = RecordingLogger()
    bridge = MqttBridge(MqttSettings.from_url(f"mqtt://127.0.0.1:{tls_broker.port}",
                                              board_id=BOARD, keepalive=2), log)
    async with running(bridge, connect=False):
        await wait_until(lambda: bridge.stats.tls_mismatches >= 1, 20, "mismatch")
    hits = [kw for lv, e, kw in log.records if e == "mqtt_tls_mismatch"]
    assert hits and "mqtts://" in hits[0]["hint"]


async def test_tls_client_on_a_plain_port_logs_a_mismatch(broker: Broker) -> None:
    log = RecordingLogger()
    bridge = MqttBridge(MqttSettings.from_url(f"mqtts://127.0.0.1:{broker.port}",
                                              board_id=BOARD), log)
    async with running(bridge, connect=False):
        await wait_until(lambda: bridge.stats.tls_mismatches >= 1, 20, "mismatch")
    hits = [kw for lv, e, kw in log.records if e == "mqtt_tls_mismatch"]
    assert hits and "does not speak TLS" in hits[0]["hint"]
