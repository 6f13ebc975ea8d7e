"""MQTT side of the host daemon: telemetry out, (optional) commands in.

The control loop talks to :class:`MqttBridge` through two synchronous, non-blocking
calls, :meth:`MqttBridge.offer_state` and :meth:`MqttBridge.offer_event`; the bridge's
own task (:meth:`MqttBridge.run`) owns the broker connection, reconnects with backoff
and never lets a slow or absent broker reach back into the loop.

Topics (``<base>`` defaults to ``aecom/<board_id>``)::

    <base>/availability            "online" / "offline", retained; "offline" is the will
    <base>/state                   latest state as JSON, at most state_rate_hz
    <base>/event/<name>            state-change events (mode changes, faults), JSON
    <base>/command/<kind>          commands in (only when commands_enabled)
    <base>/command/<kind>/result   {"ok": true} or {"ok": false, "error": "..."}

Drop policy: states are *sampled*: ``offer_state`` only keeps the latest state, a ticker
takes it ``state_rate_hz`` times a second (states superseded in between are coalesced,
not counted as drops) and puts it on a bounded queue shared with events. A sample or an
event that finds the queue full, or the broker disconnected, is dropped and counted in
``stats.dropped``; what is still queued when the connection breaks is dropped too, so a
reconnect never replays stale telemetry.

Threading: the bridge can serve from the caller's event loop (``await bridge.run()``) or,
as the daemon runs it, from a thread of its own with its own event loop
(:class:`BridgeThread`): then no MQTT packet is read, parsed or rate-limited on the control
loop. Only three things cross threads: ``offer_state`` (a latest-value slot, one atomic
assignment) and ``offer_event`` (``call_soon_threadsafe`` into the bridge's loop), both called
by the control loop and never blocking; accepted commands, run one at a time on the control
loop (``control_loop``) with ``run_coroutine_threadsafe``; and an estop, handed to the control
loop with ``call_soon_threadsafe`` the moment the bridge thread reads it, ahead of any queued
command. Every other method runs on the bridge's own loop.
"""

from __future__ import annotations

import asyncio
import contextlib
import inspect
import json
import math
import socket
import ssl
import threading
import time
from collections import deque
from collections.abc import Awaitable, Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, Final, Protocol
from urllib.parse import unquote, urlsplit

import aiomqtt
import structlog
from aiomqtt.exceptions import MqttConnectError
from paho.mqtt.subscribeoptions import SubscribeOptions

from host_daemon.commands import Command, CommandError, Mode, ModeCommand, parse_command
from host_daemon.util import finite, json_default

__all__ = [
    "BACKOFF_INITIAL_S",
    "BACKOFF_MAX_S",
    "BridgeThread",
    "CommandHandler",
    "LoggerLike",
    "MqttBridge",
    "MqttConfigError",
    "MqttSettings",
    "MqttStats",
    "encode_json",
]

BACKOFF_INITIAL_S: Final = 0.5
BACKOFF_MAX_S: Final = 10.0
_OFFLINE_TIMEOUT_S: Final = 2.0
_EVENT_QOS: Final = 1
_STATE_QOS: Final = 0

CommandHandler = Callable[[Command], Awaitable[None] | None]
"""Called once per valid command, in arrival order; may be sync or async and should
return promptly (commands are handled one at a time, from a bounded queue). Raising
refuses the command: a :class:`CommandError` sends its message back, any other exception
is logged and reported as an internal error."""

EstopHandler = Callable[[], object]
"""Called the moment an estop command is read, ahead of every queued command (it must send
SET_MODE ESTOP to the board right away): synchronously in the receive loop, or, with a
``control_loop`` on another thread, as that loop's next callback (``call_soon_threadsafe``)."""

#: TCP_NODELAY on the broker connection: without it a lone small packet (an estop's reply, a
#: PUBACK) can wait for the ACK of the previous one (Nagle + delayed ACK, ~40 ms on Linux)
_SOCKET_OPTIONS: Final = ((socket.IPPROTO_TCP, socket.TCP_NODELAY, 1),)

#: user properties (MQTT v5) a publisher may set to name itself for the rate limit
_CLIENT_ID_PROPERTIES: Final = ("client_id", "client-id", "clientid")


class LoggerLike(Protocol):
    """What the bridge needs of a (structlog) logger."""

    def debug(self, event: str, *args: Any, **kw: Any) -> Any: ...
    def info(self, event: str, *args: Any, **kw: Any) -> Any: ...
    def warning(self, event: str, *args: Any, **kw: Any) -> Any: ...
    def error(self, event: str, *args: Any, **kw: Any) -> Any: ...


class MqttConfigError(ValueError):
    """Invalid MQTT settings (bad URL, contradictory options)."""


def _check_topic_level(what: str, value: str) -> None:
    if not value or any(c in value for c in "/+#\x00"):
        raise MqttConfigError(f"{what} {value!r} must be a non-empty topic level without / + #")


