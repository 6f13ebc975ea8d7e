"""The session with the board: handshake, parameters, heartbeat, counters, reset detection,
reconnection. Application layer over `transport` (bytes) and `protocol.framing` (frames).

The session never knows whether the board is real: it speaks the protocol over a port URL.
"""

from __future__ import annotations

import asyncio
import contextlib
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from host_daemon.transport import SerialTransport, Transport, TransportError, TransportFactory
from protocol import messages as m
from protocol.base import Message
from protocol.framing import FrameEncoder, StreamDecoder
from protocol.handshake import own_hello, version_error
from protocol.names import enum_name

U32 = 0xFFFF_FFFF
#: board modes a SET_MODE IDLE would clear (the operator's explicit clear only)
LATCHED_BOARD_MODES = frozenset({int(m.Mode.FAULT), int(m.Mode.ESTOP), int(m.Mode.LOCKOUT)})


class SessionError(RuntimeError):
    """The board cannot be talked to (the message says why)."""


class VersionMismatchError(SessionError):
    """Board and host were built from different protocol catalogues."""


class NoAnswerError(SessionError):
    """The board never answered the handshake."""


class BoardChangedError(SessionError):
    """Another board (another board_id) answered behind the same port, and the session was
    told to treat that as fatal (`fatal_board_change`)."""


class NackError(SessionError):
    def __init__(self, nack: m.Nack, command: str) -> None:
        name = enum_name(m.Error, nack.error)
        super().__init__(f"board refused {command}: {name} (detail {nack.detail})")
        self.nack = nack


def describe_version(major: int, minor: int, schema_hash: int) -> str:
    return f"protocol {major}.{minor} (schema 0x{schema_hash:08X})"


HOST_VERSION = describe_version(m.PROTOCOL_VERSION_MAJOR, m.PROTOCOL_VERSION_MINOR,
                                m.SCHEMA_HASH)

#: the largest forward step between two telemetry sequence numbers still taken as the same
#: stream (frames lost in between); a lower number than the last that is not such a step is
#: the board's frame counter restarting (PROTOCOL.md section 4.5)
SEQ_CONTINUATION_MAX = 32


def version_mismatch(info: m.BoardInfo) -> str | None:
    """Why this host refuses `info`'s board (another major or schema hash), or None."""
    if not version_error(info.protocol_major, info.protocol_minor, info.schema_hash):
        return None  # PROTOCOL.md section 6: the hash counts only within one major.minor
    board = describe_version(info.protocol_major, info.protocol_minor, info.schema_hash)
    what = "major version" if info.protocol_major != m.PROTOCOL_VERSION_MAJOR else "schema hash"
    return f"board speaks {board}, this host speaks {HOST_VERSION} ({what} differs)"


@dataclass
class SessionStats:
    nacks: int = 0
    resets_detected: int = 0
    reconnects: int = 0
    handshakes: int = 0
    fault_events: int = 0
    port_losses: int = 0
    #: bytes of frames to the board dropped whole because the OS buffer stayed full, summed
    #: over the transports of earlier connections (the open one counts its own)
    tx_dropped_bytes: int = 0
    #: telemetry whose board_time_us went backwards while its sequence continued (not a
    #: reset, PROTOCOL.md section 4.5): logged and counted, the session goes on
    clock_anomalies: int = 0
    #: handshakes answered by another board_id than the session's first board
    board_changes: int = 0
    extra: dict[str, int] = field(default_factory=dict)


