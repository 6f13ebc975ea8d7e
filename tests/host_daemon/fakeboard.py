"""A scriptable fake board on a pty pair (a thread in the test process): answers HELLO with
BOARD_INFO, PARAMETERS and ACK, ACKs or NACKs SET_MODE as told, streams telemetry with the mode
and flags it is given, and records every frame the host writes, in order."""

from __future__ import annotations

import contextlib
import os
import threading
import time
import tty
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from protocol import messages as m
from protocol.base import Message
from protocol.framing import FrameEncoder, StreamDecoder

ONE_G = 8192  # accelerometer counts


def telemetry(board_time_us: int, mode: int = m.Mode.IDLE, fault_flags: int = 0,
              status_flags: int = int(m.StatusFlag.SESSION_OPEN),
              ee_accel: tuple[int, int, int] = (0, 0, -ONE_G),
              ee_gyro: tuple[int, int, int] = (0, 0, 0)) -> m.Telemetry:
    return m.Telemetry(
        board_time_us=board_time_us & 0xFFFF_FFFF, tendon_torque=[300] * 4,
        motor_position=[0] * 4, motor_velocity=[0] * 4, ee_accel=list(ee_accel),
        ee_gyro=list(ee_gyro), base_accel=[0, 0, -ONE_G], base_gyro=[0, 0, 0], mode=mode,
        status_flags=status_flags, fault_flags=fault_flags, last_command_seq=0,
        last_command_age_us=0, round_trip_us=0, tick_duration_us=0, missed_ticks=0)


def board_info(board_id: int = 0x1234, schema_hash: int = m.SCHEMA_HASH,
               major: int = m.PROTOCOL_VERSION_MAJOR) -> m.BoardInfo:
    return m.BoardInfo(protocol_major=major, protocol_minor=m.PROTOCOL_VERSION_MINOR,
                       schema_hash=schema_hash, firmware_version=0x010000, board_id=board_id,
                       capabilities=0, tick_rate_hz=1000, telemetry_rate_hz=250,
                       watchdog_timeout_ms=100, reset_cause=0)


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

    def __post_init__(self) -> None:
        self.master, slave = os.openpty()
        tty.setraw(slave)
        self.path = os.ttyname(slave)
        os.close(slave)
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