@dataclass(frozen=True, slots=True)
class MqttSettings:
    """Where and how to connect, and what to publish.

    Usually built with :meth:`from_url`. ``password`` is never logged or shown in
    :attr:`display_url`.
    """

    host: str = "localhost"
    port: int = 1883
    tls: bool = False
    board_id: str = "board0"
    base_topic: str | None = None
    """Topic prefix; ``None`` means ``aecom/<board_id>``."""
    client_id: str | None = None
    """MQTT client identifier; ``None`` means ``aecom-host-<board_id>``."""
    username: str | None = None
    password: str | None = field(default=None, repr=False)
    ca_file: str | None = None
    """CA bundle to verify the broker with (``None``: the system's default CAs)."""
    cert_file: str | None = None
    """Client certificate (PEM) for mutual TLS; may also hold the key."""
    key_file: str | None = None
    tls_insecure: bool = False
    """Do not verify the broker's certificate nor its host name (testing only)."""
    commands_enabled: bool = False
    """Subscribe to ``<base>/command/+``. Off by default: the bridge is read-only."""
    state_rate_hz: float = 20.0
    queue_size: int = 256
    keepalive: int = 10
    """Seconds; the broker declares the daemon dead (will: "offline") after 1.5x this."""
    command_queue_size: int = 32
    """Bound of the incoming command queue; a command that finds it full is dropped,
    counted (``stats.commands_dropped``) and answered with an error."""
    command_rate_per_s: float = 20.0
    """Per-client command rate limit (token bucket refilled at this rate, ``command_burst``
    deep). The client is the MQTT v5 user property ``client_id`` when the publisher sets
    one, else the command topic (a global limit per topic). Estops are never limited."""
    command_burst: int = 40
    estop_connection: bool = True
    """With commands enabled, also subscribe to ``<base>/command/mode`` on a second connection
    (client id ``<client_id>-estop``, same credentials, no will) that acts on estops only, so
    an estop is not read behind a flood of other commands on the main connection's TCP stream
    (measured: docs/safety.md). Every other command, mode commands included, is still read
    on the main connection, in order; the main connection skips the estops."""

    def __post_init__(self) -> None:
        if not self.host:
            raise MqttConfigError("MQTT host must not be empty")
        if not 1 <= self.port <= 65535:
            raise MqttConfigError(f"MQTT port {self.port} is outside 1..65535")
        _check_topic_level("board_id", self.board_id)
        if self.base_topic is not None:
            parts = self.base_topic.split("/")
            if self.base_topic.startswith("$") or not all(parts):
                raise MqttConfigError(
                    f"base_topic {self.base_topic!r} must be non-empty levels joined by '/'"
                    " (no leading/trailing '/', no leading '$')"
                )
            for part in parts:
                _check_topic_level("base_topic level", part)
        if self.client_id is not None and not self.client_id:
            raise MqttConfigError("client_id must not be empty (use None for the default)")
        if self.username is not None and not self.username:
            raise MqttConfigError("MQTT username must not be empty (use None for anonymous)")
        if self.password is not None and self.username is None:
            raise MqttConfigError("an MQTT password needs a username")
        if not self.tls and (self.ca_file or self.cert_file or self.key_file or self.tls_insecure):
            raise MqttConfigError(
                "TLS options (ca_file, cert_file, key_file, tls_insecure) need TLS: "
                "use an mqtts:// URL or tls=True"
            )
        if self.key_file and not self.cert_file:
            raise MqttConfigError("key_file given without cert_file")
        if not (math.isfinite(self.state_rate_hz) and 0 < self.state_rate_hz <= 1000):
            raise MqttConfigError(f"state_rate_hz {self.state_rate_hz} is outside (0, 1000]")
        if self.queue_size < 1:
            raise MqttConfigError(f"queue_size {self.queue_size} must be >= 1")
        if not 1 <= self.keepalive <= 65535:
            raise MqttConfigError(f"keepalive {self.keepalive} s is outside 1..65535")
        if self.command_queue_size < 1 or self.command_burst < 1:
            raise MqttConfigError("command_queue_size and command_burst must be >= 1")
        if not (math.isfinite(self.command_rate_per_s) and self.command_rate_per_s > 0):
            raise MqttConfigError(f"command_rate_per_s {self.command_rate_per_s} must be > 0")

    @classmethod
    def from_url(cls, url: str, **kw: Any) -> MqttSettings:
        """Settings from ``mqtt://[user[:pass]@]host[:port]`` or ``mqtts://...``.

        The default port is 1883 for ``mqtt`` and 8883 for ``mqtts``. User name and
        password are percent-decoded. Keyword arguments set the other fields and
        override what the URL says (e.g. ``password=`` from a secret store).
        """
        try:
            parts = urlsplit(url)
            port = parts.port
        except ValueError as exc:
            raise MqttConfigError(f"bad MQTT URL {_redact(url)!r}: {exc}") from None
        scheme = parts.scheme.lower()
        if scheme not in ("mqtt", "mqtts"):
            raise MqttConfigError(
                f"bad MQTT URL {_redact(url)!r}: scheme must be mqtt:// or mqtts://"
                f" (got {parts.scheme + '://' if parts.scheme else 'none'})"
            )
        if not parts.hostname:
            raise MqttConfigError(f"bad MQTT URL {_redact(url)!r}: no host")
        if parts.path not in ("", "/") or parts.query or parts.fragment:
            raise MqttConfigError(
                f"bad MQTT URL {_redact(url)!r}: no path, query or fragment allowed"
                " (set the topic prefix with base_topic=)"
            )
        tls = scheme == "mqtts"
        values: dict[str, Any] = {
            "host": parts.hostname,
            "port": port if port is not None else (8883 if tls else 1883),
            "tls": tls,
        }
        if parts.username:  # "mqtt://:pw@h" has an empty user name: treat as none
            values["username"] = unquote(parts.username)
        if parts.password is not None:
            values["password"] = unquote(parts.password)
        values.update(kw)
        try:
            return cls(**values)
        except TypeError as exc:
            raise MqttConfigError(f"bad MQTT setting: {exc}") from None

    @property
    def base(self) -> str:
        return self.base_topic if self.base_topic is not None else f"aecom/{self.board_id}"

    @property
    def identifier(self) -> str:
        return self.client_id if self.client_id is not None else f"aecom-host-{self.board_id}"

    @property
    def display_url(self) -> str:
        """The broker URL without the password, for logs."""
        user = f"{self.username}@" if self.username is not None else ""
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"{'mqtts' if self.tls else 'mqtt'}://{user}{host}:{self.port}"

    @property
    def availability_topic(self) -> str:
        return f"{self.base}/availability"

    @property
    def state_topic(self) -> str:
        return f"{self.base}/state"

    def event_topic(self, name: str) -> str:
        return f"{self.base}/event/{name}"

    def command_topic(self, kind: str) -> str:
        return f"{self.base}/command/{kind}"

    def result_topic(self, kind: str) -> str:
        return f"{self.base}/command/{kind}/result"

    def tls_parameters(self) -> aiomqtt.TLSParameters | None:
        if not self.tls:
            return None
        return aiomqtt.TLSParameters(
            ca_certs=self.ca_file,
            certfile=self.cert_file,
            keyfile=self.key_file,
            cert_reqs=ssl.CERT_NONE if self.tls_insecure else ssl.CERT_REQUIRED,
        )


