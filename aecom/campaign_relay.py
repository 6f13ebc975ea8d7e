"""A man in the middle on the serial line, for the campaign's safety rows: the daemon opens a
pty of ours, the emulated board's pty is on the other side, and whole frames are forwarded
both ways (decoded and re-encoded with their own sequence number: the same bytes), after a
rewrite hook per direction. It can also inject frames toward the board between the host's
frames (a PING flood at line rate) and counts what crosses.

A thread in the campaign's process (no asyncio: it must not wait for the daemon's loop).
Never imports `firmware_py` or `sim_board`.
"""

from __future__ import annotations

import contextlib
import os
import select
import threading
import time
import tty
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from protocol import messages as m
from protocol.base import Message
from protocol.framing import FrameEncoder, StreamDecoder, encode_frame

#: a hook: the message (and its sequence number) -> what to forward instead (None: drop it)
Rewrite = Callable[[int, Message], Message | None]


@dataclass
class RelayStats:
    """What crossed the relay, per direction."""

    up: Counter[str] = field(default_factory=Counter)
    """board -> host frames forwarded, by message name"""
    down: Counter[str] = field(default_factory=Counter)
    """host -> board frames forwarded, by message name"""
    injected: int = 0
    rewritten: int = 0
    #: board_time_us of every telemetry frame forwarded, with its wall time (monotonic)
    telemetry: list[tuple[float, int]] = field(default_factory=list)
    nacks: list[m.Nack] = field(default_factory=list)


class Relay:
    """`Relay(board_path)`; `.path` is the pty the daemon opens; `start()`, `stop()`."""

    def __init__(self, board_path: str | Path, *, rewrite_up: Rewrite | None = None,
                 rewrite_down: Rewrite | None = None) -> None:
        self.board_fd = os.open(str(board_path), os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        tty.setraw(self.board_fd)
        self.master, self._slave = os.openpty()
        tty.setraw(self._slave)
        tty.setraw(self.master)
        os.set_blocking(self.master, False)
        self.path = os.ttyname(self._slave)
        self.rewrite_up = rewrite_up
        self.rewrite_down = rewrite_down
        self.stats = RelayStats()
        self._up_dec, self._down_dec = StreamDecoder(), StreamDecoder()
        self._inject_enc = FrameEncoder()
        #: frames a second injected toward the board while set (with the message factory)
        self.flood: tuple[float, Callable[[int], Message]] | None = None
        self._flood_t0 = 0.0
        self._flooded = 0
        self._pending_up: list[bytes] = []
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._run, name="relay", daemon=True)

    def start(self) -> Relay:
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5)
        for fd in (self.board_fd, self.master, self._slave):
            with contextlib.suppress(OSError):
                os.close(fd)

    def inject_up(self, msg: Message) -> None:
        """Sends `msg` to the host as if the board had (an unsolicited frame)."""
        with self._lock:
            self._pending_up.append(encode_frame(msg, 0))

    def start_flood(self, per_s: float, make: Callable[[int], Message]) -> None:
        with self._lock:
            self.flood = (per_s, make)
            self._flood_t0 = time.monotonic()
            self._flooded = 0

    def stop_flood(self) -> None:
        with self._lock:
            self.flood = None

    def _write(self, fd: int, data: bytes) -> None:
        view = memoryview(data)
        deadline = time.monotonic() + 0.5
        while view and time.monotonic() < deadline:
            try:
                n = os.write(fd, view)
            except BlockingIOError:
                select.select([], [fd], [], 0.005)
                continue
            except OSError:
                return  # the other side went away: what is lost is lost
            view = view[n:]

    def _forward(self, data: bytes, up: bool) -> None:
        dec, hook = (self._up_dec, self.rewrite_up) if up else (self._down_dec,
                                                                 self.rewrite_down)
        s = self.stats
        out = bytearray()
        for seq, msg in dec.feed(data):
            new = hook(seq, msg) if hook is not None else msg
            if new is not msg:
                s.rewritten += 1
            if new is None:
                continue
            (s.up if up else s.down)[type(new).__name__] += 1
            if up and isinstance(new, m.Telemetry):
                s.telemetry.append((time.monotonic(), new.board_time_us))
            if up and isinstance(new, m.Nack):
                s.nacks.append(new)
            out += encode_frame(new, seq)
        if out:
            self._write(self.master if up else self.board_fd, bytes(out))

    def _run(self) -> None:
        while not self._stop.is_set():
            with self._lock:
                pending, self._pending_up = self._pending_up, []
                flood = self.flood
            for frame in pending:
                self._write(self.master, frame)
            if flood is not None:
                per_s, make = flood
                due = int((time.monotonic() - self._flood_t0) * per_s) - self._flooded
                if due > 0:
                    burst = b"".join(self._inject_enc.encode(make(self._flooded + k))
                                     for k in range(min(due, 256)))
                    self._flooded += min(due, 256)
                    self.stats.injected += min(due, 256)
                    self._write(self.board_fd, burst)
            try:
                ready, _, _ = select.select([self.board_fd, self.master], [], [], 0.001)
            except (OSError, ValueError):
                return
            for fd in ready:
                try:
                    data = os.read(fd, 65536)
                except (BlockingIOError, InterruptedError):
                    continue
                except OSError:  # EIO: the far side closed (the board died, the host left)
                    time.sleep(0.005)
                    continue
                if data:
                    self._forward(data, up=fd == self.board_fd)
