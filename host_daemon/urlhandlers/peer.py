"""A scripted board at the far end of a link, in the event loop: the stand-in that lets a tool,
a bench or a test run a real session (handshake, parameters, modes) with no board.

    board = ScriptedBoard("mem://bench")          # opens its end first
    board.open()
    daemon = Daemon("mem://bench", cfg, ...)      # the other end
    await daemon.start()                          # HELLO -> BOARD_INFO, PARAMETERS, ACK

It answers HELLO with BOARD_INFO, PARAMETERS and ACK, SET_PARAMETERS and SET_MODE with ACK (or
the NACK it is told to give), PING with PONG; it sends telemetry only when told (`send`).
Every frame the host writes is kept (bounded), in order. It opens its end through
`serial.serial_for_url`, so it works on any byte-stream URL with a descriptor (mem://, a pty
master's slave path, socket://, a test's own handler).
"""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import Callable
from typing import Any

import serial

import host_daemon.urlhandlers  # noqa: F401  (mem:// and the project's handlers)
from protocol import messages as m
from protocol.base import Message
from protocol.framing import FrameEncoder, StreamDecoder, encode_frame

ONE_G = 8192  # accelerometer counts


def board_info(board_id: int = 0x1234, schema_hash: int = m.SCHEMA_HASH,
               major: int = m.PROTOCOL_VERSION_MAJOR) -> m.BoardInfo:
    """A BOARD_INFO this host accepts (unless told another schema or major)."""
    return m.BoardInfo(protocol_major=major, protocol_minor=m.PROTOCOL_VERSION_MINOR,
                       schema_hash=schema_hash, firmware_version=0x010000, board_id=board_id,
                       capabilities=0, tick_rate_hz=1000,
                       telemetry_rate_hz=m.PARAMETER_DEFAULTS["telemetry_rate_hz"],
                       watchdog_timeout_ms=m.PARAMETER_DEFAULTS["watchdog_timeout_ms"],
                       reset_cause=0)


def telemetry(board_time_us: int, mode: int = m.Mode.IDLE, fault_flags: int = 0,
              status_flags: int = int(m.StatusFlag.SESSION_OPEN),
              ee_accel: tuple[int, int, int] = (0, 0, -ONE_G),
              ee_gyro: tuple[int, int, int] = (0, 0, 0)) -> m.Telemetry:
    """A plausible sample: the arm at rest, gravity along z, pretension on every tendon."""
    return m.Telemetry(
        board_time_us=board_time_us & 0xFFFF_FFFF, tendon_torque=[300] * 4,
        motor_position=[0] * 4, motor_velocity=[0] * 4, ee_accel=list(ee_accel),
        ee_gyro=list(ee_gyro), base_accel=[0, 0, -ONE_G], base_gyro=[0, 0, 0], mode=mode,
        status_flags=status_flags, fault_flags=fault_flags, last_command_seq=0,
        last_command_age_us=0, round_trip_us=0, tick_duration_us=0, missed_ticks=0)


def default_parameters() -> m.Parameters:
    return m.Parameters(**m.PARAMETER_DEFAULTS)