def _redact(url: str) -> str:
    """``url`` with any password replaced by ``***``."""
    try:
        parts = urlsplit(url)
        if parts.password is None:
            return url
        netloc = parts.netloc.rsplit("@", 1)
        user = netloc[0].split(":", 1)[0]
        return parts._replace(netloc=f"{user}:***@{netloc[1]}").geturl()
    except ValueError:
        return "<unparseable URL>"


@dataclass(slots=True)
class MqttStats:
    """Counters of a bridge; live (read them any time)."""

    published: int = 0
    """States and events handed to the broker."""
    dropped: int = 0
    """States (samples) and events lost: queue full, disconnected, or unencodable."""
    reconnects: int = 0
    """Connections made after the first one (each means a connection was lost)."""
    connect_failures: int = 0
    """Connection attempts that failed (broker unreachable, refused, TLS error)."""
    commands_accepted: int = 0
    commands_rejected: int = 0
    states_offered: int = 0
    commands_dropped: int = 0
    """Commands dropped unexecuted: the command queue was full, or an estop superseded them."""
    commands_rate_limited: int = 0
    """Commands refused by the per-client rate limit (never parsed)."""
    estops: int = 0
    """Estop commands acted on at arrival (ahead of the queue)."""
    tls_mismatches: int = 0
    """Connection failures diagnosed as plain MQTT against a TLS port or the reverse."""
    last_error: str | None = None
    """The most recent connection error, for status displays."""


@dataclass(frozen=True, slots=True)
class _Outgoing:
    topic: str
    payload: Mapping[str, Any]
    qos: int


def encode_json(payload: Mapping[str, Any]) -> bytes:
    """Compact JSON; NaN/inf become ``null`` (JSON has no such numbers)."""
    try:
        text = json.dumps(payload, separators=(",", ":"), allow_nan=False, default=json_default)
    except ValueError:
        text = json.dumps(
            finite(json.loads(json.dumps(payload, default=json_default))),
            separators=(",", ":"),
            allow_nan=False,
        )
    return text.encode()


