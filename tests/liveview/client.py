"""A minimal Foxglove WebSocket client (the `foxglove.sdk.v1` / `foxglove.websocket.v1`
protocol) on the `websockets` package: the channels a server advertises, subscriptions, and
the messages that arrive, with their log times."""

from __future__ import annotations

import json
import struct
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any

from websockets.sync.client import ClientConnection, connect

SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]
_MESSAGE_DATA = 0x01
_HEADER = struct.Struct("<BIQ")


@dataclass
class Received:
    topic: str
    log_time_ns: int
    data: bytes


@dataclass
class FoxgloveClient:
    url: str
    channels: dict[str, dict[str, Any]] = field(default_factory=dict)
    messages: list[Received] = field(default_factory=list)
    _ws: ClientConnection | None = None
    _subs: dict[int, str] = field(default_factory=dict)

    def __enter__(self) -> FoxgloveClient:
        self._ws = connect(self.url, subprotocols=SUBPROTOCOLS, open_timeout=10)  # type: ignore[arg-type]
        return self

    def __exit__(self, *exc: object) -> None:
        assert self._ws is not None
        self._ws.close()

    def drain(self, quiet_s: float = 0.2) -> None:
        """Reads until nothing arrives for quiet_s."""
        while self._pump(quiet_s):
            pass

    def _pump(self, timeout_s: float) -> bool:
        """Reads what arrives within timeout_s (at most one frame); False if nothing did."""
        assert self._ws is not None
        try:
            frame = self._ws.recv(timeout=timeout_s)
        except TimeoutError:
            return False
        self._take(frame)
        return True

    def _take(self, frame: str | bytes) -> None:
        if isinstance(frame, str):
            msg = json.loads(frame)
            if msg.get("op") == "advertise":
                for ch in msg["channels"]:
                    self.channels[ch["topic"]] = ch
            elif msg.get("op") == "unadvertise":
                gone = set(msg["channelIds"])
                self.channels = {t: c for t, c in self.channels.items() if c["id"] not in gone}
            return
        op, sub_id, log_time = _HEADER.unpack_from(frame)
        if op == _MESSAGE_DATA and sub_id in self._subs:
            self.messages.append(Received(self._subs[sub_id], log_time,
                                          bytes(frame[_HEADER.size:])))

    def wait(self, pred: Callable[[], bool], timeout_s: float = 20.0, what: str = "") -> None:
        deadline = time.monotonic() + timeout_s
        while not pred():
            if time.monotonic() > deadline:
                raise AssertionError(f"timed out waiting for {what or pred}; channels "
                                     f"{sorted(self.channels)}, {len(self.messages)} messages")
            self._pump(0.05)

    def subscribe(self, topics: Iterable[str]) -> None:
        assert self._ws is not None
        subs = []
        for topic in topics:
            sub_id = len(self._subs) + 1
            self._subs[sub_id] = topic
            subs.append({"id": sub_id, "channelId": self.channels[topic]["id"]})
        self._ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))

    def on(self, topic: str) -> list[Received]:
        return [m for m in self.messages if m.topic == topic]