class ScriptedBoard:
    """The far end of `url`, answering the handshake and commands from the event loop."""

    def __init__(self, url: str, *, info: m.BoardInfo | None = None,
                 nack: dict[int, tuple[int, int]] | None = None, keep: int | None = 4096,
                 on_frame: Callable[[ScriptedBoard, int, Message], None] | None = None
                 ) -> None:
        """`nack`: command MSG_ID -> (error, detail) answered instead of the ACK; `keep`: the
        frames kept (the oldest half goes past it; None: all)."""
        self.url = url
        self.info = info or board_info()
        self.nack = dict(nack or {})
        self.keep = keep
        self.on_frame = on_frame
        self.mode: int = m.Mode.IDLE
        self.parameters = default_parameters()
        #: every frame the host wrote, in order, as (seq, message) and as bytes
        self.received: list[tuple[int, Message]] = []
        self.frames: list[bytes] = []
        self.enc = FrameEncoder()
        self.dec = StreamDecoder()
        self.port: Any = None
        self.closed = asyncio.Event()
        self._loop: asyncio.AbstractEventLoop | None = None

    def open(self) -> ScriptedBoard:
        """Opens the board's end (in the running loop) and starts answering."""
        self._loop = asyncio.get_running_loop()
        self.port = serial.serial_for_url(self.url, timeout=0, write_timeout=0)
        self._loop.add_reader(self.port.fileno(), self._readable)
        return self

    async def serve(self) -> None:
        """Opens (unless open) and answers until cancelled or the host hangs up; then closes."""
        try:
            if self.port is None:
                self.open()
            await self.closed.wait()
        finally:
            self.close()

    def close(self) -> None:
        port, self.port = self.port, None
        if port is not None:
            if self._loop is not None:
                with contextlib.suppress(Exception):
                    self._loop.remove_reader(port.fileno())
            with contextlib.suppress(Exception):
                port.close()
        self.closed.set()

    def send(self, msg: Message, *, check: bool = True) -> None:
        """Writes one frame to the host now (what the link cannot take now is dropped)."""
        if self.port is not None:
            with contextlib.suppress(serial.SerialException, OSError):
                self.port.write(self.enc.encode(msg, check=check))

    def messages(self, cls: type[Message] | None = None) -> list[Message]:
        """The host's frames kept, of class `cls` (default: all)."""
        return [msg for _, msg in self.received if cls is None or isinstance(msg, cls)]

    def _readable(self) -> None:
        port = self.port
        if port is None:
            return
        try:
            data = port.read(65536)
        except (serial.SerialException, OSError):
            self.close()  # the host hung up
            return
        for seq, msg in self.dec.feed(data):
            self._record(seq, msg)
            if self.on_frame is not None:
                self.on_frame(self, seq, msg)
            self._answer(seq, msg)

    def _record(self, seq: int, msg: Message) -> None:
        self.received.append((seq, msg))
        self.frames.append(encode_frame(msg, seq, check=False))
        if self.keep is not None and len(self.frames) > self.keep:
            del self.frames[:self.keep // 2]
            del self.received[:self.keep // 2]

    def _reply(self, seq: int, msg: Message) -> bool:
        """ACK, or the NACK it was told to give; True when ACKed."""
        nack = self.nack.get(msg.MSG_ID)
        if nack is not None:
            self.send(m.Nack.from_values((msg.MSG_ID, seq, *nack)), check=False)
            return False
        self.send(m.Ack(command_id=msg.MSG_ID, command_seq=seq))
        return True

    def _answer(self, seq: int, msg: Message) -> None:
        handler = _ANSWERS.get(type(msg))
        if handler is not None:
            handler(self, seq, msg)

    def _on_hello(self, seq: int, msg: m.Hello) -> None:
        self.send(self.info, check=False)
        self.send(self.parameters)
        self._reply(seq, msg)

    def _on_set_parameters(self, seq: int, msg: m.SetParameters) -> None:
        if self._reply(seq, msg):
            self.parameters = m.Parameters(**msg.to_dict())

    def _on_set_mode(self, seq: int, msg: m.SetMode) -> None:
        if self._reply(seq, msg):
            self.mode = msg.mode

    def _on_ping(self, seq: int, msg: m.Ping) -> None:
        self.send(m.Pong(token=msg.token, board_time_us=0))


#: what the scripted board answers, by the host's message class (others: nothing)
_ANSWERS: dict[type[Message], Callable[[ScriptedBoard, int, Any], None]] = {
    m.Hello: ScriptedBoard._on_hello,
    m.SetParameters: ScriptedBoard._on_set_parameters,
    m.SetMode: ScriptedBoard._on_set_mode,
    m.Ping: ScriptedBoard._on_ping,
}
