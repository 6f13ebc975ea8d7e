"""The serial link: pyserial (`serial.serial_for_url`, opened by the daemon's own
`host_daemon.transport.open_port`, so the same URLs and handlers work here: device paths,
/dev/pts/N, socket://, rfc2217://, mem://NAME), our frame counter, the decoder and every frame
received, time-stamped."""

from __future__ import annotations

import contextlib
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import serial

from aecom.conformance.spec import READ_SLICE_S, REOPEN_TIMEOUT_S, error_name
from host_daemon.api import TransportError
from host_daemon.api import open_port as open_transport_port
from protocol import messages as m
from protocol.base import Message
from protocol.framing import FrameEncoder, StreamDecoder


class LinkError(RuntimeError):
    """The serial port failed (and could not be reopened)."""


class PortError(RuntimeError):
    """The port cannot be opened or nothing on it speaks the protocol (exit 2)."""


@dataclass(frozen=True, slots=True)
class Rx:
    """One frame received from the board."""

    t: float            # host monotonic time when its bytes were read, s
    seq: int
    msg: Message
    rej_before: int     # decoder's rejected-frame count before the read that brought it
    rej_after: int      # ... and after
    index: int          # position in Link.frames


def describe(rx: Rx | None, timeout_s: float | None = None) -> str:
    """A reply in words: ACK, NACK NO_SESSION (detail 0), no reply in 0.30 s, ..."""
    if rx is None:
        return "no reply" + (f" within {timeout_s:.2f} s" if timeout_s is not None else "")
    msg = rx.msg
    if isinstance(msg, m.Ack):
        return "ACK"
    if isinstance(msg, m.Nack):
        return f"NACK {error_name(msg.error)} (detail {msg.detail})"
    return msg.NAME


class Link:
    """The port, our frame counter, the decoder and everything received, time-stamped."""

    def __init__(self, url: str, baud: int, *, scale: float = 1.0) -> None:
        self.url = url
        self.baud = baud
        self.scale = scale
        self.ser: Any = open_port(url, baud)
        self.enc = FrameEncoder()
        self.dec = StreamDecoder()
        #: every frame received, oldest first
        self.frames: list[Rx] = []
        #: non-telemetry frames not yet consumed by a wait
        self.pending: deque[Rx] = deque()
        self.last_telemetry: Rx | None = None
        #: send HEARTBEAT this often while waiting (None: never), to feed the watchdog
        self.keepalive_s: float | None = None
        self._last_keepalive = 0.0
        self.reopens = 0

    # -- output ---------------------------------------------------------------------------
    def send(self, msg: Message, *, check: bool = True) -> int:
        """Sends one frame with our next sequence number; returns that number."""
        seq = self.enc.next_seq()
        frame = self.enc.encode(msg, check=check)
        self.write(frame)
        return seq

    def write(self, data: bytes) -> None:
        try:
            self.ser.write(data)
            self.ser.flush()
        except (serial.SerialException, OSError) as e:
            self._reopen(e)
            self.ser.write(data)

    def next_seq(self) -> int:
        return self.enc.next_seq()

    # -- input ----------------------------------------------------------------------------
    def poll(self, timeout: float) -> int:
        """Reads what arrives within `timeout` (returns early with the first bytes); returns
        the number of frames decoded. Sends the keepalive heartbeat when it is due."""
        if self.keepalive_s is not None:
            now = time.monotonic()
            if now - self._last_keepalive >= self.keepalive_s:
                last = self.last_telemetry.seq if self.last_telemetry is not None else 0
                self.send(m.Heartbeat(telemetry_seq=last))
                self._last_keepalive = now
            timeout = min(timeout, max(0.0, self._last_keepalive + self.keepalive_s - now))
        deadline = time.monotonic() + timeout
        try:
            while True:  # reads of at most READ_SLICE_S each: the port's timeout stays put
                n = self.ser.in_waiting
                data = self.ser.read(n if n else 1)
                if data:
                    n = self.ser.in_waiting
                    if n:
                        data += self.ser.read(n)
                    break
                if time.monotonic() >= deadline:
                    return 0
        except (serial.SerialException, OSError) as e:
            self._reopen(e)
            return 0
        return self._ingest(bytes(data), time.monotonic())

    def _ingest(self, data: bytes, t: float) -> int:
        before = self.dec.stats.rejected
        out = self.dec.feed(data)
        after = self.dec.stats.rejected
        for seq, msg in out:
            rx = Rx(t, seq, msg, before, after, len(self.frames))
            self.frames.append(rx)
            if isinstance(msg, m.Telemetry):
                self.last_telemetry = rx
            else:
                self.pending.append(rx)
        return len(out)

    def _reopen(self, cause: Exception) -> None:
        """A board with native USB re-enumerates on reset: wait for its port to come back."""
        with contextlib.suppress(serial.SerialException, OSError):
            self.ser.close()
        deadline = time.monotonic() + REOPEN_TIMEOUT_S * self.scale
        while time.monotonic() < deadline:
            try:
                self.ser = open_port(self.url, self.baud)
                self.reopens += 1
                return
            except PortError:
                time.sleep(0.1)
        raise LinkError(f"{self.url}: {cause} (and it did not come back within "
                        f"{REOPEN_TIMEOUT_S * self.scale:.0f} s)") from cause

    def run_for(self, duration: float) -> None:
        """Receives for `duration` seconds."""
        deadline = time.monotonic() + duration
        while (left := deadline - time.monotonic()) > 0:
            self.poll(left)

    def wait(self, pred: Callable[[Rx], bool], timeout: float) -> tuple[Rx | None, list[Rx]]:
        """Consumes pending non-telemetry frames until one matches `pred` (or `timeout`);
        returns the match and the frames consumed before it, in order."""
        before: list[Rx] = []
        deadline = time.monotonic() + timeout
        while True:
            while self.pending:
                rx = self.pending.popleft()
                if pred(rx):
                    return rx, before
                before.append(rx)
            left = deadline - time.monotonic()
            if left <= 0:
                return None, before
            self.poll(left)

    def wait_telemetry(self, timeout: float, after: int | None = None,
                       pred: Callable[[m.Telemetry], bool] | None = None) -> Rx | None:
        """The first TELEMETRY frame received at index >= `after` (default: from now on)
        that satisfies `pred`."""
        start = len(self.frames) if after is None else after
        deadline = time.monotonic() + timeout
        i = start
        while True:
            while i < len(self.frames):
                rx = self.frames[i]
                i += 1
                if isinstance(rx.msg, m.Telemetry) and (pred is None or pred(rx.msg)):
                    return rx
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            self.poll(left)

    def since(self, mark: int) -> list[Rx]:
        return self.frames[mark:]

    def close(self) -> None:
        with contextlib.suppress(serial.SerialException, OSError):
            self.ser.close()


def open_port(url: str, baud: int) -> Any:
    """Opens `url` as the daemon does (`host_daemon.transport.open_port`: a device path
    exclusively, /dev/pts/N, socket://, rfc2217://, mem://NAME), with the blocking timeouts
    the checker reads and writes with."""
    try:
        ser = open_transport_port(url, baud, timeout_s=READ_SLICE_S, write_timeout_s=2.0)
    except TransportError as e:
        raise PortError(f"cannot open {e}") from e
    with contextlib.suppress(serial.SerialException, OSError):
        ser.reset_input_buffer()
    return ser
