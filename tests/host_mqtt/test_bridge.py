"""MqttBridge against a real broker: rate, availability, commands, auth, broker loss."""

from __future__ import annotations

import asyncio
import inspect
import json
from collections.abc import Callable
from typing import Any

import pytest

from host_daemon.commands import CommandError, ConfigTarget, Mode, ModeCommand
from host_daemon.mqtt import MqttBridge, MqttSettings

from .conftest import USERS, Broker
from .helpers import Observer, RecordingLogger, running, wait_until

BOARD = "t1"
BASE = f"aecom/{BOARD}"


def settings(broker: Broker, **kw: object) -> MqttSettings:
    return MqttSettings.from_url(broker.url, board_id=BOARD, **kw)


async def offer_loop(bridge: MqttBridge, hz: float, stop: asyncio.Event) -> int:
    """A stand-in control loop: offers a fresh state at ``hz``; returns how many."""
    n = 0
    while not stop.is_set():
        n += 1
        bridge.offer_state({"seq": n, "theta_rad": 0.1 * n, "torques_mNm": [1.0, 2.0, 3.0, 4.0]})
        await asyncio.sleep(1.0 / hz)
    return n


async def test_state_published_at_configured_rate_and_availability_retained(
    broker: Broker,
) -> None:
    log = RecordingLogger()
    bridge = MqttBridge(settings(broker, state_rate_hz=20), log)
    stop = asyncio.Event()
    async with running(bridge):
        loop_task = asyncio.create_task(offer_loop(bridge, 200, stop))
        async with Observer(broker.port, [f"{BASE}/state"]) as obs:
            await asyncio.sleep(0.2)  # let the subscription settle
            obs.messages.clear()
            await asyncio.sleep(1.5)
            states = obs.on(f"{BASE}/state")
        # a late subscriber still learns the daemon is up: availability is retained
        async with Observer(broker.port, [f"{BASE}/availability"]) as late:
            avail = await late.wait_for(lambda m: len(m) >= 1)
        stop.set()
        offered = await loop_task
    # 20 Hz over 1.5 s = 30 samples; the 200 Hz loop must not get through (~300)
    assert 15 <= len(states) <= 45, len(states)
    assert offered > 3 * len(states)
    seqs = [m.json()["seq"] for m in states]
    assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)  # newest state, no repeats
    assert states[-1].json()["torques_mNm"] == [1.0, 2.0, 3.0, 4.0]
    assert avail[0].payload == b"online" and avail[0].retain
    assert bridge.stats.published >= len(states)
    # logging: one event per state change, nothing per message above debug
    assert log.events("info").count("mqtt.connected") == 1
    assert all(
        lv == "debug" for lv, e, _ in log.records if e not in ("mqtt.connected", "mqtt.stopped")
    )


async def test_no_new_state_means_no_republish(broker: Broker) -> None:
    bridge = MqttBridge(settings(broker, state_rate_hz=50), RecordingLogger())
    async with running(bridge), Observer(broker.port, [f"{BASE}/state"]) as obs:
        await asyncio.sleep(0.2)
        bridge.offer_state({"seq": 1})
        await asyncio.sleep(0.5)
    assert [m.json() for m in obs.on(f"{BASE}/state")] == [{"seq": 1}]


async def test_events_and_clean_shutdown_offline(broker: Broker) -> None:
    bridge = MqttBridge(settings(broker), RecordingLogger())
    async with Observer(broker.port, [f"{BASE}/event/#", f"{BASE}/availability"]) as obs:
        async with running(bridge):
            await obs.wait_for(lambda m: any(x.payload == b"online" for x in m))
            bridge.offer_event("mode", {"from": "idle", "to": "run"})
            bridge.offer_event("fault", {"code": "tendon_slack", "nan": float("nan")})
            await obs.wait_for(lambda m: len([x for x in m if "/event/" in x.topic]) >= 2)
        await obs.wait_for(lambda m: m[-1].payload == b"offline")
    assert obs.on(f"{BASE}/event/mode")[0].json() == {"from": "idle", "to": "run"}
    assert obs.on(f"{BASE}/event/fault")[0].json() == {"code": "tendon_slack", "nan": None}
    with pytest.raises(ValueError, match="one topic level"):
        bridge.offer_event("a/b", {})
    # offline on clean shutdown is retained too
    async with Observer(broker.port, [f"{BASE}/availability"]) as late:
        msgs = await late.wait_for(lambda m: len(m) >= 1)
    assert msgs[0].payload == b"offline" and msgs[0].retain


