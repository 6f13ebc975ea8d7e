"""The MQTT bridge in a process of its own, so that no MQTT packet costs the control loop
its deadlines (issue 10: a flood of 1000 commands/s multiplied the loop's missed cycles).

A thread of its own (:class:`host_daemon.mqtt.BridgeThread`) keeps the broker's traffic off
the control loop's event loop but not off its interpreter: every packet of a flood is read,
parsed and rate-limited under the same GIL, and the control loop waits for it (up to the
interpreter's 5 ms switch interval at a time). :class:`BridgeProcess` runs the same
:class:`~host_daemon.mqtt.MqttBridge` (same topics, rate limit, bounded queue, estop
connection, retain rules) in a child process; only what the bridge lets through crosses to
the daemon, over a socket pair, one length-prefixed pickle per message:

daemon -> bridge   ``("state", dict)`` (at the state rate), ``("event", name, dict)``,
                   ``("reply", id, status, message)``, ``("estop_done", id, error)``,
                   ``("stop",)``
bridge -> daemon   ``("estop", id)`` (the moment the bridge reads it, ahead of everything),
                   ``("command", id, command)`` (one at a time: the bridge waits for its
                   reply), ``("stats", dict, connected)`` (when they change, at most every
                   20 ms), ``("log", level, event, fields)`` (info and above, and debug when
                   the daemon's logger has it enabled; at most 100 a second), ``("ended",
                   error)``

The daemon's side never blocks: what it sends is buffered by its event loop, and states and
events beyond :data:`PARENT_BUFFER_LIMIT` waiting bytes are dropped and counted (a stuck
bridge costs telemetry over MQTT, never a deadline). The child ignores SIGINT (the daemon
stops it, so that it publishes "offline" first) and ends when the daemon's end of the socket
closes, whatever killed the daemon. Started with the "forkserver" method: the daemon has
threads and a running event loop, which a plain fork would copy.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import inspect
import itertools
import logging
import multiprocessing
import os
import pickle
import signal
import socket
import struct
import time
from collections.abc import Callable, Mapping
from typing import Any, Final

from host_daemon.commands import Command, CommandError
from host_daemon.mqtt import (
    CommandHandler,
    EstopHandler,
    LoggerLike,
    MqttBridge,
    MqttSettings,
    MqttStats,
)

__all__ = ["BRIDGE_NICE", "PARENT_BUFFER_LIMIT", "BridgeProcess", "bridge_nice"]

_HEADER: Final = struct.Struct("!I")
#: the largest message either side accepts (a state is about 2 KiB)
MAX_FRAME_BYTES: Final = 1 << 20
#: bytes the daemon's side lets wait for the bridge before it drops states and events
PARENT_BUFFER_LIMIT: Final = 256 * 1024
STATS_PERIOD_S: Final = 0.02
LOG_RATE_PER_S: Final = 100.0
#: the bridge process's niceness above the daemon's: on a loaded host the control loop gets
#: the CPU first (raising it needs no privilege; an estop still crosses within milliseconds).
#: Not when the loop is real-time (SCHED_FIFO/RR, --realtime-priority): it runs ahead of every
#: normal process anyway, and a niced bridge would only fall behind the broker it reads, so
#: that an estop under a flood waits in its socket (43.8 ms once in 20 trials, docs/safety.md)
BRIDGE_NICE: Final = 5


def bridge_nice(parent_policy: int) -> int:
    """The niceness the bridge adds to its own, given the daemon's loop thread's policy."""
    policy = parent_policy & ~getattr(os, "SCHED_RESET_ON_FORK", 0)
    realtime = {getattr(os, "SCHED_FIFO", -1), getattr(os, "SCHED_RR", -1)}
    return 0 if policy in realtime else BRIDGE_NICE
#: how long a stop waits for the bridge to publish "offline" and end before killing it
STOP_TIMEOUT_S: Final = 5.0
#: seconds a stop waits for the bridge's run() to obey one cancellation before repeating it
_CANCEL_RETRY_S: Final = 0.5
_LOG_LEVELS: Final = ("debug", "info", "warning", "error")
_PLAIN: Final = (str, int, float, bool, type(None))


def _frame(message: tuple[Any, ...]) -> bytes:
    body = pickle.dumps(message, protocol=pickle.HIGHEST_PROTOCOL)
    return _HEADER.pack(len(body)) + body


async def _read_frame(reader: asyncio.StreamReader) -> tuple[Any, ...] | None:
    """The next message, or None at the end of the stream."""
    try:
        (size,) = _HEADER.unpack(await reader.readexactly(_HEADER.size))
        if size > MAX_FRAME_BYTES:
            raise ValueError(f"bridge message of {size} bytes (limit {MAX_FRAME_BYTES})")
        message = pickle.loads(await reader.readexactly(size))
    except (asyncio.IncompleteReadError, ConnectionError):
        return None
    if not isinstance(message, tuple) or not message or not isinstance(message[0], str):
        raise ValueError(f"malformed bridge message {message!r:.80}")
    return message


async def _call(handler: CommandHandler, command: Command) -> None:
    result = handler(command)
    if inspect.isawaitable(result):
        await result


# ------------------------------------------------------------------------------------------
# the bridge's side (the child process)
# ------------------------------------------------------------------------------------------


class _PipeLogger:
    """The child's logger: each line goes to the daemon's logger, rate-limited."""

    def __init__(self, send: Callable[[tuple[Any, ...]], None], debug: bool) -> None:
        self._send = send
        self._debug = debug
        self._tokens = LOG_RATE_PER_S
        self._last = time.monotonic()
        self._suppressed = 0

    def _emit(self, level: str, event: str, fields: dict[str, Any]) -> None:
        now = time.monotonic()
        self._tokens = min(LOG_RATE_PER_S, self._tokens + (now - self._last) * LOG_RATE_PER_S)
        self._last = now
        if self._tokens < 1.0:
            self._suppressed += 1
            return
        self._tokens -= 1.0
        plain = {k: v if isinstance(v, _PLAIN) else repr(v) for k, v in fields.items()
                 if k != "exc_info"}
        if self._suppressed:
            plain["log_lines_suppressed_before"] = self._suppressed
            self._suppressed = 0
        self._send(("log", level, event, plain))

    def debug(self, event: str, *args: Any, **kw: Any) -> None:
        if self._debug:
            self._emit("debug", event, kw)

    def info(self, event: str, *args: Any, **kw: Any) -> None:
        self._emit("info", event, kw)

    def warning(self, event: str, *args: Any, **kw: Any) -> None:
        self._emit("warning", event, kw)

    def error(self, event: str, *args: Any, **kw: Any) -> None:
        self._emit("error", event, kw)


class _ChildLink:
    """The child's end of the socket: commands and estops out, replies and states in."""

    def __init__(self, writer: asyncio.StreamWriter) -> None:
        self._writer = writer
        self._ids = itertools.count(1)
        self._pending: dict[int, asyncio.Future[tuple[str, str]]] = {}
        self._estops: dict[int, int] = {}
        self.bridge: _ChildBridge | None = None
        self.stop = asyncio.Event()

    def send(self, message: tuple[Any, ...]) -> None:
        if not self._writer.is_closing():
            self._writer.write(_frame(message))

    async def command(self, command: Command) -> None:
        """The bridge's command handler: the command runs in the daemon; its reply here."""
        ident = next(self._ids)
        fut: asyncio.Future[tuple[str, str]] = asyncio.get_running_loop().create_future()
        self._pending[ident] = fut
        self.send(("command", ident, command))
        try:
            status, message = await fut
        finally:
            self._pending.pop(ident, None)
        if status == "refused":
            raise CommandError("", message)  # str(exc) == message, the reply's text
        if status != "ok":
            raise RuntimeError(message)

    def send_estop(self, superseded: int) -> None:
        ident = next(self._ids)
        self._estops[ident] = superseded
        self.send(("estop", ident))

    def handle(self, message: tuple[Any, ...]) -> None:
        bridge = self.bridge
        assert bridge is not None
        kind = message[0]
        if kind == "state":
            bridge.offer_state(message[1])
        elif kind == "event":
            with contextlib.suppress(ValueError):
                bridge.offer_event(message[1], message[2])
        elif kind == "reply":
            fut = self._pending.get(message[1])
            if fut is not None and not fut.done():
                fut.set_result((message[2], message[3]))
        elif kind == "estop_done":
            superseded = self._estops.pop(message[1], 0)
            error = RuntimeError(message[2]) if message[2] is not None else None
            bridge._estop_done(error, superseded)
        elif kind == "stop":
            self.stop.set()
        else:
            raise ValueError(f"unknown bridge message {kind!r}")

    async def read_loop(self, reader: asyncio.StreamReader) -> None:
        while (message := await _read_frame(reader)) is not None:
            self.handle(message)
        self.stop.set()  # the daemon is gone

    async def stats_loop(self) -> None:
        last: tuple[dict[str, Any], bool] | None = None
        while True:
            self.send_stats(last)
            assert self.bridge is not None
            last = (dataclasses.asdict(self.bridge.stats), self.bridge.connected)
            await asyncio.sleep(STATS_PERIOD_S)

    def send_stats(self, last: tuple[dict[str, Any], bool] | None) -> None:
        assert self.bridge is not None
        now = (dataclasses.asdict(self.bridge.stats), self.bridge.connected)
        if now != last:
            self.send(("stats", *now))


