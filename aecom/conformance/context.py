"""The run's context: session and mode helpers the checks share, and statistics helpers."""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass

from aecom.conformance.link import Link, Rx, describe
from aecom.conformance.spec import (
    DOCUMENTED_DEFAULTS,
    QUIET_WINDOW_S,
    REPLY_TIMEOUT_S,
    RESET_MAGIC,
    TELEMETRY_FRAME_BYTES,
    U32,
    Mode,
)
from protocol import messages as m
from protocol.base import Message


@dataclass
class Reply:
    rx: Rx | None
    before: list[Rx]
    seq: int
    sent_t: float
    timeout_s: float

    @property
    def ack(self) -> bool:
        return self.rx is not None and isinstance(self.rx.msg, m.Ack)

    def nack(self, error: int | None = None) -> m.Nack | None:
        if self.rx is not None and isinstance(self.rx.msg, m.Nack) and (
                error is None or self.rx.msg.error == error):
            return self.rx.msg
        return None

    def text(self) -> str:
        return describe(self.rx, self.timeout_s)

    @property
    def latency_ms(self) -> float:
        return (self.rx.t - self.sent_t) * 1e3 if self.rx is not None else math.nan


class Context:
    """What the checks share: the link, the board's identity and the timing scale."""

    def __init__(self, link: Link, scale: float = 1.0) -> None:
        self.link = link
        self.scale = scale
        self.board_info: m.BoardInfo | None = None
        self.parameters: m.Parameters | None = None
        self.session_open = False

    # timing
    def t(self, seconds: float) -> float:
        return seconds * self.scale

    @property
    def reply_timeout(self) -> float:
        return self.t(REPLY_TIMEOUT_S)

    @property
    def quiet_window(self) -> float:
        return self.t(QUIET_WINDOW_S)

    @property
    def tick_rate_hz(self) -> int:
        return self.board_info.tick_rate_hz if self.board_info is not None else 1000

    def telemetry_capacity_hz(self) -> float:
        """Telemetry frames per second the line carries at the configured baud (8N1)."""
        return self.link.baud / 10.0 / TELEMETRY_FRAME_BYTES

    # commands
    def command(self, msg: Message, *, check: bool = True,
                timeout: float | None = None) -> Reply:
        """Sends a command and waits for the ACK or NACK naming its frame."""
        link = self.link
        link.pending.clear()
        timeout = self.reply_timeout if timeout is None else timeout
        sent = time.monotonic()
        seq = link.send(msg, check=check)
        mid = msg.MSG_ID

        def is_reply(rx: Rx) -> bool:
            r = rx.msg
            return isinstance(r, m.Ack | m.Nack) and r.command_id == mid and \
                r.command_seq == seq

        rx, before = link.wait(is_reply, timeout)
        reply = Reply(rx, before, seq, sent, timeout)
        self._note(reply)
        return reply

    def _note(self, reply: Reply) -> None:
        for rx in [*reply.before, *([reply.rx] if reply.rx else [])]:
            if isinstance(rx.msg, m.Parameters):
                self.parameters = rx.msg
            elif isinstance(rx.msg, m.BoardInfo):
                self.board_info = rx.msg

    def telemetry_after(self, reply: Reply) -> Rx | None:
        """The first telemetry sent after the board answered (so it shows the command's
        effect); None without an answer."""
        if reply.rx is None:
            return None
        return self.link.wait_telemetry(self.reply_timeout, after=reply.rx.index + 1)

    def hello(self, major: int = m.PROTOCOL_VERSION_MAJOR, minor: int = m.PROTOCOL_VERSION_MINOR,
              schema: int = m.SCHEMA_HASH) -> Reply:
        reply = self.command(m.Hello(protocol_major=major, protocol_minor=minor,
                                     schema_hash=schema & U32))
        if reply.ack:
            self.session_open = True
        return reply

    def open_session(self, attempts: int = 3) -> bool:
        return any(self.hello().ack for _ in range(attempts))

    def set_mode(self, mode: int) -> Reply:
        return self.command(m.SetMode(mode=mode), check=False)

    def set_parameters(self, params: m.Parameters | m.SetParameters) -> Reply:
        reply = self.command(m.SetParameters(*params), check=False)
        if reply.ack:
            # PARAMETERS follows the ACK
            rx, _ = self.link.wait(lambda r: isinstance(r.msg, m.Parameters), self.reply_timeout)
            if rx is not None:
                assert isinstance(rx.msg, m.Parameters)
                self.parameters = rx.msg
        return reply

    def reset_board(self) -> tuple[Reply, Rx | None]:
        """RESET with the right magic; returns the reply and the BOARD_INFO that follows."""
        reply = self.command(m.Reset(magic=RESET_MAGIC))
        if not reply.ack:
            return reply, None
        self.session_open = False
        rx, _ = self.link.wait(lambda r: isinstance(r.msg, m.BoardInfo), self.t(2.0))
        if rx is not None:
            assert isinstance(rx.msg, m.BoardInfo)
            self.board_info = rx.msg
            self.parameters = None
        return reply, rx

    def close_session(self) -> tuple[bool, str]:
        """Makes sure no session is open (probing with SET_MODE IDLE, then RESET)."""
        probe = self.set_mode(int(Mode.IDLE))
        if probe.nack(m.Error.NO_SESSION):
            self.session_open = False
            return True, "no session was open"
        if not probe.ack:
            return False, f"SET_MODE IDLE probe: {probe.text()}"
        reply, info = self.reset_board()
        if not reply.ack:
            return False, f"RESET: {reply.text()}"
        if info is None:
            return False, "RESET ACKed but no BOARD_INFO followed"
        return True, "closed by RESET"

    def baseline(self, params: bool = True) -> str | None:
        """Session open, IDLE and (with `params`) the documented defaults in force, keepalive
        off. Returns what went wrong, or None."""
        self.link.keepalive_s = None
        if not self.open_session():
            return "HELLO not ACKed (see the handshake check)"
        reply = self.set_mode(int(Mode.IDLE))
        if not reply.ack:
            return f"SET_MODE IDLE: {reply.text()}"
        if params and self.parameters != DOCUMENTED_DEFAULTS:
            reply = self.set_parameters(DOCUMENTED_DEFAULTS)
            if not reply.ack:
                return f"SET_PARAMETERS (defaults): {reply.text()}"
        return None