@pytest.mark.parametrize("asynchronous", [False, True], ids=["sync_cb", "async_cb"])
async def test_valid_command_reaches_callback(broker: Broker, asynchronous: bool) -> None:
    got: list[object] = []

    def sync_cb(cmd: object) -> None:
        got.append(cmd)

    async def async_cb(cmd: object) -> None:
        await asyncio.sleep(0)
        got.append(cmd)

    bridge = MqttBridge(settings(broker, commands_enabled=True), RecordingLogger())
    async with (
        running(bridge, on_command=async_cb if asynchronous else sync_cb),
        Observer(broker.port, [f"{BASE}/command/+/result"]) as obs,
    ):
        await obs.publish(f"{BASE}/command/mode", json.dumps({"mode": "run"}))
        await obs.publish(
            f"{BASE}/command/target", json.dumps({"config": {"theta_deg": 45, "phi_deg": -90}})
        )
        await obs.wait_for(lambda m: len(m) >= 2)
    assert got == [ModeCommand(Mode.RUN), ConfigTarget(45.0, -90.0)]
    assert obs.on(f"{BASE}/command/mode/result")[0].json() == {"ok": True}
    assert obs.on(f"{BASE}/command/target/result")[0].json() == {"ok": True}
    assert bridge.stats.commands_accepted == 2 and bridge.stats.commands_rejected == 0
    assert f"Received SUBSCRIBE from {bridge.settings.identifier}" in broker.log()


INVALID = [
    ("mode", b"{mode: run", "not JSON"),
    ("target", b'{"config": {"theta_deg": 95, "phi_deg": 0}}', "$.config.theta_deg"),
    ("mode", b'{"mode": "run", "extra": 1}', "'extra' was unexpected"),
    ("gains", b'{"k_cp": 1.0, "pad": "' + b"x" * 5000 + b'"}', "too large"),
    ("launch", b'{"mode": "run"}', "unknown command topic 'launch'"),
]


async def test_invalid_commands_refused_and_never_reach_callback(broker: Broker) -> None:
    got: list[object] = []
    bridge = MqttBridge(
        settings(broker, commands_enabled=True), RecordingLogger(), on_command=got.append
    )
    async with running(bridge), Observer(broker.port, [f"{BASE}/command/+/result"]) as obs:
        for kind, payload, _ in INVALID:
            await obs.publish(f"{BASE}/command/{kind}", payload)
        await obs.wait_for(lambda m: len(m) >= len(INVALID))
    assert got == []
    assert [m.topic for m in obs.messages] == [f"{BASE}/command/{k}/result" for k, _, _ in INVALID]
    for (kind, _, expected), reply in zip(INVALID, obs.messages, strict=True):
        body = reply.json()
        assert body["ok"] is False
        assert expected in body["error"], body
        assert body["error"].startswith(f"{kind}: ")
    assert bridge.stats.commands_rejected == len(INVALID)
    assert bridge.stats.commands_accepted == 0


async def test_retained_command_and_refusing_handler(broker: Broker) -> None:
    got: list[object] = []

    def handler(cmd: object) -> None:
        if isinstance(cmd, ModeCommand) and cmd.mode is Mode.INIT:
            raise CommandError("mode", "cannot init while running")
        got.append(cmd)

    async with Observer(broker.port, [f"{BASE}/command/+/result"]) as obs:
        # a retained "run" left on the broker must not start the arm on (re)connect
        await obs.publish(f"{BASE}/command/mode", b'{"mode": "run"}', retain=True)
        bridge = MqttBridge(settings(broker, commands_enabled=True), RecordingLogger())
        async with running(bridge, on_command=handler):
            await obs.wait_for(lambda m: len(m) >= 1)
            await obs.publish(f"{BASE}/command/mode", b'{"mode": "init"}')
            await obs.wait_for(lambda m: len(m) >= 2)
        await obs.publish(f"{BASE}/command/mode", b"", retain=True)  # clear it
    assert got == []
    first, second = (m.json() for m in obs.on(f"{BASE}/command/mode/result"))
    assert first["ok"] is False and "retained" in first["error"]
    assert second == {"ok": False, "error": "mode: cannot init while running"}


async def test_commands_disabled_is_read_only(broker: Broker) -> None:
    got: list[object] = []
    bridge = MqttBridge(settings(broker), RecordingLogger(), on_command=got.append)
    assert bridge.settings.commands_enabled is False  # the default
    async with running(bridge), Observer(broker.port, [f"{BASE}/command/#"]) as obs:
        await obs.publish(f"{BASE}/command/mode", b'{"mode": "run"}')
        await asyncio.sleep(1.0)
    assert got == []
    assert [m.topic for m in obs.messages] == [f"{BASE}/command/mode"]  # no result reply
    assert bridge.stats.commands_accepted == bridge.stats.commands_rejected == 0
    log = broker.log()
    assert f"as {bridge.settings.identifier} " in log  # the log shows the bridge ...
    assert f"Received SUBSCRIBE from {bridge.settings.identifier}" not in log  # ... no sub


async def test_commands_enabled_needs_a_handler(broker: Broker) -> None:
    bridge = MqttBridge(settings(broker, commands_enabled=True), RecordingLogger())
    with pytest.raises(ValueError, match="on_command"):
        await bridge.run()