class MqttBridge:
    """Publishes daemon state/events and receives commands over MQTT."""

    def __init__(
        self,
        settings: MqttSettings,
        logger: LoggerLike | None = None,
        *,
        on_command: CommandHandler | None = None,
        on_estop: EstopHandler | None = None,
        control_loop: asyncio.AbstractEventLoop | None = None,
    ) -> None:
        """``control_loop``: the loop ``on_command`` and ``on_estop`` run on (the daemon's);
        ``None``: the loop running :meth:`run`."""
        self.settings = settings
        self.stats = MqttStats()
        self._log: LoggerLike = (
            logger if logger is not None else structlog.get_logger("host_daemon.mqtt")
        )
        self._on_command = on_command
        self._queue: asyncio.Queue[_Outgoing] = asyncio.Queue(maxsize=settings.queue_size)
        #: (sequence number, state): one slot, replaced by one assignment (thread-safe)
        self._latest: tuple[int, dict[str, Any] | None] = (0, None)
        self._control_loop = control_loop
        #: the BridgeThread serving this bridge, if one does
        self.thread: BridgeThread | None = None
        #: the connected clients (main, then the estop connection's), for diagnostics
        self.clients: tuple[aiomqtt.Client, ...] = ()
        #: the loop running run() and its thread (None until run() starts)
        self._loop: asyncio.AbstractEventLoop | None = None
        self._loop_thread: int | None = None
        self._connected = False
        self._running = False
        self._queue_full_logged = False
        self._command_prefix = settings.command_topic("")
        self._on_estop = on_estop
        self._commands: deque[Command] = deque()
        self._commands_ready = asyncio.Event()
        #: rate limit: client -> (tokens, last refill time), and when it last got a reply
        self._buckets: dict[str, tuple[float, float]] = {}
        self._limited_replied: dict[str, float] = {}

    # ------------------------------------------------------------------ control-loop API

    @property
    def connected(self) -> bool:
        return self._connected

    @property
    def _latest_state(self) -> dict[str, Any] | None:
        return self._latest[1]

    def offer_state(self, state: Mapping[str, Any]) -> None:
        """Hand over the latest state; never blocks, never raises on broker trouble.

        Only the newest state is kept (a shallow copy); the bridge samples it at
        ``state_rate_hz``. Do not mutate nested containers after offering them. Safe from
        any one thread (the control loop's): the slot is replaced by one assignment.
        """
        self._latest = (self._latest[0] + 1, dict(state))
        self.stats.states_offered += 1

    def offer_event(self, name: str, payload: Mapping[str, Any]) -> None:
        """Queue an event for ``<base>/event/<name>``; dropped (and counted) when the
        queue is full or the broker is not connected. Never blocks; from another thread
        than the bridge's it is handed over with ``call_soon_threadsafe``."""
        if not name or any(c in name for c in "/+#\x00"):
            raise ValueError(f"event name {name!r} must be one topic level without / + #")
        item = _Outgoing(self.settings.event_topic(name), dict(payload), _EVENT_QOS)
        loop = self._loop
        if loop is None or threading.get_ident() == self._loop_thread:
            self._enqueue(item)
            return
        try:
            loop.call_soon_threadsafe(self._enqueue, item)
        except RuntimeError:  # the bridge's loop has closed
            self.stats.dropped += 1

    def _enqueue(self, item: _Outgoing) -> None:
        if not self._connected:
            self.stats.dropped += 1
            return
        try:
            self._queue.put_nowait(item)
        except asyncio.QueueFull:
            self.stats.dropped += 1
            if not self._queue_full_logged:
                self._queue_full_logged = True
                self._log.warning(
                    "mqtt.queue_full", queue_size=self.settings.queue_size, note="dropping"
                )

    # ------------------------------------------------------------------ connection loop

    async def run(self, on_command: CommandHandler | None = None) -> None:
        """Connect and serve until cancelled; reconnects with backoff, never raises on
        broker loss. On cancellation publishes "offline" (retained) and disconnects."""
        if self._running:
            raise RuntimeError("MqttBridge.run() is already running")
        if on_command is not None:
            self._on_command = on_command
        if self.settings.commands_enabled and self._on_command is None:
            raise ValueError("commands_enabled needs an on_command handler")
        self._running = True
        self._loop, self._loop_thread = asyncio.get_running_loop(), threading.get_ident()
        sampler = asyncio.create_task(self._sample_states(), name="mqtt-state-sampler")
        worker = asyncio.create_task(self._command_worker(), name="mqtt-commands")
        try:
            await self._connection_loop()
        finally:
            self._running = False
            self._loop = self._loop_thread = None
            await _cancel_all({sampler, worker})
            self._set_disconnected()

    async def _connection_loop(self) -> None:
        s = self.settings
        delay = BACKOFF_INITIAL_S
        ever_connected = False
        failing: str | None = None  # kind of the current failure streak, if any
        if s.tls_insecure:
            self._log.warning("mqtt.tls_insecure", url=s.display_url)
        while True:
            client = self._make_client(s.identifier, will=True)
            was_up = False
            try:
                async with client:
                    was_up = True
                    if ever_connected:
                        self.stats.reconnects += 1
                    ever_connected = True
                    failing = None
                    delay = BACKOFF_INITIAL_S
                    await self._serve(client)
            except MqttConnectError as exc:
                self.stats.connect_failures += 1
                self.stats.last_error = f"refused by broker: {exc}"
                if failing != "refused":
                    failing = "refused"
                    self._log.error(
                        "mqtt.refused",
                        url=s.display_url,
                        client_id=s.identifier,
                        reason=str(exc),
                        retry="with backoff",
                    )
                else:
                    self._log.debug("mqtt.retry_refused", reason=str(exc), delay_s=delay)
            except aiomqtt.MqttError as exc:
                self.stats.last_error = str(exc) or type(exc).__name__
                if not was_up and failing != "unreachable":
                    await self._diagnose_tls(exc)
                if was_up:
                    self._log.warning(
                        "mqtt.disconnected", url=s.display_url, error=self.stats.last_error
                    )
                    failing = "disconnected"
                else:
                    self.stats.connect_failures += 1
                    if failing != "unreachable":
                        self._log.warning(
                            "mqtt.unreachable",
                            url=s.display_url,
                            error=self.stats.last_error,
                            retry="with backoff",
                        )
                        failing = "unreachable"
                    else:
                        self._log.debug("mqtt.retry", error=self.stats.last_error, delay_s=delay)
            finally:
                self._set_disconnected()
            current = asyncio.current_task()
            if current is not None and current.cancelling():
                # a stop whose CancelledError a client's exit replaced by an MqttError (e.g.
                # a disconnect that failed): still a stop, never a reconnect
                raise asyncio.CancelledError
            await asyncio.sleep(delay)
            delay = min(delay * 2, BACKOFF_MAX_S)

    def _make_client(self, identifier: str, *, will: bool) -> aiomqtt.Client:
        s = self.settings
        return aiomqtt.Client(
            s.host,
            s.port,
            username=s.username,
            password=s.password,
            identifier=identifier,
            will=aiomqtt.Will(s.availability_topic, b"offline", qos=1, retain=True)
            if will else None,
            # MQTT v5: its subscription option "retain as published" keeps the retain
            # flag on live delivery, so a retained command is refused then too
            protocol=aiomqtt.ProtocolVersion.V5,
            clean_start=True,
            keepalive=s.keepalive,
            timeout=max(5.0, float(s.keepalive)),
            tls_params=s.tls_parameters(),
            tls_insecure=True if s.tls_insecure else None,
            socket_options=_SOCKET_OPTIONS,
        )

    async def _serve(self, client: aiomqtt.Client) -> None:
        s = self.settings
        async with contextlib.AsyncExitStack() as stack:
            side: aiomqtt.Client | None = None
            if s.commands_enabled and s.estop_connection:
                side = self._make_client(f"{s.identifier}-estop", will=False)
                await side.__aenter__()
                stack.push_async_callback(_quiet_exit, side)
            self.clients = (client,) if side is None else (client, side)
            try:
                await self._serve_with(client, side)
            finally:
                self.clients = ()

    async def _serve_with(self, client: aiomqtt.Client, side: aiomqtt.Client | None) -> None:
        s = self.settings
        options = SubscribeOptions(qos=1, retainAsPublished=True)
        try:
            await client.publish(s.availability_topic, b"online", qos=1, retain=True)
            if s.commands_enabled:
                await client.subscribe(s.command_topic("+"), options=options)
            if side is not None:
                await side.subscribe(s.command_topic("mode"), options=options)
            self._connected = True
            self._queue_full_logged = False
            self._log.info(
                "mqtt.connected",
                url=s.display_url,
                client_id=s.identifier,
                base=s.base,
                commands_enabled=s.commands_enabled,
                reconnects=self.stats.reconnects,
            )
            sender = asyncio.create_task(self._send_loop(client), name="mqtt-sender")
            receiver = asyncio.create_task(
                self._receive_loop(client, estops=False if side is not None else None),
                name="mqtt-receiver")
            tasks = {sender, receiver}
            if side is not None:
                tasks.add(asyncio.create_task(self._receive_loop(side, estops=True),
                                              name="mqtt-estop"))
            try:
                done, _ = await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
            finally:
                await _cancel_all(tasks)
            for task in done:
                task.result()  # re-raises the MqttError that ended the connection
            raise aiomqtt.MqttError("connection tasks ended")  # pragma: no cover
        except asyncio.CancelledError:
            # Clean shutdown: say so before the graceful DISCONNECT (which cancels the will).
            self._connected = False
            with contextlib.suppress(aiomqtt.MqttError, asyncio.TimeoutError):
                await client.publish(
                    s.availability_topic,
                    b"offline",
                    qos=1,
                    retain=True,
                    timeout=_OFFLINE_TIMEOUT_S,
                )
            self._log.info("mqtt.stopped", url=s.display_url)
            raise

    def _set_disconnected(self) -> None:
        self._connected = False
        while not self._queue.empty():  # stale telemetry is not replayed after a reconnect
            self._queue.get_nowait()
            self.stats.dropped += 1

    async def _sample_states(self) -> None:
        loop = asyncio.get_running_loop()
        period = 1.0 / self.settings.state_rate_hz
        next_tick = loop.time()
        seen = self._latest[0]
        while True:
            next_tick += period
            now = loop.time()
            if next_tick < now:  # fell behind (loop stalled): skip, do not burst
                next_tick = now + period
            await asyncio.sleep(next_tick - now)
            seq, state = self._latest  # one read of the slot: a consistent pair
            if seq != seen and state is not None:
                seen = seq
                self._enqueue(_Outgoing(self.settings.state_topic, state, _STATE_QOS))

    async def _send_loop(self, client: aiomqtt.Client) -> None:
        while True:
            item = await self._queue.get()
            try:
                payload = encode_json(item.payload)
            except (TypeError, ValueError) as exc:
                self.stats.dropped += 1
                self._log.debug("mqtt.unencodable", topic=item.topic, error=str(exc))
                continue
            try:
                await client.publish(item.topic, payload, qos=item.qos)
            except aiomqtt.MqttError:
                self.stats.dropped += 1
                raise
            self.stats.published += 1
            current = asyncio.current_task()
            if current is not None and current.cancelling():
                raise asyncio.CancelledError  # a cancel the publish's wait_for swallowed
            self._queue_full_logged = False

    async def _receive_loop(self, client: aiomqtt.Client, estops: bool | None = None) -> None:
        """``estops``: None, every command; True, only estops (the estop connection);
        False, all but estops (the main connection beside an estop connection)."""
        # Iterated even with commands disabled: it is how a lost connection shows up.
        # Never awaits a publish or a command's execution: replies go to the send queue,
        # commands to the bounded command queue, estops straight to on_estop.
        async for message in client.messages:
            topic = str(message.topic)
            if not topic.startswith(self._command_prefix):
                continue
            kind = topic[len(self._command_prefix) :]
            if "/" in kind:  # e.g. our own .../result replies; not subscribed, but be safe
                continue
            payload = message.payload
            raw = payload if isinstance(payload, bytes) else str(payload or "").encode()
            if estops is not None and (_estop_of(kind, raw) is not None) is not estops:
                continue  # the other connection's
            self._on_command_message(kind, raw, bool(message.retain),
                                     _client_of(message, kind))

    def _reply(self, kind: str, ok: bool, error: str = "") -> None:
        reply: dict[str, Any] = {"ok": True} if ok else {"ok": False, "error": error}
        self._enqueue(_Outgoing(self.settings.result_topic(kind), reply, 1))

    def _on_command_message(self, kind: str, raw: bytes, retained: bool, client: str) -> None:
        """One command as it is read (synchronous: nothing here waits)."""
        if retained:
            # A retained command would be re-executed on every reconnect: never act on it
            # (on live delivery too: the subscription keeps the retain flag, MQTT v5).
            self.stats.commands_rejected += 1
            self._log.debug("mqtt.command_rejected", kind=kind, error="retained")
            self._reply(kind, False,
                        f"{kind}: retained commands are ignored (publish with retain=false)")
            return
        estop = _estop_of(kind, raw)
        if estop is not None:
            self._estop(estop)
            return
        if not self._take_token(client):
            self.stats.commands_rate_limited += 1
            now = time.monotonic()
            if now - self._limited_replied.get(client, -math.inf) >= 1.0:
                self._limited_replied[client] = now  # one reply a second per client
                self._reply(kind, False, f"{kind}: rate limit of "
                            f"{self.settings.command_rate_per_s:g} commands/s exceeded "
                            f"({self.stats.commands_rate_limited} refused so far)")
            return
        try:
            command: Command = parse_command(kind, raw)
        except CommandError as exc:
            self.stats.commands_rejected += 1
            self._log.debug("mqtt.command_rejected", kind=kind, error=str(exc))
            self._reply(kind, False, str(exc))
            return
        if len(self._commands) >= self.settings.command_queue_size:
            self.stats.commands_dropped += 1
            self._log.warning("mqtt.command_dropped", kind=kind, reason="queue full",
                              dropped=self.stats.commands_dropped)
            self._reply(kind, False, f"{kind}: dropped: the command queue is full "
                        f"({self.settings.command_queue_size} waiting)")
            return
        self._commands.append(command)
        self._commands_ready.set()

    def _take_token(self, client: str) -> bool:
        s = self.settings
        now = time.monotonic()
        tokens, last = self._buckets.get(client, (float(s.command_burst), now))
        tokens = min(float(s.command_burst), tokens + (now - last) * s.command_rate_per_s)
        if len(self._buckets) > 1024:  # bounded: forget the idle clients
            self._buckets.clear()
            self._limited_replied.clear()
        if tokens < 1.0:
            self._buckets[client] = (tokens, now)
            return False
        self._buckets[client] = (tokens - 1.0, now)
        return True

    def _estop(self, command: ModeCommand) -> None:
        """An estop at arrival: on_estop now, then everything still queued is dropped."""
        self.stats.estops += 1
        superseded = list(self._commands)
        self._commands.clear()
        if self._on_estop is None:
            self._commands.append(command)  # no fast path: first in the queue
            self._commands_ready.set()
        else:
            self._deliver_estop(self._on_estop, len(superseded))
        for cmd in superseded:
            self.stats.commands_dropped += 1
            self._reply(cmd.kind, False, f"{cmd.kind}: dropped: superseded by an estop")

    def _deliver_estop(self, on_estop: EstopHandler, superseded: int) -> None:
        """Runs ``on_estop`` now (or as the control loop's next callback when that loop is
        another thread's); ``_estop_done`` follows with the outcome. The bridge process
        (host_daemon/mqtt_process.py) overrides it to hand the estop to the daemon's process."""
        if self._foreign_control_loop() is not None:
            self._estop_cross(on_estop, superseded)
            return
        try:
            on_estop()
        except Exception as exc:
            self._estop_done(exc, superseded)
        else:
            self._estop_done(None, superseded)

    def _estop_cross(self, on_estop: EstopHandler, superseded: int) -> None:
        """The estop handed to the control loop as its next callback; the outcome comes back
        to the bridge's loop (reply and counts)."""
        control, home = self._control_loop, self._loop
        assert control is not None and home is not None

        def in_control_loop() -> None:
            error: BaseException | None = None
            try:
                on_estop()
            except Exception as exc:
                error = exc
            with contextlib.suppress(RuntimeError):  # the bridge stopped meanwhile
                home.call_soon_threadsafe(self._estop_done, error, superseded)

        try:
            control.call_soon_threadsafe(in_control_loop)
        except RuntimeError as exc:  # the control loop has closed
            self._estop_done(exc, superseded)

    def _estop_done(self, error: BaseException | None, superseded: int) -> None:
        if error is not None:
            self.stats.commands_rejected += 1
            self._log.error("mqtt.estop_failed", error=repr(error), exc_info=error)
            self._reply("mode", False, "mode: internal error while executing the estop")
        else:
            self.stats.commands_accepted += 1
            self._log.info("mqtt.estop", superseded=superseded)
            self._reply("mode", True)

    def _foreign_control_loop(self) -> asyncio.AbstractEventLoop | None:
        """The control loop when it is not the loop running the bridge, else None."""
        control = self._control_loop
        if control is None or self._loop is None or control is self._loop:
            return None
        return control

    async def _command_worker(self) -> None:
        """Executes the queued commands one at a time, in arrival order."""
        while True:
            while not self._commands:
                self._commands_ready.clear()
                await self._commands_ready.wait()
            command = self._commands.popleft()
            ok, error = await self._execute(command)
            self._reply(command.kind, ok, error)

    async def _diagnose_tls(self, exc: BaseException) -> None:
        """A failed first connection: is it plain MQTT against a TLS port or the reverse?
        Logs ``mqtt_tls_mismatch`` with a hint when so."""
        s = self.settings
        text = f"{exc} {exc.__cause__ or ''} {exc.__context__ or ''}".lower()
        hint: str | None = None
        if s.tls and (any(w in text for w in ("wrong version number", "wrong_version",
                                              "record layer", "packet length"))
                      or await _speaks_plain_mqtt(s.host, s.port)):
            hint = (f"{s.host}:{s.port} does not speak TLS: use mqtt:// (plain) or the "
                    "broker's TLS port (usually 8883)")
        elif not s.tls and await _speaks_tls(s.host, s.port):
            hint = (f"{s.host}:{s.port} speaks TLS: use mqtts:// (and --mqtt-ca for a "
                    "private CA) or the broker's plain port (usually 1883)")
        if hint is not None:
            self.stats.tls_mismatches += 1
            self._log.error("mqtt_tls_mismatch", url=s.display_url, error=str(exc), hint=hint)

    async def _execute(self, command: Command) -> tuple[bool, str]:
        kind = command.kind
        handler = self._on_command
        try:
            if handler is None:
                raise CommandError(kind, "no command handler")
            control = self._foreign_control_loop()
            if control is None:
                await _call(handler, command)
            else:  # on the control loop; this (the bridge's) loop waits, that one never does
                await asyncio.wrap_future(
                    asyncio.run_coroutine_threadsafe(_call(handler, command), control))
        except CommandError as exc:
            self.stats.commands_rejected += 1
            self._log.debug("mqtt.command_refused", kind=kind, error=str(exc))
            return False, str(exc)
        except asyncio.CancelledError:
            task = asyncio.current_task()
            if task is not None and task.cancelling():
                raise  # the bridge is stopping
            self.stats.commands_rejected += 1  # the control loop cancelled it (stopping)
            return False, f"{kind}: cancelled: the daemon is stopping"
        except Exception as exc:
            self.stats.commands_rejected += 1
            self._log.error(
                "mqtt.command_handler_failed", kind=kind, error=repr(exc), exc_info=True
            )
            return False, f"{kind}: internal error while executing the command"
        self.stats.commands_accepted += 1
        self._log.debug("mqtt.command_accepted", kind=kind)
        return True, ""


