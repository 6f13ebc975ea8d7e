"""The bridge in a process of its own (`host_daemon.mqtt_process.BridgeProcess`, what
`attach_mqtt` runs by default): offers out, commands and their replies across, its logs in the
daemon's logger, and it ends, "offline" first, when the daemon stops it or vanishes."""

from __future__ import annotations

import asyncio
import contextlib
import json
import os
from pathlib import Path

import pytest

from host_daemon.commands import Command, CommandError
from host_daemon.mqtt import MqttSettings
from host_daemon.mqtt_process import BRIDGE_NICE, BridgeProcess, bridge_nice
from host_daemon.realtime import set_realtime_priority

from .conftest import Broker
from .helpers import Observer, RecordingLogger, wait_until

BOARD = "p1"
BASE = f"aecom/{BOARD}"


def settings(broker: Broker, **kw: object) -> MqttSettings:
    return MqttSettings.from_url(broker.url, board_id=BOARD, **kw)


def gone(pid: int | None) -> bool:
    assert pid is not None
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    return False


async def stop(task: asyncio.Task[None]) -> None:
    task.cancel()
    with contextlib.suppress(asyncio.CancelledError):
        await task


async def test_offers_reach_the_broker_and_a_stop_publishes_offline(broker: Broker) -> None:
    log = RecordingLogger()
    bridge = BridgeProcess(settings(broker, state_rate_hz=50), log, on_estop=lambda: None)
    async with Observer(broker.port, [f"{BASE}/#"]) as obs:
        task = asyncio.create_task(bridge.serve())
        await wait_until(lambda: bridge.connected, 10, "bridge connected")
        assert bridge.pid not in (None, os.getpid())
        for n in range(20):
            bridge.offer_state({"n": n})
            await asyncio.sleep(0.01)
        bridge.offer_event("mode", {"to": "run"})
        await obs.wait_for(lambda ms: any(m.topic == f"{BASE}/event/mode" for m in ms)
                           and any(m.topic == f"{BASE}/state" for m in ms), 10)
        await stop(task)
        await obs.wait_for(lambda ms: ms[-1].topic == f"{BASE}/availability"
                           and ms[-1].payload == b"offline", 10)
    assert obs.on(f"{BASE}/event/mode")[0].json() == {"to": "run"}
    assert bridge.stats.states_offered == 20 and bridge.stats.published >= 2
    assert "mqtt.connected" in log.events("info")  # the child's log, in the daemon's logger
    assert gone(bridge.pid) and not bridge.connected
    with pytest.raises(ValueError, match="one topic level"):
        bridge.offer_event("a/b", {})


async def test_commands_cross_one_at_a_time_with_their_replies(broker: Broker) -> None:
    """An accepted command runs in this process and its ok comes back; a CommandError's text
    is the reply; any other exception is an internal error (the text of no traceback); an
    estop runs here at once and is acknowledged."""
    ran: list[str] = []
    estops: list[int] = []

    async def handler(cmd: Command) -> None:
        ran.append(cmd.kind)
        if cmd.kind == "gains":
            raise CommandError("gains", "refused here")
        if cmd.kind == "target":
            raise RuntimeError("boom")

    bridge = BridgeProcess(settings(broker, commands_enabled=True), RecordingLogger(),
                           on_estop=lambda: estops.append(1), on_command=handler)
    task = asyncio.create_task(bridge.serve())
    try:
        await wait_until(lambda: bridge.connected, 10, "bridge connected")
        async with Observer(broker.port, [f"{BASE}/command/+/result"]) as obs:
            await obs.publish(f"{BASE}/command/mode", json.dumps({"mode": "init"}).encode())
            await obs.wait_for(lambda ms: len(ms) >= 1, 10)
            await obs.publish(f"{BASE}/command/gains", json.dumps({"k_cp": 1.0}).encode())
            await obs.wait_for(lambda ms: len(ms) >= 2, 10)
            await obs.publish(f"{BASE}/command/target",
                              json.dumps({"config": {"theta_deg": 5, "phi_deg": 0}}).encode())
            await obs.wait_for(lambda ms: len(ms) >= 3, 10)
            await obs.publish(f"{BASE}/command/mode", b'{"mode": "estop"}')
            await obs.wait_for(lambda ms: len(ms) >= 4, 10)
        replies = [(m.topic.split("/")[-2], m.json()) for m in obs.messages]
    finally:
        await stop(task)
    assert replies[0] == ("mode", {"ok": True})
    assert replies[1] == ("gains", {"ok": False, "error": "gains: refused here"})
    assert replies[2][0] == "target" and replies[2][1]["ok"] is False
    assert "internal error" in replies[2][1]["error"] and "boom" not in replies[2][1]["error"]
    assert replies[3] == ("mode", {"ok": True})
    assert ran == ["mode", "gains", "target"] and estops == [1]
    s = bridge.stats
    assert s.estops == 1 and s.commands_accepted == 2 and s.commands_rejected == 2


async def test_the_bridge_ends_when_the_daemons_end_vanishes(broker: Broker) -> None:
    """The daemon killed (its end of the socket closed without a stop): the bridge publishes
    "offline" and its process ends."""
    bridge = BridgeProcess(settings(broker), RecordingLogger(), on_estop=lambda: None)
    async with Observer(broker.port, [f"{BASE}/availability"]) as obs:
        task = asyncio.create_task(bridge.serve())
        await wait_until(lambda: bridge.connected, 10, "bridge connected")
        writer = bridge._writer
        assert writer is not None
        writer.transport.abort()  # as the kernel does when the daemon dies
        await asyncio.wait_for(task, 15)
        await obs.wait_for(lambda ms: ms[-1].payload == b"offline", 10)
    assert gone(bridge.pid)


def _nice_of(pid: int) -> int:
    stat = Path(f"/proc/{pid}/stat").read_text()
    return int(stat[stat.rindex(")") + 2:].split()[16])


def test_the_bridge_is_niced_below_a_normal_loop_and_not_below_a_realtime_one() -> None:
    assert bridge_nice(os.SCHED_OTHER) == BRIDGE_NICE > 0
    assert bridge_nice(os.SCHED_FIFO) == 0 and bridge_nice(os.SCHED_RR) == 0
    assert bridge_nice(os.SCHED_FIFO | os.SCHED_RESET_ON_FORK) == 0


@pytest.mark.parametrize("fifo", [False, True])
async def test_the_bridge_process_takes_the_niceness_its_loop_calls_for(
        broker: Broker, fifo: bool) -> None:
    if fifo and set_realtime_priority(10) is not None:
        pytest.skip("SCHED_FIFO refused here")
    try:
        bridge = BridgeProcess(settings(broker), RecordingLogger(), on_estop=lambda: None)
        task = asyncio.create_task(bridge.serve())
        await wait_until(lambda: bridge.connected, 10, "bridge connected")
        assert bridge.pid is not None
        # the fork server's niceness is the daemon's (it started with the same)
        assert _nice_of(bridge.pid) == min(19, os.nice(0) + (0 if fifo else BRIDGE_NICE))
        await stop(task)
    finally:
        if fifo:
            set_realtime_priority(0)
