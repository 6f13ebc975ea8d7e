"""A small scripted host (not the daemon): handshake, mode, torque setpoints, over pyserial."""

from __future__ import annotations

import time

import serial

from protocol import messages as m
from protocol.base import Message
from protocol.framing import FrameEncoder, StreamDecoder
from protocol.handshake import own_hello


class ScriptedHost:
    def __init__(self, url: str, baud: int = 921600) -> None:
        self.port = serial.serial_for_url(url, baudrate=baud, timeout=0.02)
        self.enc = FrameEncoder()
        self.dec = StreamDecoder()
        self.last_telemetry: m.Telemetry | None = None
        self.last_telemetry_seq = 0
        self.telemetry_count = 0
        self.inbox: list[Message] = []

    def send(self, msg: Message) -> None:
        self.port.write(self.enc.encode(msg))

    def poll(self) -> list[Message]:
        out: list[Message] = []
        data = self.port.read(4096)
        for seq, msg in self.dec.feed(data):
            if isinstance(msg, m.Telemetry):
                self.last_telemetry = msg
                self.last_telemetry_seq = seq
                self.telemetry_count += 1
            out.append(msg)
        self.inbox += [x for x in out if not isinstance(x, m.Telemetry)]
        return out

    def wait_for(self, kind: type[Message], timeout_s: float = 5.0) -> Message:
        end = time.monotonic() + timeout_s
        while True:
            for i, msg in enumerate(self.inbox):
                if isinstance(msg, kind):
                    del self.inbox[:i + 1]
                    return msg
            if time.monotonic() >= end:
                break
            before = self.telemetry_count
            self.poll()
            if kind is m.Telemetry and self.telemetry_count != before:
                assert self.last_telemetry is not None
                return self.last_telemetry
        raise TimeoutError(f"no {kind.__name__} within {timeout_s} s")

    def handshake(self) -> m.BoardInfo:
        self.send(own_hello())
        info = self.wait_for(m.BoardInfo)
        assert isinstance(info, m.BoardInfo)
        self.wait_for(m.Ack)
        return info

    def hold_torques(self, torques: list[int], seconds: float) -> None:
        """Answers every telemetry frame with the same torque setpoint for `seconds`."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            answered = self.telemetry_count
            self.poll()
            if self.telemetry_count != answered:
                self.send(m.TorqueSetpoint(telemetry_seq=self.last_telemetry_seq,
                                           tendon_torque=torques))

    def close(self) -> None:
        self.port.close()