class BridgeThread:
    """Serves an :class:`MqttBridge` from a thread of its own, with its own event loop, so
    the broker's traffic (a flood included) is read, parsed and rate-limited off the
    control loop. Commands and estops still run on ``bridge``'s ``control_loop``.

    ``start()`` once; ``stop()`` from any thread asks the bridge to publish "offline" and
    disconnect; ``await wait()`` (on the control loop) returns when the thread has ended and
    re-raises what ended the bridge, if anything but a stop did.
    """

    def __init__(self, bridge: MqttBridge, *, name: str = "mqtt-bridge",
                 on_command: CommandHandler | None = None) -> None:
        self.bridge = bridge
        bridge.thread = self
        self._on_command = on_command
        self._thread = threading.Thread(target=self._main, name=name, daemon=True)
        self._loop: asyncio.AbstractEventLoop | None = None
        self._task: asyncio.Task[None] | None = None
        self._started = threading.Event()
        self._stop_requested = False
        self._done = threading.Event()
        self._error: BaseException | None = None
        self._waiters: list[tuple[asyncio.AbstractEventLoop, asyncio.Future[None]]] = []
        self._lock = threading.Lock()

    @property
    def ident(self) -> int | None:
        """The bridge thread's id (``threading.get_ident()`` inside it), once started."""
        return self._thread.ident

    def start(self) -> None:
        self._thread.start()
        self._started.wait()

    def _main(self) -> None:
        loop = asyncio.new_event_loop()
        self._loop = loop
        try:
            self._task = loop.create_task(self.bridge.run(on_command=self._on_command),
                                          name="mqtt")
            self._started.set()
            if self._stop_requested:
                self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                loop.run_until_complete(self._task)
        except BaseException as exc:  # handed to wait(): the thread itself never raises
            self._error = exc
        finally:
            self._started.set()
            with contextlib.suppress(Exception):
                loop.run_until_complete(loop.shutdown_asyncgens())
                loop.run_until_complete(loop.shutdown_default_executor())
            loop.close()
            with self._lock:
                self._done.set()
                waiters, self._waiters = self._waiters, []
            for waiter_loop, fut in waiters:
                with contextlib.suppress(RuntimeError):
                    waiter_loop.call_soon_threadsafe(_resolve, fut)

    def stop(self) -> None:
        """Ask the bridge to stop (non-blocking, any thread, idempotent)."""
        self._stop_requested = True
        loop, task = self._loop, self._task
        if loop is not None and task is not None:
            with contextlib.suppress(RuntimeError):  # its loop has closed: it has ended
                loop.call_soon_threadsafe(task.cancel)

    def join(self, timeout_s: float | None = None) -> bool:
        """Wait (blocking) for the thread; True if it has ended."""
        self._thread.join(timeout_s)
        return not self._thread.is_alive()

    async def wait(self) -> None:
        """Until the thread has ended; re-raises the bridge's error, if any."""
        loop = asyncio.get_running_loop()
        with self._lock:
            fut: asyncio.Future[None] | None = None
            if not self._done.is_set():
                fut = loop.create_future()
                self._waiters.append((loop, fut))
        if fut is not None:
            await fut
        if self._error is not None:
            raise self._error

    async def serve(self) -> None:
        """``start()``, then ``wait()``; cancelling it stops the bridge (it publishes
        "offline") and waits for the thread to end."""
        if self._thread.ident is None:
            self.start()
        try:
            await asyncio.shield(self.wait())
        except asyncio.CancelledError:
            while not self._done.is_set():  # repeated: a stop can be swallowed (see _cancel_all),
                self.stop()                 # not before "offline" had its time
                await asyncio.wait({asyncio.ensure_future(self.wait())},
                                   timeout=_OFFLINE_TIMEOUT_S + 1.0)
            with contextlib.suppress(Exception):
                await self.wait()
            raise


