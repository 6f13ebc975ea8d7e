"""Runs an MqttBridge until killed (used by test_last_will.py).

usage: python -m tests.host_mqtt.bridge_proc URL BOARD_ID KEEPALIVE_S
Prints "CONNECTED" once the bridge is online.
"""

from __future__ import annotations

import asyncio
import sys

import structlog

from host_daemon.mqtt import MqttBridge, MqttSettings


async def main(url: str, board_id: str, keepalive: int) -> None:
    structlog.configure(logger_factory=structlog.PrintLoggerFactory(sys.stderr))
    settings = MqttSettings.from_url(url, board_id=board_id, keepalive=keepalive)
    bridge = MqttBridge(settings, structlog.get_logger("bridge_proc"))
    task = asyncio.create_task(bridge.run())
    while not bridge.connected:
        if task.done():
            task.result()
        await asyncio.sleep(0.01)
    print("CONNECTED", flush=True)
    n = 0
    while True:
        n += 1
        bridge.offer_state({"n": n})
        await asyncio.sleep(0.01)


if __name__ == "__main__":
    asyncio.run(main(sys.argv[1], sys.argv[2], int(sys.argv[3])))
