"""Test helpers: a recording logger, an observing MQTT client, a running bridge."""

from __future__ import annotations

import asyncio
import contextlib
import json
import time
from collections.abc import AsyncIterator, Callable
from dataclasses import dataclass, field
from typing import Any

import aiomqtt

from host_daemon.mqtt import MqttBridge


@dataclass
class RecordingLogger:
    """Implements the bridge's LoggerLike and keeps every call."""

    records: list[tuple[str, str, dict[str, Any]]] = field(default_factory=list)

    def _rec(self, level: str, event: str, **kw: Any) -> None:
        self.records.append((level, event, kw))

    def debug(self, event: str, *args: Any, **kw: Any) -> None:
        self._rec("debug", event, **kw)

    def info(self, event: str, *args: Any, **kw: Any) -> None:
        self._rec("info", event, **kw)

    def warning(self, event: str, *args: Any, **kw: Any) -> None:
        self._rec("warning", event, **kw)

    def error(self, event: str, *args: Any, **kw: Any) -> None:
        self._rec("error", event, **kw)

    def events(self, level: str | None = None) -> list[str]:
        return [e for lv, e, _ in self.records if level is None or lv == level]


@dataclass
class Received:
    topic: str
    payload: bytes
    retain: bool
    t: float

    def json(self) -> Any:
        return json.loads(self.payload)


class Observer:
    """A plain MQTT client that records what arrives on some topics."""

    def __init__(self, port: int, topics: list[str], **client_kw: Any) -> None:
        self.port = port
        self.topics = topics
        self.client_kw = client_kw
        self.messages: list[Received] = []
        self.client: aiomqtt.Client | None = None
        self._task: asyncio.Task[None] | None = None

    async def __aenter__(self) -> Observer:
        self.client = aiomqtt.Client("127.0.0.1", self.port, **self.client_kw)
        await self.client.__aenter__()
        for topic in self.topics:
            await self.client.subscribe(topic, qos=1)
        self._task = asyncio.create_task(self._collect())
        return self

    async def __aexit__(self, *exc: object) -> None:
        assert self._task is not None and self.client is not None
        self._task.cancel()
        with contextlib.suppress(asyncio.CancelledError, aiomqtt.MqttError):
            await self._task
        with contextlib.suppress(aiomqtt.MqttError):
            await self.client.__aexit__(None, None, None)

    async def _collect(self) -> None:
        assert self.client is not None
        async for m in self.client.messages:
            payload = m.payload if isinstance(m.payload, bytes) else str(m.payload).encode()
            self.messages.append(Received(str(m.topic), payload, m.retain, time.monotonic()))

    def on(self, topic: str) -> list[Received]:
        return [m for m in self.messages if m.topic == topic]

    async def wait_for(
        self, pred: Callable[[list[Received]], bool], timeout: float = 5.0
    ) -> list[Received]:
        deadline = time.monotonic() + timeout
        while not pred(self.messages):
            if time.monotonic() > deadline:
                got = [(m.topic, m.payload) for m in self.messages]
                raise AssertionError(f"timed out after {timeout} s; got {got}")
            await asyncio.sleep(0.01)
        return self.messages

    async def publish(self, topic: str, payload: bytes | str, retain: bool = False) -> None:
        assert self.client is not None
        await self.client.publish(topic, payload, qos=1, retain=retain)


async def wait_until(pred: Callable[[], bool], timeout: float = 5.0, what: str = "") -> None:
    deadline = time.monotonic() + timeout
    while not pred():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout} s waiting for {what or pred}")
        await asyncio.sleep(0.01)


@contextlib.asynccontextmanager
async def running(
    bridge: MqttBridge, connect: bool = True, **run_kw: Any
) -> AsyncIterator[asyncio.Task[None]]:
    """Run the bridge in a task; wait until connected; cancel at the end."""
    task = asyncio.create_task(bridge.run(**run_kw))
    try:
        if connect:
            await wait_until(lambda: bridge.connected or task.done(), 5.0, "bridge connected")
            if task.done():
                task.result()
        yield task
    finally:
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task