class _ChildBridge(MqttBridge):
    """The bridge, with its estops handed to the daemon's process."""

    def __init__(self, settings: MqttSettings, logger: LoggerLike, link: _ChildLink,
                 commands: bool) -> None:
        super().__init__(settings, logger, on_command=link.command if commands else None,
                         on_estop=_no_estop)
        self._link = link

    def _deliver_estop(self, on_estop: EstopHandler, superseded: int) -> None:
        self._link.send_estop(superseded)  # "estop_done" from the daemon calls _estop_done


def _no_estop() -> None:  # pragma: no cover - never called: _deliver_estop is overridden
    raise AssertionError("the bridge process hands estops to the daemon")


def _child_main(sock: socket.socket, settings: MqttSettings, commands: bool,
                debug: bool, nice: int = BRIDGE_NICE) -> None:
    """The bridge process's entry point."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the daemon stops us, after "offline"
    with contextlib.suppress(OSError, AttributeError):  # normal scheduling, lower priority,
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))  # whatever the daemon's
    if nice:
        with contextlib.suppress(OSError):
            os.nice(nice)
    with contextlib.suppress(KeyboardInterrupt):
        asyncio.run(_child_async(sock, settings, commands, debug))


async def _child_async(sock: socket.socket, settings: MqttSettings, commands: bool,
                       debug: bool) -> None:
    reader, writer = await asyncio.open_connection(sock=sock)
    link = _ChildLink(writer)
    bridge = _ChildBridge(settings, _PipeLogger(link.send, debug), link, commands)
    link.bridge = bridge
    run = asyncio.create_task(bridge.run(), name="mqtt")
    helpers = {asyncio.create_task(link.read_loop(reader)), asyncio.create_task(link.stats_loop())}
    stopping = asyncio.create_task(link.stop.wait())
    error: str | None = None
    try:
        await asyncio.wait({run, stopping}, return_when=asyncio.FIRST_COMPLETED)
        if run.done() and not run.cancelled() and run.exception() is not None:
            error = repr(run.exception())
    finally:
        while not run.done():  # an awaited publish may swallow one cancellation: repeat it
            run.cancel()
            await asyncio.wait({run}, timeout=_CANCEL_RETRY_S)
        for task in (*helpers, stopping):
            task.cancel()
        with contextlib.suppress(Exception):
            link.send_stats(None)
            link.send(("ended", error))
            await writer.drain()
        writer.close()


# ------------------------------------------------------------------------------------------
# the daemon's side
# ------------------------------------------------------------------------------------------


class BridgeProcess:
    """Serves an :class:`MqttBridge` from a child process; the daemon's handle on it.

    The same face to the daemon as the bridge in a thread: ``offer_state``/``offer_event``
    never block, ``stats`` and ``connected`` are the bridge's (as of its last report, at most
    20 ms old), ``on_estop`` runs on the daemon's loop the moment the estop arrives, and
    ``on_command`` (a coroutine function or a plain one) runs there one command at a time.
    ``await serve()`` starts it and returns when it has ended; cancelling it stops the bridge
    (it publishes "offline"). ``thread`` is None (there is no thread); ``pid`` the child's.
    """

    thread: None = None

    def __init__(self, settings: MqttSettings, logger: LoggerLike, *,
                 on_estop: EstopHandler, on_command: CommandHandler | None = None) -> None:
        if settings.commands_enabled and on_command is None:
            raise ValueError("commands_enabled needs an on_command handler")
        self.settings = settings
        self._log = logger
        self._on_estop = on_estop
        self._on_command = on_command
        self._stats = MqttStats()
        self._connected = False
        self._dropped_here = 0
        self._offered = 0
        self._writer: asyncio.StreamWriter | None = None
        self._commands: set[asyncio.Task[None]] = set()
        self._error: str | None = None
        self.pid: int | None = None

    # ------------------------------------------------------------------ the daemon's API

    @property
    def connected(self) -> bool:
        return self._connected

    @property
    def stats(self) -> MqttStats:
        s = dataclasses.replace(self._stats)
        s.dropped += self._dropped_here
        s.states_offered = self._offered
        return s

    def offer_state(self, state: Mapping[str, Any]) -> None:
        """The latest state, for the bridge to publish at its state rate (never blocks)."""
        self._offered += 1
        self._send(("state", dict(state)), droppable=True)

    def offer_event(self, name: str, payload: Mapping[str, Any]) -> None:
        """An event for ``<base>/event/<name>`` (never blocks; dropped and counted when the
        bridge is not keeping up or not running)."""
        if not name or any(c in name for c in "/+#\x00"):
            raise ValueError(f"event name {name!r} must be one topic level without / + #")
        self._send(("event", name, dict(payload)), droppable=True)

    def _send(self, message: tuple[Any, ...], *, droppable: bool = False) -> None:
        writer = self._writer
        if writer is None or writer.is_closing() or (
                droppable and writer.transport.get_write_buffer_size() > PARENT_BUFFER_LIMIT):
            self._dropped_here += droppable
            return
        try:
            data = _frame(message)
        except (pickle.PicklingError, TypeError, AttributeError):
            self._dropped_here += 1  # an unencodable payload: the bridge would drop it too
            return
        writer.write(data)

    # ------------------------------------------------------------------ running it

    async def serve(self) -> None:
        """Starts the bridge process and serves it until it ends or this is cancelled."""
        loop = asyncio.get_running_loop()
        ours, theirs = socket.socketpair()
        debug = bool(getattr(self._log, "is_enabled_for", lambda _lvl: False)(logging.DEBUG))
        ctx = multiprocessing.get_context("forkserver")
        nice = bridge_nice(os.sched_getscheduler(0)) if hasattr(os, "sched_getscheduler") \
            else BRIDGE_NICE
        proc = ctx.Process(target=_child_main, name="aecom-mqtt-bridge", daemon=True,
                           args=(theirs, self.settings, self._on_command is not None, debug,
                                 nice))
        try:
            # the first start launches the fork server (a fraction of a second): off the loop
            await loop.run_in_executor(None, proc.start)
        finally:
            theirs.close()
        self.pid = proc.pid
        reader, self._writer = await asyncio.open_connection(sock=ours)
        try:
            while (message := await _read_frame(reader)) is not None:
                self._handle(message)
        except asyncio.CancelledError:
            await self._stop(reader)
            raise
        finally:
            await self._finish(proc)
        if self._error is not None:
            raise RuntimeError(f"the MQTT bridge process failed: {self._error}")

    async def _stop(self, reader: asyncio.StreamReader) -> None:
        self._send(("stop",))
        with contextlib.suppress(asyncio.TimeoutError, ValueError):
            async with asyncio.timeout(STOP_TIMEOUT_S):
                while (message := await _read_frame(reader)) is not None:
                    self._handle(message)

    async def _finish(self, proc: Any) -> None:
        for task in self._commands:
            task.cancel()
        if self._writer is not None:
            self._writer.close()
        loop = asyncio.get_running_loop()
        await loop.run_in_executor(None, proc.join, STOP_TIMEOUT_S)
        if proc.is_alive():
            self._log.warning("mqtt.bridge_killed", pid=proc.pid, note="did not stop in time")
            proc.kill()
            await loop.run_in_executor(None, proc.join, STOP_TIMEOUT_S)
        self._connected = False

    def _handle(self, message: tuple[Any, ...]) -> None:
        kind = message[0]
        if kind == "estop":
            error: str | None = None
            try:
                self._on_estop()
            except Exception as exc:
                error = repr(exc)
            self._send(("estop_done", message[1], error))
        elif kind == "command":
            task = asyncio.get_running_loop().create_task(self._command(message[1], message[2]))
            self._commands.add(task)
            task.add_done_callback(self._commands.discard)
        elif kind == "stats":
            self._stats = MqttStats(**message[1])
            self._connected = bool(message[2])
        elif kind == "log":
            level, event, fields = message[1], message[2], message[3]
            if level in _LOG_LEVELS:
                getattr(self._log, level)(event, **fields)
        elif kind == "ended":
            self._error = message[1]
        else:
            raise ValueError(f"unknown bridge message {kind!r}")

    async def _command(self, ident: int, command: Command) -> None:
        handler = self._on_command
        status, text = "ok", ""
        try:
            if handler is None:
                raise CommandError(command.kind, "no command handler")
            await _call(handler, command)
        except CommandError as exc:
            status, text = "refused", str(exc)
        except asyncio.CancelledError:
            self._send(("reply", ident, "refused",
                        f"{command.kind}: cancelled: the daemon is stopping"))
            raise
        except Exception as exc:
            status, text = "failed", repr(exc)
        self._send(("reply", ident, status, text))