def lsq_slope(xs: Sequence[float], ys: Sequence[float]) -> float:
    n = len(xs)
    mx = sum(xs) / n
    my = sum(ys) / n
    sxx = sum((x - mx) ** 2 for x in xs)
    sxy = sum((x - mx) * (y - my) for x, y in zip(xs, ys, strict=True))
    return sxy / sxx if sxx else math.nan


def unwrap_seq(seqs: Sequence[int]) -> list[int]:
    out = [0]
    for a, b in itertools.pairwise(seqs):
        out.append(out[-1] + ((b - a) & 0xFF))
    return out


def telemetry_of(frames: Sequence[Rx]) -> list[tuple[Rx, m.Telemetry]]:
    return [(rx, rx.msg) for rx in frames if isinstance(rx.msg, m.Telemetry)]


def expected_period_us(tick_rate_hz: int, rate_hz: int) -> float:
    """The spec: telemetry every ceil(tick / telemetry)-th tick."""
    divider = max(1, -(-tick_rate_hz // rate_hz))
    return divider * 1e6 / tick_rate_hz


def ms(seconds: float) -> str:
    return f"{seconds * 1e3:.1f} ms"



def status_of(rx: Rx) -> int:
    assert isinstance(rx.msg, m.Telemetry)
    return rx.msg.status_flags


def mode_of(rx: Rx) -> int:
    assert isinstance(rx.msg, m.Telemetry)
    return rx.msg.mode

