"""A scriptable fake board on a pty pair, or on any pyserial URL's far end (`url="mem://NAME"`),
as a thread in the test process: answers HELLO with BOARD_INFO, PARAMETERS and ACK, ACKs or
NACKs SET_MODE as told, streams telemetry with the mode and flags it is given, and records every
frame the host writes, in order. (`host_daemon.urlhandlers.peer.ScriptedBoard` is the same
board in the event loop, without telemetry of its own.)"""

from __future__ import annotations

import contextlib
import os
import threading
import time
import tty
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import serial

from host_daemon.urlhandlers.peer import ONE_G, board_info, telemetry
from protocol import messages as m
from protocol.base import Message
from protocol.framing import FrameEncoder, StreamDecoder

__all__ = ["ONE_G", "FakeBoard", "board_info", "telemetry"]


@dataclass
class FakeBoard:
    info: m.BoardInfo = field(default_factory=board_info)
    mode: int = m.Mode.IDLE
    fault_flags: int = 0
    #: SET_MODE target -> a NACK (error, detail) instead of the ACK
    refuse: dict[int, tuple[int, int]] = field(default_factory=dict)
    #: telemetry period, s (0: none)
    period_s: float = 0.004
    #: every frame the host wrote, in order
    received: list[Message] = field(default_factory=list)
    on_frame: Callable[[FakeBoard, int, Message], None] | None = None
    telemetry_fn: Callable[[FakeBoard, int], m.Telemetry] | None = None
    #: the board's end: None for a new pty (the host opens `path`), or a URL whose far end
    #: the host opens (mem://NAME: `path` is that URL)
    url: str | None = None

    def __post_init__(self) -> None:
        self._port: Any = None
        if self.url is None:
            self.master, slave = os.openpty()
            tty.setraw(slave)
            self.path = os.ttyname(slave)
            os.close(slave)
        else:
            self._port = serial.serial_for_url(self.url, timeout=0, write_timeout=0)
            self.master = self._port.fileno()
            self.path = self.url
        self.enc, self.dec = FrameEncoder(), StreamDecoder()
        self.board_time_us = 1_000_000
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def __enter__(self) -> FakeBoard:
        self._thread.start()
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5)
        if self._port is not None:
            self._port.close()
            return
        with contextlib.suppress(OSError):
            os.close(self.master)

    def write(self, msg: Message) -> None:
        with self._lock, contextlib.suppress(OSError):
            os.write(self.master, self.enc.encode(msg))

    def set_modes(self) -> list[int]:
        return [x.mode for x in self.received if isinstance(x, m.SetMode)]

    def _answer(self, seq: int, msg: Message) -> None:
        self.received.append(msg)
        if self.on_frame is not None:
            self.on_frame(self, seq, msg)
        if isinstance(msg, m.Hello):
            self.write(self.info)
            self.write(m.Parameters(**{k: v for k, v in m.PARAMETER_DEFAULTS.items()}))
            self.write(m.Ack(command_id=msg.MSG_ID, command_seq=seq))
        elif isinstance(msg, m.SetMode):
            nack = self.refuse.get(msg.mode)
            if nack is not None:
                self.write(m.Nack(command_id=msg.MSG_ID, command_seq=seq, error=nack[0],
                                  detail=nack[1]))
            else:
                if msg.mode == m.Mode.IDLE:
                    self.fault_flags = 0
                self.mode = msg.mode
                self.write(m.Ack(command_id=msg.MSG_ID, command_seq=seq))
        elif isinstance(msg, m.SetParameters):
            self.write(m.Ack(command_id=msg.MSG_ID, command_seq=seq))

    def _run(self) -> None:
        os.set_blocking(self.master, False)
        next_t = time.monotonic()
        while not self._stop.is_set():
            try:
                data = os.read(self.master, 4096)
            except BlockingIOError:
                data = b""
            except OSError:
                data = b""
            for seq, msg in self.dec.feed(data):
                self._answer(seq, msg)
            now = time.monotonic()
            if self.period_s and now >= next_t:
                next_t = now + self.period_s
                self.board_time_us += int(self.period_s * 1e6)
                t = (self.telemetry_fn(self, self.board_time_us) if self.telemetry_fn
                     else telemetry(self.board_time_us, self.mode, self.fault_flags))
                self.write(t)
            self._stop.wait(0.001)