async def test_auth_wrong_password_refused_and_reported(auth_broker: Broker) -> None:
    log = RecordingLogger()
    bad = MqttSettings.from_url(f"mqtt://daemon:wrong@127.0.0.1:{auth_broker.port}", board_id=BOARD)
    bridge = MqttBridge(bad, log)
    async with running(bridge, connect=False) as task:
        await wait_until(lambda: bridge.stats.connect_failures >= 3, 5.0, "3 refused attempts")
        assert not task.done()  # keeps retrying, never raises
        assert not bridge.connected
    assert bridge.stats.last_error is not None and "refused" in bridge.stats.last_error
    refused = [(lv, kw) for lv, e, kw in log.records if e == "mqtt.refused"]
    assert len(refused) == 1, log.records  # one event for the state change, not per retry
    level, kw = refused[0]
    assert level == "error"
    assert "password" in kw["reason"].lower() or "authori" in kw["reason"].lower(), kw
    assert "wrong" not in json.dumps(log.records, default=str)  # password never logged
    assert "mqtt.connected" not in log.events()


async def test_auth_right_password_works_and_anonymous_is_refused(auth_broker: Broker) -> None:
    url = f"mqtt://daemon@127.0.0.1:{auth_broker.port}"
    bridge = MqttBridge(
        MqttSettings.from_url(url, password=USERS["daemon"], board_id=BOARD), RecordingLogger()
    )
    async with running(bridge):
        bridge.offer_state({"ok": 1})
        async with Observer(
            auth_broker.port,
            [f"{BASE}/availability", f"{BASE}/state"],
            username="observer",
            password=USERS["observer"],
        ) as obs:
            await obs.wait_for(lambda m: len(m) >= 1)
            bridge.offer_state({"ok": 2})
            await obs.wait_for(lambda m: any(x.topic.endswith("/state") for x in m))
    assert obs.on(f"{BASE}/availability")[0].payload == b"online"
    anon = MqttBridge(settings(auth_broker), RecordingLogger())
    async with running(anon, connect=False):
        await wait_until(lambda: anon.stats.connect_failures >= 1, 3.0, "anonymous refused")
        assert not anon.connected


async def test_broker_loss_never_blocks_counts_drops_and_resumes(broker: Broker) -> None:
    assert not inspect.iscoroutinefunction(MqttBridge.offer_state)
    assert not inspect.iscoroutinefunction(MqttBridge.offer_event)
    log = RecordingLogger()
    bridge = MqttBridge(settings(broker, state_rate_hz=20, keepalive=2), log)
    stop = asyncio.Event()
    async with running(bridge) as task:
        loop_task = asyncio.create_task(offer_loop(bridge, 100, stop))
        await wait_until(lambda: bridge.stats.published >= 5, 3.0, "first states")
        offer: Callable[[dict[str, Any]], object] = bridge.offer_state
        assert offer({"probe": 1}) is None  # a plain call: nothing to await

        broker.kill()
        await wait_until(lambda: not bridge.connected, 3.0, "disconnect noticed")
        dropped_before = bridge.stats.dropped
        offered_before = bridge.stats.states_offered
        await asyncio.sleep(1.0)
        bridge.offer_event("fault", {"code": "x"})  # dropped: broker gone
        # the control loop kept its pace while the broker was gone ...
        assert bridge.stats.states_offered - offered_before >= 50
        # ... and the samples it could not send were counted as drops
        assert bridge.stats.dropped - dropped_before >= 10

        broker.start()
        async with Observer(broker.port, [f"{BASE}/state", f"{BASE}/availability"]) as obs:
            await obs.wait_for(
                lambda m: len([x for x in m if x.topic.endswith("/state")]) >= 3, 15.0
            )
            assert any(m.payload == b"online" for m in obs.on(f"{BASE}/availability"))
        assert not task.done()
        stop.set()
        await loop_task
    assert bridge.stats.reconnects == 1
    events = log.events()
    assert events.count("mqtt.connected") == 2
    assert events.count("mqtt.disconnected") == 1
    assert events.count("mqtt.unreachable") <= 1  # one per outage, not per retry


async def test_tls_verified_connection_and_unverifiable_broker(tls_broker: Broker) -> None:
    assert tls_broker.tls is not None
    url = f"mqtts://127.0.0.1:{tls_broker.port}"
    good = MqttBridge(
        MqttSettings.from_url(url, board_id=BOARD, ca_file=str(tls_broker.tls["cafile"])),
        RecordingLogger(),
    )
    async with running(good):
        assert good.connected
    # without our CA the broker's certificate cannot be verified: no connection
    log = RecordingLogger()
    untrusted = MqttBridge(MqttSettings.from_url(url, board_id=BOARD), log)
    async with running(untrusted, connect=False):
        await wait_until(lambda: untrusted.stats.connect_failures >= 1, 3.0, "TLS failure")
        assert not untrusted.connected
    assert "certificate" in (untrusted.stats.last_error or "").lower(), untrusted.stats.last_error
    assert "mqtt.unreachable" in log.events("warning")
    # tls_insecure skips verification (and says so)
    log = RecordingLogger()
    insecure = MqttBridge(MqttSettings.from_url(url, board_id=BOARD, tls_insecure=True), log)
    async with running(insecure):
        assert insecure.connected
    assert "mqtt.tls_insecure" in log.events("warning")