def _resolve(fut: asyncio.Future[None]) -> None:
    if not fut.done():
        fut.set_result(None)


#: how often a cancellation not yet obeyed is repeated
_RECANCEL_S: Final = 0.5


async def _cancel_all(tasks: set[asyncio.Task[Any]]) -> None:
    """Cancels `tasks` and waits until each has ended, cancelling again every _RECANCEL_S:
    Python 3.11's asyncio.wait_for (inside aiomqtt's publish) swallows a cancellation that
    arrives as its future completes, and a task that swallowed one would keep a one-shot
    cancel-and-gather waiting for ever (the bridge's stop hung in bench_safety.py)."""
    pending = {t for t in tasks if not t.done()}
    while pending:
        for task in pending:
            task.cancel()
        _, pending = await asyncio.wait(pending, timeout=_RECANCEL_S)
    for task in tasks:  # retrieve their outcomes (nothing is re-raised here)
        if not task.cancelled():
            task.exception()


async def _quiet_exit(client: aiomqtt.Client) -> None:
    """Disconnects the estop connection; its failure never replaces what ended the main one
    (a stop's CancelledError above all)."""
    with contextlib.suppress(aiomqtt.MqttError, asyncio.TimeoutError):
        await client.__aexit__(None, None, None)


def _estop_of(kind: str, raw: bytes) -> ModeCommand | None:
    """The estop command this message is, if it is one (a cheap test first)."""
    if kind != "mode" or b"estop" not in raw:
        return None
    try:
        command = parse_command(kind, raw)
    except CommandError:
        return None
    if isinstance(command, ModeCommand) and command.mode is Mode.ESTOP:
        return command
    return None