class BoardSession:
    """One board behind one port URL, kept alive across resets and port losses."""

    def __init__(self, url: str, baud: int = 921600, *, logger: Any,
                 parameters: m.SetParameters | None = None,
                 handshake_timeout_s: float = 0.5, handshake_attempts: int = 4,
                 reconnect_max_backoff_s: float = 0.5,
                 fatal_board_change: bool = False,
                 transport_factory: TransportFactory | None = None) -> None:
        """`transport_factory` makes the transport of each connection (default:
        `SerialTransport`, every URL through `serial.serial_for_url`)."""
        self.url = url
        self.baud = baud
        self.log = logger
        self.parameters_wanted = parameters
        self.handshake_timeout_s = handshake_timeout_s
        self.handshake_attempts = handshake_attempts
        self.reconnect_max_backoff_s = reconnect_max_backoff_s
        #: a handshake answered by another board_id ends the session (BoardChangedError)
        #: instead of starting a new one
        self.fatal_board_change = fatal_board_change
        #: the board_id of the board this session talks to (set at the first handshake)
        self.board_id: int | None = None
        #: why the session cannot go on (a foreign BOARD_INFO mid-session); maintain() raises it
        self.fatal: SessionError | None = None
        self.encoder = FrameEncoder()
        self.decoder = StreamDecoder()
        self.stats = SessionStats()
        self.board_info: m.BoardInfo | None = None
        self.parameters: m.Parameters | None = None
        self.ready = False
        self.last_telemetry_seq = 0
        #: the mode of the last telemetry frame (None before the first)
        self.last_board_mode: int | None = None
        self.last_send_s = 0.0
        #: callbacks: telemetry (seq, message, host receive time), any other message, and
        #: session state changes ("ready", "lost", "reset")
        self.on_telemetry: Callable[[int, m.Telemetry, float], None] | None = None
        self.on_message: Callable[[Message], None] | None = None
        self.on_state: Callable[[str], None] | None = None
        #: called once after a read whose bytes held telemetry, when every frame of it has
        #: been handed on (so a reaction answers the newest sample, not the first of a burst)
        self.on_telemetry_read: Callable[[], None] | None = None
        self.transport_factory: TransportFactory = transport_factory or SerialTransport
        self._transport: Transport | None = None
        self._pending: dict[tuple[int, int], asyncio.Future[Message]] = {}
        self._info_waiter: asyncio.Future[m.BoardInfo] | None = None
        self._lost = asyncio.Event()
        self._reset = asyncio.Event()
        self._last_board_time: int | None = None
        self._last_tele_seq: int | None = None
        #: what each board-to-host message does here, by class: (seq, msg, receive time) ->
        #: True when the frame was a telemetry sample (handed to on_telemetry, not to
        #: on_message). A class without an entry goes to on_message only.
        self._handlers: dict[type[Message], Callable[[int, Any, float], bool]] = {
            m.Telemetry: self._on_telemetry_frame,
            m.Ack: self._on_reply,
            m.Nack: self._on_nack,
            m.BoardInfo: self._on_board_info,
            m.Parameters: self._on_parameters,
            m.FaultEvent: self._on_fault_event,
        }

    # ------------------------------------------------------------------------------------------
    # bytes in, frames out
    # ------------------------------------------------------------------------------------------

    def _on_bytes(self, data: bytes) -> None:
        now = time.monotonic()
        telemetry = False
        handlers = self._handlers
        for seq, msg in self.decoder.feed(data):
            handler = handlers.get(type(msg))
            if handler is not None and handler(seq, msg, now):
                telemetry = True
            elif self.on_message is not None:
                self.on_message(msg)
        if telemetry and self.on_telemetry_read is not None:
            self.on_telemetry_read()

    def _on_telemetry_frame(self, seq: int, msg: m.Telemetry, now: float) -> bool:
        self._check_reset(seq, msg.board_time_us)
        self.last_telemetry_seq = seq
        self.last_board_mode = msg.mode
        if self.on_telemetry is not None:
            self.on_telemetry(seq, msg, now)
        return True

    def _on_reply(self, seq: int, msg: m.Ack | m.Nack, now: float) -> bool:
        fut = self._pending.pop((msg.command_id, msg.command_seq), None)
        if fut is not None and not fut.done():
            fut.set_result(msg)
        return False

    def _on_nack(self, seq: int, msg: m.Nack, now: float) -> bool:
        self.stats.nacks += 1
        if msg.error == m.Error.NO_SESSION and self.ready:
            # the board's session is closed: it restarted and its BOARD_INFO was lost (or
            # came when its sequence looked like a continuation)
            self._board_reset("NACK NO_SESSION")
        return self._on_reply(seq, msg, now)

    def _on_board_info(self, seq: int, msg: m.BoardInfo, now: float) -> bool:
        waiter = self._info_waiter
        if waiter is not None and not waiter.done():
            waiter.set_result(msg)
            return False
        why = version_mismatch(msg)
        if why is not None:
            self._fail(VersionMismatchError(
                f"unsolicited BOARD_INFO from {self.url}: {why}: refusing to talk"))
        elif self.ready:
            self._board_reset("unsolicited BOARD_INFO")
        self.board_info = msg
        return False

    def _on_parameters(self, seq: int, msg: m.Parameters, now: float) -> bool:
        self.parameters = msg
        return False

    def _on_fault_event(self, seq: int, msg: m.FaultEvent, now: float) -> bool:
        self.stats.fault_events += 1
        return False

    def _check_reset(self, seq: int, board_time_us: int) -> None:
        """PROTOCOL.md section 4.5: a reset is the board's sequence restarting (a lower
        number than the last that is no continuation) with board_time_us going backwards.
        A backward clock on a continuing sequence is a clock anomaly: logged, counted."""
        last, last_seq = self._last_board_time, self._last_tele_seq
        self._last_board_time, self._last_tele_seq = board_time_us, seq
        if last is None or last_seq is None or not self.ready:
            return
        back = (last - board_time_us) & U32
        if not 0 < back < 0x8000_0000:  # forward (a forward wrap would look like ~2^32)
            return
        restarted = seq < last_seq and ((seq - last_seq) & 0xFF) > SEQ_CONTINUATION_MAX
        if restarted:
            self._board_reset("sequence restarted and board clock went backwards")
        else:
            self.stats.clock_anomalies += 1
            self.log.warning("board_clock_anomaly", url=self.url, back_us=back,
                             seq=seq, last_seq=last_seq,
                             anomalies=self.stats.clock_anomalies)

    def _fail(self, error: SessionError) -> None:
        """The session cannot go on: maintain() raises `error`."""
        if self.fatal is None:
            self.fatal = error
            self.ready = False
            self.log.error("session_failed", url=self.url, error=str(error))
            self._reset.set()

    def _board_reset(self, why: str) -> None:
        if not self.ready:
            return
        self.stats.resets_detected += 1
        self.ready = False
        self.log.warning("board_reset_detected", reason=why, url=self.url)
        self._reset.set()
        if self.on_state is not None:
            self.on_state("reset")

    def _on_lost(self, exc: Exception | None) -> None:
        self.stats.port_losses += 1
        self.ready = False
        self.log.warning("port_lost", url=self.url, error=str(exc) if exc else None)
        for fut in self._pending.values():
            if not fut.done():
                fut.set_exception(TransportError(f"{self.url}: port lost"))
        self._pending.clear()
        self._lost.set()
        if self.on_state is not None:
            self.on_state("lost")

    # ------------------------------------------------------------------------------------------
    # sending
    # ------------------------------------------------------------------------------------------

    def send(self, msg: Message) -> int:
        """Sends one frame now (no waiting); returns its sequence number."""
        seq = self.encoder.seq
        frame = self.encoder.encode(msg)
        if self._transport is not None:
            self._transport.write(frame)
            self.last_send_s = time.monotonic()
        return seq

    def send_request(self, msg: Message) -> asyncio.Future[Message]:
        """Sends a command now (synchronously, ahead of anything not yet written) and returns
        the future of its ACK or NACK."""
        fut: asyncio.Future[Message] = asyncio.get_running_loop().create_future()
        seq = self.encoder.seq
        self._pending[(msg.MSG_ID, seq)] = fut
        key = (msg.MSG_ID, seq)

        def forget(f: asyncio.Future[Message]) -> None:
            if self._pending.get(key) is f:
                del self._pending[key]

        fut.add_done_callback(forget)
        self.send(msg)
        return fut

    async def request(self, msg: Message, timeout_s: float = 0.5) -> m.Ack:
        """Sends a command and waits for its ACK; raises NackError or TimeoutError."""
        loop = asyncio.get_running_loop()
        fut: asyncio.Future[Message] = loop.create_future()
        seq = self.encoder.seq
        self._pending[(msg.MSG_ID, seq)] = fut
        self.send(msg)
        try:
            reply = await asyncio.wait_for(fut, timeout_s)
        finally:
            self._pending.pop((msg.MSG_ID, seq), None)
        if isinstance(reply, m.Nack):
            raise NackError(reply, msg.NAME)
        assert isinstance(reply, m.Ack)
        return reply

    # ------------------------------------------------------------------------------------------
    # connecting
    # ------------------------------------------------------------------------------------------

    def _open(self) -> None:
        self._lost.clear()
        self.decoder.reset()
        self._retire_transport()
        transport = self.transport_factory(self.url, self.baud, self._on_bytes, self._on_lost)
        transport.open()
        self._transport = transport

    def _retire_transport(self) -> None:
        old, self._transport = self._transport, None
        if old is not None:
            old.close()
            self.stats.tx_dropped_bytes += old.tx_dropped_bytes

    async def handshake(self) -> m.BoardInfo:
        """HELLO until the board answers; checks versions; applies the wanted parameters."""
        loop = asyncio.get_running_loop()
        hello = own_hello()
        for attempt in range(self.handshake_attempts):
            self._info_waiter = loop.create_future()
            ack_fut: asyncio.Future[Message] = loop.create_future()
            seq = self.encoder.seq
            self._pending[(m.Hello.MSG_ID, seq)] = ack_fut
            self.send(hello)
            try:
                info = await asyncio.wait_for(asyncio.shield(self._info_waiter),
                                              self.handshake_timeout_s)
                reply = await asyncio.wait_for(ack_fut, self.handshake_timeout_s)
            except TimeoutError:
                self.log.info("handshake_retry", attempt=attempt + 1, url=self.url)
                continue
            finally:
                self._info_waiter = None
                self._pending.pop((m.Hello.MSG_ID, seq), None)
            why = version_mismatch(info)
            if isinstance(reply, m.Nack) or why is not None:
                board = describe_version(info.protocol_major, info.protocol_minor,
                                         info.schema_hash)
                said = (f" ({enum_name(m.Error, reply.error)})" if isinstance(reply, m.Nack)
                        else " (it ACKed our HELLO anyway)")
                raise VersionMismatchError(
                    f"board at {self.url} speaks {board}, this host speaks {HOST_VERSION}: "
                    f"refusing to talk{said}")
            self._check_board_id(info)
            self.board_info = info
            self.stats.handshakes += 1
            self._last_board_time = None
            self._last_tele_seq = None
            self.ready = True
            await self._apply_parameters()
            self.log.info("session_ready", url=self.url,
                          board=describe_version(info.protocol_major, info.protocol_minor,
                                                 info.schema_hash),
                          board_id=f"0x{info.board_id:08X}", tick_rate_hz=info.tick_rate_hz,
                          reset_cause=enum_name(m.ResetCause, info.reset_cause))
            if self.on_state is not None:
                self.on_state("ready")
            return info
        raise NoAnswerError(
            f"no answer to HELLO from {self.url} after {self.handshake_attempts} tries of "
            f"{self.handshake_timeout_s} s: is it an AeCoM board, powered, at {self.baud} baud?")

    def _check_board_id(self, info: m.BoardInfo) -> None:
        """The first board's id is the session's; another id behind the same port is a
        new board: logged `board_changed` (a new session), or fatal when so configured."""
        old = self.board_id
        if old is None:
            self.board_id = info.board_id
            return
        if info.board_id == old:
            return
        self.stats.board_changes += 1
        self.log.warning("board_changed", url=self.url, old_board_id=f"0x{old:08X}",
                         new_board_id=f"0x{info.board_id:08X}",
                         fatal=self.fatal_board_change)
        if self.fatal_board_change:
            raise BoardChangedError(
                f"another board answered at {self.url}: board_id 0x{info.board_id:08X}, "
                f"this session's board is 0x{old:08X}")
        self.board_id = info.board_id
        self.parameters = None  # a new board: send the parameters again
        if self.on_state is not None:
            self.on_state("board_changed")

    async def _apply_parameters(self) -> None:
        want = self.parameters_wanted
        if want is None:
            return
        if self.parameters is not None and self.parameters.to_dict() == want.to_dict():
            return
        try:
            await self.request(want)
        except NackError as e:
            self.log.warning("parameters_refused", error=str(e))
        except TimeoutError:
            self.log.warning("parameters_unanswered")

    async def connect(self) -> m.BoardInfo:
        """Opens the port and does the handshake (raises TransportError or SessionError)."""
        self._open()
        try:
            return await self.handshake()
        except BaseException:
            self.close()
            raise

    async def maintain(self) -> None:
        """Keeps the session up until cancelled: re-handshakes after a board reset, reopens
        the port with backoff after it disappears. Version mismatches end it (raised)."""
        backoff = 0.05
        while True:
            lost = asyncio.ensure_future(self._lost.wait())
            reset = asyncio.ensure_future(self._reset.wait())
            try:
                await asyncio.wait({lost, reset}, return_when=asyncio.FIRST_COMPLETED)
            finally:
                lost.cancel()
                reset.cancel()
            if self.fatal is not None:
                raise self.fatal
            if self._reset.is_set() and not self._lost.is_set():
                self._reset.clear()
                try:
                    await self.handshake()
                except NoAnswerError as e:
                    self.log.warning("rehandshake_failed", error=str(e))
                    self._reset.set()
                    await asyncio.sleep(backoff)
                continue
            # the port is gone: reopen with backoff
            self._reset.clear()
            while True:
                await asyncio.sleep(backoff)
                if self.fatal is not None:
                    raise self.fatal
                try:
                    self._open()
                    await self.handshake()
                except TransportError:
                    backoff = min(backoff * 2, self.reconnect_max_backoff_s)
                    self.close()
                    continue
                except NoAnswerError:
                    backoff = min(backoff * 2, self.reconnect_max_backoff_s)
                    self.close()
                    continue
                self.stats.reconnects += 1
                backoff = 0.05
                self.log.info("reconnected", url=self.url, reconnects=self.stats.reconnects)
                break

    def counters(self) -> dict[str, int]:
        """Every counter of the link: decoder rejections, gaps, nacks, resets, reconnects."""
        out = self.decoder.stats.as_dict()
        s = self.stats
        out.update(nacks=s.nacks, resets_detected=s.resets_detected, reconnects=s.reconnects,
                   handshakes=s.handshakes, fault_events=s.fault_events,
                   port_losses=s.port_losses, clock_anomalies=s.clock_anomalies,
                   board_changes=s.board_changes,
                   tx_dropped_bytes=s.tx_dropped_bytes + (
                       self._transport.tx_dropped_bytes if self._transport is not None else 0))
        return out

    def close(self) -> None:
        self._retire_transport()
        self.ready = False

    async def aclose(self) -> None:
        """Closes politely: a moving board goes idle if it can still hear us. A latched board
        (FAULT, ESTOP, LOCKOUT), or one whose mode no telemetry has shown yet, is left alone:
        SET_MODE IDLE is the operator's clear, never a side effect of a daemon stopping
        (docs/safety.md)."""
        mode = self.last_board_mode
        if self.ready and mode is not None and mode not in LATCHED_BOARD_MODES:
            with contextlib.suppress(Exception):
                await self.request(m.SetMode(mode=m.Mode.IDLE), timeout_s=0.2)
        self.close()