async def _call(handler: CommandHandler, command: Command) -> None:
    result = handler(command)
    if inspect.isawaitable(result):
        await result


def _client_of(message: aiomqtt.Message, kind: str) -> str:
    """The rate limit's key: the publisher's MQTT v5 user property ``client_id`` if set,
    else the command topic (one global limit per kind)."""
    props = getattr(message, "properties", None)
    for name, value in getattr(props, "UserProperty", None) or ():
        if name.lower() in _CLIENT_ID_PROPERTIES:
            return f"client:{value}"
    return f"topic:{kind}"


#: a minimal MQTT 3.1.1 CONNECT (client id "aecom-probe", clean session): any MQTT broker
#: answers it with a CONNACK (packet type 2), even one that then refuses the client
_PROBE_CONNECT: Final = bytes([0x10, 23, 0, 4]) + b"MQTT" + bytes([4, 2, 0, 10, 0, 11]) + \
    b"aecom-probe"


async def _speaks_plain_mqtt(host: str, port: int, timeout_s: float = 2.0) -> bool:
    """Whether host:port answers a plain (unencrypted) MQTT CONNECT with a CONNACK."""
    try:
        reader, writer = await asyncio.wait_for(asyncio.open_connection(host, port), timeout_s)
    except (OSError, TimeoutError):
        return False
    try:
        writer.write(_PROBE_CONNECT)
        first = await asyncio.wait_for(reader.read(1), timeout_s)
        return first[:1] == b"\x20"
    except (OSError, TimeoutError):
        return False
    finally:
        writer.close()
        with contextlib.suppress(Exception):
            await writer.wait_closed()


async def _speaks_tls(host: str, port: int, timeout_s: float = 2.0) -> bool:
    """Whether host:port completes a TLS handshake (certificate not checked)."""
    ctx = ssl.create_default_context()
    ctx.check_hostname = False
    ctx.verify_mode = ssl.CERT_NONE
    try:
        _, writer = await asyncio.wait_for(
            asyncio.open_connection(host, port, ssl=ctx, family=socket.AF_UNSPEC), timeout_s)
    except (OSError, TimeoutError, ssl.SSLError):
        return False
    writer.close()
    with contextlib.suppress(Exception):
        await writer.wait_closed()
    return True
