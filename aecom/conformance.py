"""`aecom-conformance`: checks an AeCoM tendon board against the protocol spec over a serial port.

    aecom-conformance --port /dev/ttyACM0                 # a real board
    aecom-conformance --port /dev/pts/3 --json report.json
    aecom-conformance --port socket://127.0.0.1:5760 --only watchdog,reset --timeout-scale 3

It speaks `protocol/PROTOCOL.md` through `protocol.framing` and `protocol.messages` only, over
any port `serial.serial_for_url` opens, so a real STM32 board and the emulated one are checked
the same way (this module never imports the firmware or the simulator). Every check is a
function taking the run's `Context` and returning a `CheckResult`; each one brings the board
to a known state itself (session open, IDLE, documented default parameters) and leaves it
there, so any subset runs alone (`--only`). What each check measures, its tolerance and why:
`docs/conformance.md`.

Exit status: 0 when no check failed, 1 when one did, 2 on a usage or port error (including a
port on which no valid frame arrives).
"""

from __future__ import annotations

import argparse
import contextlib
import itertools
import json
import math
import random
import statistics
import sys
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any, Literal, TextIO

import serial

from protocol import argtypes
from protocol import messages as m
from protocol.base import Message
from protocol.framing import FrameEncoder, StreamDecoder, crc16, encode_frame

Status = Literal["PASS", "FAIL", "SKIP"]
U32 = 0xFFFF_FFFF
RESET_MAGIC = 0x52535421
TELEMETRY_FRAME_BYTES = m.Telemetry.PAYLOAD_SIZE + m.FRAME_OVERHEAD

#: the defaults after boot, from docs/firmware.md (raw catalogue units)
DOCUMENTED_DEFAULTS = m.Parameters(
    inner_gain=24576,            # 60 (rad/s)/(N*m) in Q4.12 of 10/4096
    torque_ceiling=3500,         # 0.35 N*m
    pretension_floor=200,        # 0.02 N*m
    velocity_limit=8000,         # 8 rad/s
    slew_limit=2000,             # 200 rad/s^2
    telemetry_rate_hz=250,
    watchdog_timeout_ms=100,
)



def defaults_with(**changes: int) -> m.SetParameters:
    """SET_PARAMETERS with the documented defaults but for `changes` (no range check)."""
    values = DOCUMENTED_DEFAULTS.to_dict()
    values.update(changes)
    return m.SetParameters(**values)


Mode = m.Mode
_ALL_MODES = tuple(int(x) for x in Mode)
_FREE = frozenset(int(x) for x in (Mode.IDLE, Mode.INIT, Mode.TORQUE, Mode.VELOCITY, Mode.HOLD,
                                   Mode.ESTOP))
#: the SET_MODE table of docs/firmware.md: current mode -> modes a SET_MODE may request
TRANSITIONS: dict[int, frozenset[int]] = {
    int(Mode.BOOT): frozenset({int(Mode.ESTOP)}),
    int(Mode.IDLE): _FREE,
    int(Mode.INIT): _FREE,
    int(Mode.TORQUE): _FREE,
    int(Mode.VELOCITY): _FREE,
    int(Mode.HOLD): _FREE,
    int(Mode.FAULT): frozenset({int(Mode.IDLE), int(Mode.ESTOP)}),
    int(Mode.ESTOP): frozenset({int(Mode.IDLE), int(Mode.ESTOP)}),
}
#: the modes a host can put the board in by SET_MODE alone (FAULT and BOOT are not requestable)
REACHABLE_MODES = (int(Mode.IDLE), int(Mode.INIT), int(Mode.TORQUE), int(Mode.VELOCITY),
                   int(Mode.HOLD), int(Mode.ESTOP))
WATCHDOG_MODES = frozenset({int(Mode.INIT), int(Mode.TORQUE), int(Mode.VELOCITY)})
PARAMETER_MODES = frozenset({int(Mode.IDLE), int(Mode.HOLD)})

# host-side timing (seconds of host wall time; all multiplied by --timeout-scale)
REPLY_TIMEOUT_S = 0.3
QUIET_WINDOW_S = 0.06
KEEPALIVE_PERIOD_S = 0.02
FIRST_FRAME_TIMEOUT_S = 1.5
REOPEN_TIMEOUT_S = 5.0
READ_SLICE_S = 0.002               # the port's read timeout: the longest a read blocks
# measurement windows (not scaled: they set the statistics, not a deadline)
RATE_WINDOW_S = 1.2
SEQUENCE_WINDOW_S = 1.0
# tolerances
RATE_TOLERANCE = 0.02              # relative: mean telemetry period, board stamps and host
MEDIAN_TOLERANCE = 0.01            # relative: the median board-time interval
BOARD_PERIOD_TOLERANCE_US = 1      # "exact" interval, reported: the 1 us timer quantum
WATCHDOG_TICKS_TOLERANCE = 2       # board time: fires within timeout + 2 tick periods
WATCHDOG_WALL_TOLERANCE_S = 0.15   # host wall time (times --timeout-scale): scheduler stalls


def mode_name(value: int) -> str:
    try:
        return Mode(value).name
    except ValueError:
        return f"mode {value}"


def error_name(value: int) -> str:
    try:
        return m.Error(value).name
    except ValueError:
        return f"error {value}"


class LinkError(RuntimeError):
    """The serial port failed (and could not be reopened)."""


class PortError(RuntimeError):
    """The port cannot be opened or nothing on it speaks the protocol (exit 2)."""


# ------------------------------------------------------------------------------------------
# the link
# ------------------------------------------------------------------------------------------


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
    """Opens `url` with pyserial (a device path, /dev/pts/N, socket://, rfc2217://)."""
    kwargs: dict[str, Any] = {"baudrate": baud, "timeout": READ_SLICE_S, "write_timeout": 2.0}
    if "://" not in url:
        kwargs["exclusive"] = True  # another host on the same port would garble the checks
    try:
        ser = serial.serial_for_url(url, **kwargs)
    except (serial.SerialException, OSError, ValueError) as e:
        raise PortError(f"cannot open {url}: {e}") from e
    with contextlib.suppress(serial.SerialException, OSError):
        ser.reset_input_buffer()
    return ser


# ------------------------------------------------------------------------------------------
# results
# ------------------------------------------------------------------------------------------


@dataclass
class Item:
    """One measured property inside a check."""

    what: str
    status: Status
    measured: str
    expected: str


@dataclass
class CheckResult:
    name: str
    status: Status
    measured: str
    expected: str
    duration_s: float = 0.0
    items: list[Item] = field(default_factory=list)
    data: dict[str, Any] = field(default_factory=dict)


class Recorder:
    """Collects a check's items; the check passes when no item failed."""

    def __init__(self, name: str, expected: str) -> None:
        self.name = name
        self.expected = expected
        self.items: list[Item] = []
        self.data: dict[str, Any] = {}

    def item(self, what: str, ok: bool | None, measured: str, expected: str) -> bool:
        """Records one item (ok None: skipped); returns ok (False when skipped)."""
        status: Status = "SKIP" if ok is None else ("PASS" if ok else "FAIL")
        self.items.append(Item(what, status, measured, expected))
        return bool(ok)

    def failed(self) -> list[Item]:
        return [i for i in self.items if i.status == "FAIL"]

    def result(self, measured: str) -> CheckResult:
        statuses = {i.status for i in self.items}
        status: Status = ("FAIL" if "FAIL" in statuses else
                          "PASS" if "PASS" in statuses else "SKIP")
        if status == "FAIL":
            bad = self.failed()
            measured = f"{len(bad)} of {len(self.items)} items failed, first: {bad[0].what}: " \
                       f"{bad[0].measured}; " + measured
        return CheckResult(self.name, status, measured, self.expected, items=self.items,
                           data=self.data)


# ------------------------------------------------------------------------------------------
# the context: session and mode helpers shared by the checks
# ------------------------------------------------------------------------------------------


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



# ------------------------------------------------------------------------------------------
# statistics helpers
# ------------------------------------------------------------------------------------------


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


# ------------------------------------------------------------------------------------------
# the checks
# ------------------------------------------------------------------------------------------


def check_ping(ctx: Context) -> CheckResult:
    r = Recorder("ping", "PONG with the PING's token, before and after a session")
    rng = random.Random(0x9146)
    closed, how = ctx.close_session()
    rtts: list[float] = []

    def pings(phase: str, n: int = 5) -> None:
        ok = 0
        times: list[int] = []
        wrong: list[str] = []
        for _ in range(n):
            token = rng.getrandbits(32)
            sent = time.monotonic()
            ctx.link.pending.clear()
            ctx.link.send(m.Ping(token=token))
            rx, _ = ctx.link.wait(lambda r: isinstance(r.msg, m.Pong), ctx.reply_timeout)
            if rx is None:
                wrong.append("no PONG")
                continue
            assert isinstance(rx.msg, m.Pong)
            if rx.msg.token != token:
                wrong.append(f"token 0x{rx.msg.token:08X} for 0x{token:08X}")
                continue
            ok += 1
            times.append(rx.msg.board_time_us)
            rtts.append(rx.t - sent)
        forward = all(0 < (b - a) & U32 < 0x8000_0000 for a, b in itertools.pairwise(times))
        r.item(f"PING {phase}", ok == n and forward,
               f"{ok}/{n} PONG with the token" + (f" ({'; '.join(wrong)})" if wrong else "")
               + ("" if forward else ", board_time_us not increasing"),
               f"{n}/{n} PONG with the token, board_time_us increasing")

    if closed:
        pings("without a session")
    else:
        r.item("PING without a session", None, f"could not close the session: {how}",
               "a board without a session")
    if ctx.open_session():
        pings("in a session")
    else:
        r.item("PING in a session", False, "HELLO not ACKed", "a session")
    ctx.set_mode(int(Mode.IDLE))
    if rtts:
        r.data["rtt_ms"] = {"mean": 1e3 * sum(rtts) / len(rtts), "max": 1e3 * max(rtts)}
        return r.result(f"{len(rtts)} PONG, round trip mean {ms(sum(rtts) / len(rtts))}, "
                        f"max {ms(max(rtts))}")
    return r.result("no PONG")


def check_handshake(ctx: Context) -> CheckResult:
    r = Recorder("handshake", "HELLO -> BOARD_INFO, PARAMETERS, ACK with our versions and "
                 "schema; mismatches NACKed, commands before HELLO NACK NO_SESSION")
    mine = (m.PROTOCOL_VERSION_MAJOR << 8) | m.PROTOCOL_VERSION_MINOR
    link = ctx.link

    # 1. a closed session refuses every command but HELLO and PING
    closed, how = ctx.close_session()
    if not closed:
        r.item("close the session", False, how, "SET_MODE NACK NO_SESSION, or RESET ACKed")
    else:
        floor = DOCUMENTED_DEFAULTS.pretension_floor
        commands: list[Message] = [
            m.SetMode(mode=int(Mode.IDLE)), m.SetParameters(*DOCUMENTED_DEFAULTS),
            m.Heartbeat(telemetry_seq=0), m.TorqueSetpoint(0, [floor] * 4),
            m.VelocityCommand(0, [0] * 4), m.Reset(magic=RESET_MAGIC)]
        for cmd in commands:
            reply = ctx.command(cmd)
            r.item(f"{cmd.NAME} before HELLO", reply.nack(m.Error.NO_SESSION) is not None,
                   reply.text(), "NACK NO_SESSION")
        tel = link.wait_telemetry(ctx.reply_timeout)
        r.item("SESSION_OPEN before HELLO",
               tel is not None and not _status(tel) & m.StatusFlag.SESSION_OPEN,
               "no telemetry" if tel is None else f"status 0x{_status(tel):04X}",
               "SESSION_OPEN clear")

    # 2. another major, 3. another schema hash: NACK then BOARD_INFO, session stays closed
    for label, major, schema, error in (
            ("HELLO with major + 1", m.PROTOCOL_VERSION_MAJOR + 1, m.SCHEMA_HASH,
             m.Error.VERSION_MISMATCH),
            ("HELLO with another schema hash", m.PROTOCOL_VERSION_MAJOR, m.SCHEMA_HASH ^ U32,
             m.Error.SCHEMA_MISMATCH)):
        link.pending.clear()
        reply = ctx.command(m.Hello(protocol_major=major & 0xFF,
                                    protocol_minor=m.PROTOCOL_VERSION_MINOR, schema_hash=schema))
        nack = reply.nack(error)
        info_rx, _ = link.wait(lambda x: isinstance(x.msg, m.BoardInfo), ctx.reply_timeout)
        detail_ok = nack is not None and info_rx is not None and \
            isinstance(info_rx.msg, m.BoardInfo) and \
            nack.detail == (info_rx.msg.protocol_major << 8 | info_rx.msg.protocol_minor)
        r.item(label, nack is not None and info_rx is not None and detail_ok,
               f"{reply.text()}, then " + ("BOARD_INFO" if info_rx else "no BOARD_INFO"),
               f"NACK {error.name} (detail = board major << 8 | minor = 0x{mine:04X}), "
               "then BOARD_INFO")
        if closed:
            probe = ctx.set_mode(int(Mode.IDLE))
            r.item(f"session after {label}", probe.nack(m.Error.NO_SESSION) is not None,
                   f"SET_MODE IDLE: {probe.text()}", "still closed: NACK NO_SESSION")

    # 4. the right HELLO
    reply = ctx.hello()
    kinds = [x.msg.NAME for x in reply.before] + ([reply.rx.msg.NAME] if reply.rx else [])
    r.item("HELLO answers", kinds == ["BOARD_INFO", "PARAMETERS", "ACK"], ", ".join(kinds) or
           reply.text(), "BOARD_INFO, PARAMETERS, ACK in that order")
    info = next((x.msg for x in reply.before if isinstance(x.msg, m.BoardInfo)), None)
    params = next((x.msg for x in reply.before if isinstance(x.msg, m.Parameters)), None)
    if info is not None:
        ours = (m.PROTOCOL_VERSION_MAJOR, m.PROTOCOL_VERSION_MINOR, m.SCHEMA_HASH)
        theirs = (info.protocol_major, info.protocol_minor, info.schema_hash)
        r.item("versions and schema hash", theirs == ours,
               f"{theirs[0]}.{theirs[1]} schema 0x{theirs[2]:08X}",
               f"{ours[0]}.{ours[1]} schema 0x{ours[2]:08X}")
        r.data["board_info"] = info.to_dict()
        if params is not None:
            same = (info.telemetry_rate_hz, info.watchdog_timeout_ms) == (
                params.telemetry_rate_hz, params.watchdog_timeout_ms)
            r.item("BOARD_INFO agrees with PARAMETERS", same,
                   f"{info.telemetry_rate_hz} Hz / {info.watchdog_timeout_ms} ms vs "
                   f"{params.telemetry_rate_hz} Hz / {params.watchdog_timeout_ms} ms",
                   "same telemetry rate and watchdog timeout")
    if reply.rx is not None and isinstance(reply.rx.msg, m.Ack):
        tel = link.wait_telemetry(ctx.reply_timeout)
        r.item("SESSION_OPEN after HELLO",
               tel is not None and bool(_status(tel) & m.StatusFlag.SESSION_OPEN),
               "no telemetry" if tel is None else f"status 0x{_status(tel):04X}",
               "SESSION_OPEN set")
        probe = ctx.set_mode(int(Mode.IDLE))
        r.item("command in the session", probe.ack, f"SET_MODE IDLE: {probe.text()}", "ACK")

        # 5. HELLO again in a session: same answers, mode unchanged
        if ctx.set_mode(int(Mode.HOLD)).ack:
            again = ctx.hello()
            kinds = [x.msg.NAME for x in again.before] + ([again.rx.msg.NAME]
                                                           if again.rx else [])
            tel = link.wait_telemetry(ctx.reply_timeout)
            mode = _mode(tel) if tel else None
            r.item("HELLO in an open session",
                   kinds == ["BOARD_INFO", "PARAMETERS", "ACK"] and mode == int(Mode.HOLD),
                   f"{', '.join(kinds) or again.text()}; mode then "
                   f"{mode_name(mode) if mode is not None else '?'}",
                   "BOARD_INFO, PARAMETERS, ACK; mode unchanged (HOLD)")
        ctx.set_mode(int(Mode.IDLE))
    ctx.open_session()
    return r.result(f"{sum(i.status == 'PASS' for i in r.items)}/{len(r.items)} items as the spec")


def _status(rx: Rx) -> int:
    assert isinstance(rx.msg, m.Telemetry)
    return rx.msg.status_flags


def _mode(rx: Rx) -> int:
    assert isinstance(rx.msg, m.Telemetry)
    return rx.msg.mode


def check_telemetry_rate(ctx: Context) -> CheckResult:
    r = Recorder("telemetry-rate", f"mean period within {RATE_TOLERANCE:.0%} by the board's "
                 f"stamps (median within {MEDIAN_TOLERANCE:.0%}) and by host arrival, at 250 "
                 "(default), 100 and 500 Hz")
    err = ctx.baseline()
    if err:
        r.item("baseline", False, err, "session, IDLE, default parameters")
        return r.result(err)
    tick = ctx.tick_rate_hz
    link = ctx.link
    summary: list[str] = []
    for rate in (DOCUMENTED_DEFAULTS.telemetry_rate_hz, 100, 500):
        label = f"{rate} Hz" + (" (default)" if rate == DOCUMENTED_DEFAULTS.telemetry_rate_hz
                                else "")
        if rate > 0.8 * ctx.telemetry_capacity_hz():
            r.item(label, None, f"the line carries {ctx.telemetry_capacity_hz():.0f} frames/s "
                   f"at {link.baud} baud", "a line with 25 % headroom")
            continue
        if rate != (ctx.parameters.telemetry_rate_hz if ctx.parameters else -1):
            reply = ctx.set_parameters(defaults_with(telemetry_rate_hz=rate))
            if not reply.ack:
                r.item(label, False, f"SET_PARAMETERS: {reply.text()}", "ACK")
                continue
        link.run_for(0.1)  # the new divider takes effect
        mark = len(link.frames)
        link.run_for(RATE_WINDOW_S)
        tel = telemetry_of(link.since(mark))
        if len(tel) < 10:
            r.item(label, False, f"{len(tel)} telemetry frames in {RATE_WINDOW_S} s",
                   f"about {rate * RATE_WINDOW_S:.0f}")
            continue
        period = expected_period_us(tick, rate)
        ks = unwrap_seq([rx.seq for rx, _ in tel])
        # the board's stamps: every telemetry interval (other frame types share the counter,
        # so only consecutive numbers make an interval)
        intervals: list[float] = []
        flagged = 0
        for (_a, ta), (_b, tb), ka, kb in zip(tel, tel[1:], ks, ks[1:], strict=False):
            if kb - ka != 1:
                continue
            intervals.append(float((tb.board_time_us - ta.board_time_us) & U32))
            if tb.missed_ticks != ta.missed_ticks or tb.status_flags & m.StatusFlag.MISSED_TICK:
                flagged += 1
        if not intervals:
            r.item(label, False, "no two consecutive telemetry frames", "a telemetry stream")
            continue
        span_us = (tel[-1][1].board_time_us - tel[0][1].board_time_us) & U32
        mean_board = span_us / (ks[-1] - ks[0])
        median = statistics.median(intervals)
        devs = sorted(abs(d - period) for d in intervals)
        p95 = devs[min(len(devs) - 1, int(0.95 * len(devs)))]
        exact = sum(d <= BOARD_PERIOD_TOLERANCE_US for d in devs)
        mean_err = mean_board / period - 1.0
        ok_board = abs(median - period) <= MEDIAN_TOLERANCE * period and \
            abs(mean_err) <= RATE_TOLERANCE
        r.item(f"{label}: board time", ok_board,
               f"mean {mean_board:.1f} us ({mean_err:+.2%}), median {median:.0f} us, "
               f"{exact}/{len(intervals)} exact to {BOARD_PERIOD_TOLERANCE_US} us, p95 "
               f"deviation {p95:.0f} us" + (f", {flagged} intervals with MISSED_TICK"
                                             if flagged else ""),
               f"{period:.0f} us: mean within {RATE_TOLERANCE:.0%}, median within "
               f"{MEDIAN_TOLERANCE:.0%}")
        # host arrival: least-squares period over the frame counter (robust to chunking and
        # to the jitter of single frames; the tails of a non-real-time host are not judged)
        times = [rx.t for rx, _ in tel]
        slope = lsq_slope([float(k) for k in ks], times)
        host_rate = 1.0 / slope if slope > 0 else math.nan
        nominal = 1e6 / period
        rel = host_rate / nominal - 1.0
        resid = [t - (times[0] + slope * (k - ks[0])) for t, k in zip(times, ks, strict=True)]
        mean_r = sum(resid) / len(resid)
        jitter = math.sqrt(sum((x - mean_r) ** 2 for x in resid) / len(resid))
        r.item(f"{label}: host arrival", abs(rel) <= RATE_TOLERANCE,
               f"{host_rate:.2f} Hz ({rel:+.2%}) from {len(tel)} frames, jitter rms "
               f"{ms(jitter)}", f"{nominal:.1f} Hz +-{RATE_TOLERANCE:.0%}")
        r.data[f"{rate}_hz"] = {"frames": len(tel), "expected_period_us": period,
                                "board_mean_period_us": mean_board,
                                "board_median_period_us": median,
                                "board_exact_intervals": exact,
                                "board_p95_deviation_us": p95, "intervals": len(intervals),
                                "missed_tick_intervals": flagged,
                                "host_rate_hz": host_rate, "host_rate_error": rel,
                                "host_jitter_rms_ms": jitter * 1e3}
        summary.append(f"{rate} Hz: board {mean_board:.0f} us, host {host_rate:.1f} Hz")
    ctx.set_parameters(DOCUMENTED_DEFAULTS)
    return r.result("; ".join(summary))


def _fast_rate(ctx: Context) -> int:
    """The telemetry rate for the sequence checks: 500 Hz, or what the line carries."""
    return max(1, min(500, int(0.6 * ctx.telemetry_capacity_hz())))


def _observe_fast(ctx: Context, r: Recorder) -> tuple[list[Rx], int, int] | None:
    """Telemetry at the fast rate for long enough to wrap the counter; returns the frames,
    the decoder's stats at the start and the rate; restores the defaults."""
    err = ctx.baseline()
    if err:
        r.item("baseline", False, err, "session, IDLE, default parameters")
        return None
    rate = _fast_rate(ctx)
    reply = ctx.set_parameters(defaults_with(telemetry_rate_hz=rate))
    if not reply.ack:
        r.item(f"SET_PARAMETERS {rate} Hz", False, reply.text(), "ACK")
        return None
    link = ctx.link
    link.run_for(0.05)
    mark = len(link.frames)
    rejected0 = link.dec.stats.rejected
    window = min(3.0, max(SEQUENCE_WINDOW_S, 300.0 / rate))
    link.run_for(window)
    frames = link.since(mark)
    ctx.set_parameters(DOCUMENTED_DEFAULTS)
    return frames, rejected0, rate


def check_sequence(ctx: Context) -> CheckResult:
    r = Recorder("sequence", "every board frame seq = previous + 1 mod 256 at rest on a clean "
                 "link (gaps only where the decoder rejected a frame or the board reports "
                 "TX_OVERFLOW); 255 -> 0")
    got = _observe_fast(ctx, r)
    if got is None:
        return r.result("no observation")
    frames, _, rate = got
    gaps: list[str] = []
    explained = 0
    wraps = 0
    for a, b in itertools.pairwise(frames):
        d = (b.seq - a.seq) & 0xFF
        if a.seq == 255 and b.seq == 0:
            wraps += 1
        if d == 1:
            continue
        overflow = isinstance(b.msg, m.Telemetry) and bool(
            b.msg.status_flags & m.StatusFlag.TX_OVERFLOW)
        if b.rej_after > a.rej_before or overflow:
            explained += 1
        else:
            gaps.append(f"{a.seq}->{b.seq}")
    r.item("consecutive", len(frames) > 10 and not gaps,
           f"{len(frames)} frames at {rate} Hz, {len(gaps)} unexplained gaps"
           + (f" ({', '.join(gaps[:6])}{', ...' if len(gaps) > 6 else ''})" if gaps else "")
           + (f", {explained} explained by rejected frames or TX_OVERFLOW" if explained else ""),
           "no gap, no repeat")
    r.item("wrap 255 -> 0", (wraps > 0) if len(frames) > 260 else None,
           f"{wraps} wraps seen", ">= 1 wrap from 255 to 0")
    r.data.update({"frames": len(frames), "rate_hz": rate, "unexplained_gaps": len(gaps),
                   "explained_gaps": explained, "wraps": wraps})
    return r.result(f"{len(frames)} frames, {len(gaps)} gaps, {wraps} wraps")


def check_integrity(ctx: Context) -> CheckResult:
    r = Recorder("integrity", "every byte from the board in valid frames (0 rejected frames, "
                 "0 stray bytes) with fields in their catalogue ranges, on a clean link")
    stats0 = dict(ctx.link.dec.stats.as_dict())
    got = _observe_fast(ctx, r)
    if got is None:
        return r.result("no observation")
    frames, _, rate = got
    # the decoder stats over the observation (bytes of the parameter changes included)
    stats1 = ctx.link.dec.stats.as_dict()
    delta = {k: stats1[k] - stats0[k] for k in ("bad_crc", "bad_length", "unknown_id",
                                                "oversize", "garbage_bytes")}
    bad = {k: v for k, v in delta.items() if v}
    r.item("frames valid", not bad,
           ", ".join(f"{k} {v}" for k, v in bad.items()) or
           f"{len(frames)} frames at {rate} Hz, none rejected",
           "no bad CRC, bad length, unknown id, oversize or stray byte")
    out_of_range = [f"{rx.msg.NAME}: {e}" for rx in frames
                    if (e := rx.msg.out_of_range()) is not None]
    r.item("fields in range", not out_of_range,
           f"{len(out_of_range)} out of range" + (f" ({out_of_range[0]})" if out_of_range
                                                   else ""), "every field in its range")
    r.data.update({"frames": len(frames), "rate_hz": rate, "decoder": delta})
    return r.result(f"{len(frames)} frames, " + (", ".join(f"{k} {v}" for k, v in bad.items())
                                                 or "0 rejected"))


def _malformed_cases() -> list[tuple[str, bytes, bool]]:
    """(name, bytes, whether the bytes hide a PING that must be answered with token 0xC0DE)."""
    rng = random.Random(0xA5A5)
    garbage = bytes(rng.choice((0xA5, rng.randrange(256))) for _ in range(96))
    hold = encode_frame(m.SetMode(mode=int(Mode.HOLD)), 200)
    params = encode_frame(m.SetParameters(*DOCUMENTED_DEFAULTS), 201)
    body = bytes((m.MAGIC, 4, 202, 0x30)) + b"\x00\x01\x02\x03"
    unknown = body + crc16(body).to_bytes(2, "little")
    body = bytes((m.MAGIC, 2, 203, m.SetMode.MSG_ID)) + bytes((int(Mode.HOLD), 0))
    bad_length = body + crc16(body).to_bytes(2, "little")
    body = bytes((m.MAGIC, 200, 204, m.SetMode.MSG_ID)) + bytes(200)
    oversize = body + crc16(body).to_bytes(2, "little")
    bad_crc = hold[:-2] + bytes((hold[-2] ^ 0x01, hold[-1]))
    ping = encode_frame(m.Ping(token=0xC0DE), 205)
    hidden = bytes((m.MAGIC, m.SetParameters.PAYLOAD_SIZE, 206, m.SetParameters.MSG_ID)) \
        + ping + bytes(6)
    return [
        ("random garbage", garbage, False),
        ("truncated SET_MODE", hold[:4], False),
        ("truncated SET_PARAMETERS", params[:11], False),
        ("unknown id 0x30", unknown, False),
        ("bad CRC (SET_MODE HOLD)", bad_crc, False),
        ("bad length (SET_MODE, 2 bytes)", bad_length, False),
        ("oversize length 200", oversize, False),
        ("stray magic before a PING", bytes((m.MAGIC,)) + ping, True),
        ("PING hidden in a false frame", hidden, True),
    ]


def check_malformed(ctx: Context) -> CheckResult:
    r = Recorder("malformed", "garbage, truncated, unknown-id, bad-CRC, bad-length and oversize "
                 "frames ignored (no reply, no mode change, telemetry goes on); a valid command "
                 "right after answered; a frame after a false start decoded")
    err = ctx.baseline(params=False)
    if err:
        r.item("baseline", False, err, "session, IDLE")
        return r.result(err)
    link = ctx.link
    latencies: list[float] = []
    idle = int(Mode.IDLE)
    for name, data, hides_ping in _malformed_cases():
        mark = len(link.frames)
        link.write(data)
        link.run_for(ctx.quiet_window)
        # the command right after; a truncated frame may hold it until the frame's claimed
        # length has arrived (spec, section 2), so a second one follows if the first waits
        first = ctx.set_mode(idle)
        second = ctx.set_mode(idle) if not first.ack else None
        if first.ack:
            latencies.append(first.latency_ms)
        else:
            link.run_for(ctx.quiet_window)
        probes = {first.seq} | ({second.seq} if second is not None else set())
        got = [x for x in link.since(mark) if not isinstance(x.msg, m.Telemetry)]
        acked = {x.msg.command_seq for x in got
                 if isinstance(x.msg, m.Ack) and x.msg.command_id == m.SetMode.MSG_ID}
        pong = any(isinstance(x.msg, m.Pong) and x.msg.token == 0xC0DE for x in got)
        replies = [x for x in got
                   if not (isinstance(x.msg, m.Ack) and x.msg.command_seq in probes)
                   and not (hides_ping and isinstance(x.msg, m.Pong))]
        answered = probes <= acked
        tel = link.wait_telemetry(ctx.reply_timeout, after=len(link.frames))
        mode_ok = tel is not None and _mode(tel) == idle
        ok = not replies and answered and mode_ok and (pong or not hides_ping)
        measured = ("no reply" if not replies else
                    "reply: " + ", ".join(describe(x) for x in replies))
        if hides_ping:
            measured += "; PING answered" if pong else "; PING not answered"
        measured += "; next SET_MODE " + ("ACKed" if first.seq in acked else "not ACKed")
        if second is not None:
            measured += ", a second one " + ("ACKed" if second.seq in acked else "not ACKed")
        if not mode_ok:
            measured += "; telemetry " + ("stopped" if tel is None else
                                          f"mode {mode_name(_mode(tel))}")
        r.item(name, ok, measured,
               ("PING inside answered; " if hides_ping else "no reply; ") +
               "next command ACKed; IDLE, telemetry on")
    # a board-to-host id is refused, not ignored
    reply = ctx.command(m.Pong(token=1, board_time_us=0))
    r.item("board-to-host id (PONG) sent to the board",
           reply.nack(m.Error.WRONG_DIRECTION) is not None, reply.text(),
           "NACK WRONG_DIRECTION")
    lat = f", next-command latency mean {sum(latencies) / len(latencies):.1f} ms" \
        if latencies else ""
    return r.result(f"{sum(i.status == 'PASS' for i in r.items)}/{len(r.items)} cases as the "
                    f"spec{lat}")


def check_out_of_range(ctx: Context) -> CheckResult:
    r = Recorder("out-of-range", "NACK OUT_OF_RANGE naming the field (state unchanged); torque "
                 "setpoints beyond the ceiling clamped (TORQUE_CLAMPED, no fault)")
    err = ctx.baseline()
    if err:
        r.item("baseline", False, err, "session, IDLE, default parameters")
        return r.result(err)
    d = DOCUMENTED_DEFAULTS
    names = m.SetParameters.FIELD_NAMES

    def params(**kw: int) -> m.SetParameters:
        values = d.to_dict()
        values["watchdog_timeout_ms"] = 200  # a visible change, were the board to apply it
        values.update(kw)
        return m.SetParameters(**values)

    cases: list[tuple[str, m.SetParameters, set[int]]] = [
        ("telemetry_rate_hz = 0", params(telemetry_rate_hz=0), {names.index("telemetry_rate_hz")}),
        ("telemetry_rate_hz = 1001", params(telemetry_rate_hz=1001),
         {names.index("telemetry_rate_hz")}),
        ("watchdog_timeout_ms = 1", params(watchdog_timeout_ms=1),
         {names.index("watchdog_timeout_ms")}),
        ("slew_limit = 0", params(slew_limit=0), {names.index("slew_limit")}),
        ("pretension_floor > torque_ceiling", params(pretension_floor=3000, torque_ceiling=2000),
         {names.index("pretension_floor"), names.index("torque_ceiling")}),
    ]
    for label, msg, fields in cases:
        reply = ctx.command(msg, check=False)
        nack = reply.nack(m.Error.OUT_OF_RANGE)
        r.item(f"SET_PARAMETERS {label}", nack is not None and nack.detail in fields,
               reply.text(), "NACK OUT_OF_RANGE (detail " +
               " or ".join(f"{i} = {names[i]}" for i in sorted(fields)) + ")")
    for mode in (9, 8, 255):
        reply = ctx.command(m.SetMode(mode=mode), check=False)
        nack = reply.nack(m.Error.OUT_OF_RANGE)
        r.item(f"SET_MODE {mode}", nack is not None and nack.detail == 0, reply.text(),
               "NACK OUT_OF_RANGE (detail 0 = mode)")
    # nothing of the refused commands was applied
    hello = ctx.hello()
    got = next((x.msg for x in hello.before if isinstance(x.msg, m.Parameters)), None)
    r.item("parameters after the NACKs", got == d, "none (no PARAMETERS)" if got is None else
           ("the defaults" if got == d else repr(got)), "unchanged (the defaults)")
    tel = ctx.link.wait_telemetry(ctx.reply_timeout)
    r.item("mode after the NACKs", tel is not None and _mode(tel) == int(Mode.IDLE),
           "no telemetry" if tel is None else mode_name(_mode(tel)), "IDLE")

    # torque beyond the ceiling: clamped, no fault
    link = ctx.link
    link.keepalive_s = None
    reply = ctx.set_mode(int(Mode.TORQUE))
    if not reply.ack:
        r.item("SET_MODE TORQUE", False, reply.text(), "ACK")
    else:
        fault_mark = len(link.frames)

        def hold(torques: list[int], duration: float) -> tuple[list[m.Telemetry], list[Rx]]:
            mark = len(link.frames)
            end = time.monotonic() + duration
            while time.monotonic() < end:
                last = link.last_telemetry.seq if link.last_telemetry else 0
                link.send(m.TorqueSetpoint(telemetry_seq=last, tendon_torque=torques))
                link.run_for(0.01)
            frames = link.since(mark)
            return [t for _, t in telemetry_of(frames)], [
                x for x in frames if isinstance(x.msg, m.Nack | m.FaultEvent)]

        inside = d.pretension_floor + 500
        tel_in, bad_in = hold([inside] * 4, 0.15)
        clamped_in = [bool(t.status_flags & m.StatusFlag.TORQUE_CLAMPED) for t in tel_in[-5:]]
        r.item("in-range setpoint", bool(tel_in) and not any(clamped_in) and not bad_in,
               f"TORQUE_CLAMPED in {sum(clamped_in)} of the last {len(clamped_in)} frames"
               + (f"; {', '.join(describe(x) for x in bad_in)}" if bad_in else ""),
               "TORQUE_CLAMPED clear, no NACK")
        tel_out, bad_out = hold([32767] * 4, 0.3)
        clamped = [bool(t.status_flags & m.StatusFlag.TORQUE_CLAMPED) for t in tel_out[2:]]
        modes = {t.mode for t in tel_out}
        faults = [x for x in link.since(fault_mark) if isinstance(x.msg, m.FaultEvent)]
        fault_flags = max((t.fault_flags for t in tel_out), default=0)
        peak = max((max(t.tendon_torque) for t in tel_out), default=0)
        ok = (bool(clamped) and all(clamped) and modes == {int(Mode.TORQUE)} and not faults
              and not fault_flags and not bad_out)
        r.item("setpoint 3.2767 N*m (beyond the ceiling)", ok,
               f"TORQUE_CLAMPED in {sum(clamped)}/{len(clamped)} frames, modes "
               f"{sorted(mode_name(x) for x in modes)}, {len(faults)} FAULT_EVENT, fault flags "
               f"0x{fault_flags:04X}, peak torque {peak * 1e-4:.3f} N*m"
               + (f"; {', '.join(describe(x) for x in bad_out)}" if bad_out else ""),
               f"TORQUE_CLAMPED in every frame, still TORQUE, no fault (ceiling "
               f"{d.torque_ceiling * 1e-4:.3f} N*m)")
        r.data["clamp_peak_torque_nm"] = peak * 1e-4
    ctx.set_mode(int(Mode.IDLE))
    if ctx.parameters != DOCUMENTED_DEFAULTS:
        ctx.set_parameters(DOCUMENTED_DEFAULTS)
    return r.result(f"{sum(i.status == 'PASS' for i in r.items)}/{len(r.items)} items as the spec")


def check_transitions(ctx: Context) -> CheckResult:
    r = Recorder("transitions", "every SET_MODE cell of the docs/firmware.md table from the "
                 "reachable modes: ACK (and the mode in telemetry) or NACK INVALID_TRANSITION "
                 "(detail = current mode); setpoints outside their mode NACK "
                 "NOT_ALLOWED_IN_MODE")
    err = ctx.baseline()
    if err:
        r.item("baseline", False, err, "session, IDLE, default parameters")
        return r.result(err)
    link = ctx.link
    link.keepalive_s = ctx.t(KEEPALIVE_PERIOD_S)  # moving modes: keep the watchdog fed
    cells_ok = cells = 0
    idle = int(Mode.IDLE)

    def reach(mode: int) -> str | None:
        back = ctx.set_mode(idle)
        if not back.ack:
            return f"SET_MODE IDLE: {back.text()}"
        if mode != idle:
            there = ctx.set_mode(mode)
            if not there.ack:
                return f"SET_MODE {mode_name(mode)} from IDLE: {there.text()}"
        return None

    for src in REACHABLE_MODES:
        for dst in _ALL_MODES:
            label = f"{mode_name(src)} -> {mode_name(dst)}"
            allowed = dst in TRANSITIONS[src]
            want = "ACK" if allowed else f"NACK INVALID_TRANSITION (detail {src})"
            problem = reach(src)
            cells += 1
            if problem:
                r.item(label, False, f"cannot reach {mode_name(src)}: {problem}", want)
                continue
            reply = ctx.set_mode(dst)
            if allowed:
                tel = ctx.telemetry_after(reply)
                ok = reply.ack and tel is not None and _mode(tel) == dst
                measured = reply.text() + ("" if not reply.ack else
                                           (", no telemetry" if tel is None else
                                            f", telemetry mode {mode_name(_mode(tel))}"))
                want += f", telemetry mode {mode_name(dst)}"
            else:
                nack = reply.nack(m.Error.INVALID_TRANSITION)
                ok = nack is not None and nack.detail == src
                measured = reply.text()
            cells_ok += ok
            r.item(label, ok, measured, want)

    # setpoints and parameters outside their modes
    floor = DOCUMENTED_DEFAULTS.pretension_floor
    for mode in REACHABLE_MODES:
        problem = reach(mode)
        if problem:
            r.item(f"commands in {mode_name(mode)}", False, problem, "reach the mode")
            continue
        for cmd, allowed_in in (
                (m.TorqueSetpoint(0, [floor] * 4), {int(Mode.TORQUE)}),
                (m.VelocityCommand(0, [0] * 4), {int(Mode.VELOCITY)}),
                (m.SetParameters(*DOCUMENTED_DEFAULTS), PARAMETER_MODES)):
            label = f"{cmd.NAME} in {mode_name(mode)}"
            if isinstance(cmd, m.SetParameters):
                reply = ctx.command(cmd)
                if mode in allowed_in:
                    r.item(label, reply.ack, reply.text(), "ACK")
                else:
                    nack = reply.nack(m.Error.NOT_ALLOWED_IN_MODE)
                    r.item(label, nack is not None and nack.detail == mode, reply.text(),
                           f"NACK NOT_ALLOWED_IN_MODE (detail {mode})")
                continue
            if mode in allowed_in:
                reply = ctx.command(cmd, timeout=ctx.quiet_window)
                r.item(label, reply.rx is None, "no reply" if reply.rx is None else
                       reply.text(), "accepted silently (setpoints are not ACKed)")
            else:
                reply = ctx.command(cmd)
                nack = reply.nack(m.Error.NOT_ALLOWED_IN_MODE)
                r.item(label, nack is not None and nack.detail == mode, reply.text(),
                       f"NACK NOT_ALLOWED_IN_MODE (detail {mode})")
    link.keepalive_s = None
    ctx.set_mode(idle)
    r.data["cells"] = cells
    r.data["cells_as_table"] = cells_ok
    others = [i for i in r.items if "->" not in i.what]
    return r.result(f"{cells_ok}/{cells} transition cells and "
                    f"{sum(i.status == 'PASS' for i in others)}/{len(others)} command/mode "
                    "cases as the table")


def check_watchdog(ctx: Context) -> CheckResult:
    tol_ticks = WATCHDOG_TICKS_TOLERANCE
    r = Recorder("watchdog", f"fed: no HOLD; quiet in TORQUE: FAULT_EVENT WATCHDOG and HOLD "
                 f"after timeout .. timeout + {tol_ticks} ticks of board time (host wall "
                 f"time within +{WATCHDOG_WALL_TOLERANCE_S * 1e3:.0f} ms x scale); stays "
                 "in HOLD; SET_MODE resumes")
    err = ctx.baseline()
    if err:
        r.item("baseline", False, err, "session, IDLE, default parameters")
        return r.result(err)
    link = ctx.link
    tick_us = 1e6 / ctx.tick_rate_hz
    summary: list[str] = []
    for timeout_ms, pings in ((DOCUMENTED_DEFAULTS.watchdog_timeout_ms, False), (50, True)):
        label = f"{timeout_ms} ms"
        if timeout_ms != DOCUMENTED_DEFAULTS.watchdog_timeout_ms:
            reply = ctx.set_parameters(defaults_with(watchdog_timeout_ms=timeout_ms))
            if not reply.ack:
                r.item(f"{label}: SET_PARAMETERS", False, reply.text(), "ACK")
                continue
        timeout_s = timeout_ms / 1000
        reply = ctx.set_mode(int(Mode.TORQUE))
        if not reply.ack:
            r.item(f"{label}: SET_MODE TORQUE", False, reply.text(), "ACK")
            continue
        # fed at timeout / 3 for three timeouts: no HOLD
        mark = len(link.frames)
        end = time.monotonic() + 3 * timeout_s
        while time.monotonic() < end:
            last = link.last_telemetry.seq if link.last_telemetry else 0
            link.send(m.Heartbeat(telemetry_seq=last))
            link.run_for(timeout_s / 3)
        last = link.last_telemetry.seq if link.last_telemetry else 0
        fed_seq = link.send(m.Heartbeat(telemetry_seq=last))
        fed_t = time.monotonic()
        fed = link.since(mark)
        early = [x for x in fed if isinstance(x.msg, m.FaultEvent)]
        modes = {t.mode for _, t in telemetry_of(fed)}
        r.item(f"{label}: fed by HEARTBEAT every timeout / 3", not early and
               modes == {int(Mode.TORQUE)},
               f"{len(early)} FAULT_EVENT, modes {sorted(mode_name(x) for x in modes)}",
               "no FAULT_EVENT, TORQUE throughout")
        if early:
            ctx.set_mode(int(Mode.IDLE))
            continue
        # quiet (or only PINGs, which do not feed the watchdog)
        mark = len(link.frames)
        deadline = fed_t + ctx.t(5 * timeout_s + 0.5)
        event: Rx | None = None
        next_ping = time.monotonic()
        pongs = 0
        while event is None and time.monotonic() < deadline:
            if pings and time.monotonic() >= next_ping:
                link.send(m.Ping(token=timeout_ms))
                next_ping += 0.01
            link.poll(0.005 if pings else deadline - time.monotonic())
            for x in link.since(mark):
                if isinstance(x.msg, m.FaultEvent) and x.msg.fault_code == m.FaultCode.WATCHDOG:
                    event = x
                    break
        quiet = "only PINGs every 10 ms" if pings else "nothing sent"
        if event is None:
            r.item(f"{label}: {quiet}", False,
                   f"no FAULT_EVENT WATCHDOG within {ms(deadline - fed_t)}",
                   f"FAULT_EVENT WATCHDOG after {timeout_ms} ms")
            ctx.set_mode(int(Mode.IDLE))
            continue
        assert isinstance(event.msg, m.FaultEvent)
        pongs = sum(isinstance(x.msg, m.Pong) for x in link.since(mark))
        # the board time of the last feed: a telemetry naming the heartbeat, minus its age
        feed = next((t for _, t in telemetry_of(link.since(mark))
                     if t.last_command_seq == fed_seq and t.last_command_age_us < 65535), None)
        wall = event.t - fed_t
        ev = event.msg
        ok_event = ev.mode_before == int(Mode.TORQUE) and ev.mode_after == int(Mode.HOLD)
        # HOLD with WATCHDOG_EXPIRED, kept for two timeouts (observed first: its telemetry
        # also tells whether the board missed ticks meanwhile)
        link.run_for(2 * timeout_s)
        after = [t for _, t in telemetry_of(link.since(event.index + 1))]
        missed = (after[0].missed_ticks - feed.missed_ticks) & 0xFFFF \
            if after and feed is not None else 0
        hi_ms = timeout_ms + (tol_ticks + missed) * tick_us / 1e3
        if feed is not None:
            fed_board = (feed.board_time_us - feed.last_command_age_us) & U32
            board = ((ev.board_time_us - fed_board) & U32) * 1e-6
            ok_board = timeout_s <= board <= hi_ms / 1e3 + 1e-9
            board_text = f"board {ms(board)}"
        else:
            board, ok_board, board_text = math.nan, False, "board time unknown (no telemetry " \
                "named the last HEARTBEAT)"
        ok_wall = timeout_s - 0.002 <= wall <= timeout_s + ctx.t(WATCHDOG_WALL_TOLERANCE_S)
        r.item(f"{label}: {quiet}", ok_event and ok_board and ok_wall,
               f"FAULT_EVENT WATCHDOG {mode_name(ev.mode_before)} -> {mode_name(ev.mode_after)}"
               f" after {board_text}, host {ms(wall)}" + (f", {pongs} PONG" if pings else "")
               + (f", {missed} missed ticks" if missed else ""),
               f"TORQUE -> HOLD after {timeout_ms} .. {hi_ms:g} ms of board time"
               + (f" ({tol_ticks} ticks + {missed} missed)" if missed else
                  f" ({tol_ticks} ticks)")
               + f", {timeout_ms - 2} .. "
               f"{timeout_ms + ctx.t(WATCHDOG_WALL_TOLERANCE_S) * 1e3:.0f} ms host")
        if pings:
            r.item(f"{label}: PONG while the watchdog ran", pongs > 0, f"{pongs} PONG",
                   "PINGs answered (and not feeding)")
        modes = {t.mode for t in after}
        expired = all(t.status_flags & m.StatusFlag.WATCHDOG_EXPIRED for t in after)
        r.item(f"{label}: after the event", bool(after) and modes == {int(Mode.HOLD)} and
               expired, f"modes {sorted(mode_name(x) for x in modes)}, WATCHDOG_EXPIRED "
               + ("set" if expired else "not always set") + f" over {len(after)} frames",
               "HOLD with WATCHDOG_EXPIRED in every frame (never leaves by itself)")
        # resume
        reply = ctx.set_mode(int(Mode.TORQUE))
        tel = ctx.telemetry_after(reply)
        ok = reply.ack and tel is not None and _mode(tel) == int(Mode.TORQUE) and not (
            _status(tel) & m.StatusFlag.WATCHDOG_EXPIRED)
        r.item(f"{label}: resume by SET_MODE TORQUE", ok, reply.text() + (
            "" if tel is None else f", telemetry {mode_name(_mode(tel))}, WATCHDOG_EXPIRED "
            + ("set" if _status(tel) & m.StatusFlag.WATCHDOG_EXPIRED else "clear")),
            "ACK, TORQUE, WATCHDOG_EXPIRED clear")
        ctx.set_mode(int(Mode.IDLE))
        r.data[f"{timeout_ms}_ms"] = {"board_s": board, "wall_s": wall, "pongs": pongs}
        summary.append(f"{timeout_ms} ms: board {ms(board)}, host {ms(wall)}")
    ctx.set_mode(int(Mode.IDLE))
    if ctx.parameters != DOCUMENTED_DEFAULTS:
        ctx.set_parameters(DOCUMENTED_DEFAULTS)
    return r.result("; ".join(summary) or "no measurement")


def check_reset(ctx: Context) -> CheckResult:
    r = Recorder("reset", "wrong magic NACK BAD_MAGIC; right magic ACK then BOARD_INFO "
                 "(reset_cause COMMAND, seq 0, counter going on from 0), documented default "
                 "parameters, session closed")
    err = ctx.baseline()
    if err:
        r.item("baseline", False, err, "session, IDLE, default parameters")
        return r.result(err)
    link = ctx.link
    changed = defaults_with(telemetry_rate_hz=100, watchdog_timeout_ms=200)
    reply = ctx.set_parameters(changed)
    r.item("SET_PARAMETERS 100 Hz / 200 ms (to see them revert)", reply.ack, reply.text(), "ACK")

    mark = len(link.frames)
    reply = ctx.command(m.Reset(magic=0xDEADBEEF))
    nack = reply.nack(m.Error.BAD_MAGIC)
    link.run_for(ctx.quiet_window)
    rebooted = [x for x in link.since(mark) if isinstance(x.msg, m.BoardInfo)]
    r.item("RESET magic 0xDEADBEEF", nack is not None and not rebooted,
           reply.text() + (", then BOARD_INFO (it reset)" if rebooted else ""),
           "NACK BAD_MAGIC, no reset")

    mark = len(link.frames)
    reply = ctx.command(m.Reset(magic=RESET_MAGIC))
    ack_ok = reply.ack
    info_rx, _ = link.wait(lambda x: isinstance(x.msg, m.BoardInfo), ctx.t(2.0))
    ctx.session_open = False
    if not ack_ok or info_rx is None:
        r.item("RESET magic 0x52535421", False, reply.text() +
               (", no BOARD_INFO" if info_rx is None else ""), "ACK, then BOARD_INFO")
        ctx.open_session()
        return r.result("no reset")
    info = info_rx.msg
    assert isinstance(info, m.BoardInfo) and reply.rx is not None
    r.item("RESET magic 0x52535421", True,
           f"ACK, BOARD_INFO {ms(info_rx.t - reply.rx.t)} later", "ACK, then BOARD_INFO")
    r.item("reset_cause", info.reset_cause == m.ResetCause.COMMAND,
           _enum_name(m.ResetCause, info.reset_cause), "COMMAND")
    r.item("sequence restarts", info_rx.seq == 0, f"BOARD_INFO seq {info_rx.seq}", "seq 0")
    link.run_for(0.05)
    i = info_rx.index
    after = link.frames[i:i + 6]
    seqs = [x.seq for x in after]
    r.item("counter after the reset", seqs == list(range(info_rx.seq, info_rx.seq + len(seqs)))
           and len(seqs) > 1, " ".join(map(str, seqs)), "0 1 2 ...")
    r.item("BOARD_INFO defaults", (info.telemetry_rate_hz, info.watchdog_timeout_ms) == (
        DOCUMENTED_DEFAULTS.telemetry_rate_hz, DOCUMENTED_DEFAULTS.watchdog_timeout_ms),
        f"{info.telemetry_rate_hz} Hz, {info.watchdog_timeout_ms} ms",
        f"{DOCUMENTED_DEFAULTS.telemetry_rate_hz} Hz, {DOCUMENTED_DEFAULTS.watchdog_timeout_ms}"
        " ms")
    tel = link.wait_telemetry(ctx.reply_timeout, after=i)
    r.item("telemetry after the reset", tel is not None and _mode(tel) == int(Mode.IDLE)
           and not _status(tel) & m.StatusFlag.SESSION_OPEN,
           "none" if tel is None else f"mode {mode_name(_mode(tel))}, SESSION_OPEN "
           + ("set" if _status(tel) & m.StatusFlag.SESSION_OPEN else "clear"),
           "IDLE, SESSION_OPEN clear")
    probe = ctx.set_mode(int(Mode.IDLE))
    r.item("session after the reset", probe.nack(m.Error.NO_SESSION) is not None,
           f"SET_MODE IDLE: {probe.text()}", "closed: NACK NO_SESSION")
    hello = ctx.hello()
    got = next((x.msg for x in hello.before if isinstance(x.msg, m.Parameters)), None)
    r.item("parameters after the reset", got == DOCUMENTED_DEFAULTS,
           "no PARAMETERS" if got is None else ("the documented defaults"
                                                 if got == DOCUMENTED_DEFAULTS else repr(got)),
           "the documented defaults (docs/firmware.md)")
    ctx.set_mode(int(Mode.IDLE))
    return r.result(f"reset in {ms(info_rx.t - reply.rx.t)}, "
                    f"{sum(i.status == 'PASS' for i in r.items)}/{len(r.items)} items as the spec")


def _enum_name(enum: type[m.ResetCause], value: int) -> str:
    try:
        return enum(value).name
    except ValueError:
        return str(value)


CHECKS: dict[str, Callable[[Context], CheckResult]] = {
    "ping": check_ping,
    "handshake": check_handshake,
    "telemetry-rate": check_telemetry_rate,
    "sequence": check_sequence,
    "integrity": check_integrity,
    "malformed": check_malformed,
    "out-of-range": check_out_of_range,
    "transitions": check_transitions,
    "watchdog": check_watchdog,
    "reset": check_reset,
}


# ------------------------------------------------------------------------------------------
# running and reporting
# ------------------------------------------------------------------------------------------


def run_check(ctx: Context, name: str) -> CheckResult:
    """Runs one check; a link failure or a bug in the check is its FAIL, not a crash."""
    start = time.monotonic()
    try:
        result = CHECKS[name](ctx)
    except LinkError:
        raise
    except Exception as e:
        result = CheckResult(name, "FAIL", f"{type(e).__name__}: {e}", "the check to complete")
    result.duration_s = time.monotonic() - start
    # leave the board in IDLE for the next check
    ctx.link.keepalive_s = None
    if ctx.session_open:
        ctx.set_mode(int(Mode.IDLE))
    return result


def preflight(ctx: Context) -> None:
    """A valid frame must arrive (telemetry flows without a host), then HELLO for the board's
    identity. Raises PortError when nothing on the port speaks the protocol."""
    link = ctx.link
    deadline = time.monotonic() + ctx.t(FIRST_FRAME_TIMEOUT_S)
    while not link.frames and time.monotonic() < deadline:
        link.poll(deadline - time.monotonic())
    if not link.frames:
        raise PortError(
            f"no valid frame from {link.url} within {ctx.t(FIRST_FRAME_TIMEOUT_S):.1f} s "
            f"({link.dec.stats.bytes_in} bytes received): is an AeCoM board on this port, "
            "at this baud rate, and powered? (an emulated board must run in real time, "
            "not --clock lockstep or fast)")
    lockstep = [rx for rx in link.frames if isinstance(rx.msg, m.Telemetry)
                and rx.msg.status_flags & m.StatusFlag.LOCKSTEP]
    if lockstep:
        raise PortError(f"the board on {link.url} runs in lockstep (status LOCKSTEP): its clock "
                        "waits for the host, so nothing can be timed; run it in real time "
                        "(aecom-board --clock realtime)")
    ctx.hello()
    if ctx.board_info is None:
        rx, _ = link.wait(lambda x: isinstance(x.msg, m.BoardInfo), ctx.reply_timeout)
        if rx is not None and isinstance(rx.msg, m.BoardInfo):
            ctx.board_info = rx.msg


def board_summary(info: m.BoardInfo | None) -> str:
    if info is None:
        return "board did not identify itself (no BOARD_INFO)"
    fw = info.firmware_version
    return (f"board 0x{info.board_id:08X}, firmware {fw >> 16 & 0xFF}.{fw >> 8 & 0xFF}."
            f"{fw & 0xFF}, protocol {info.protocol_major}.{info.protocol_minor}, schema "
            f"0x{info.schema_hash:08X}, tick {info.tick_rate_hz} Hz, capabilities "
            f"0x{info.capabilities:X}")


def print_report(results: list[CheckResult], out: TextIO, verbose: bool) -> None:
    width = max(len(name) for name in CHECKS)
    for res in results:
        print(f"{res.status} {res.name:<{width}} {res.duration_s:5.2f} s  measured: "
              f"{res.measured} | expected: {res.expected}", file=out)
        for item in res.items:
            if verbose or item.status == "FAIL":
                print(f"    {item.status} {item.what}: {item.measured} | expected: "
                      f"{item.expected}", file=out)


def build_parser() -> argparse.ArgumentParser:
    ap = argtypes.ArgumentParser(
        prog="aecom-conformance", description=__doc__.split("\n\n")[0],
        epilog="checks, in order: " + ", ".join(CHECKS) + ". Details: docs/conformance.md")
    ap.add_argument("--port", required=True, metavar="URL", type=argtypes.port_url,
                    help="serial port or pyserial URL: /dev/ttyACM0, /dev/pts/N, socket://H:P")
    ap.add_argument("--baud", type=argtypes.int_range(1, 10_000_000), default=921600,
                    help="baud rate (default 921600; ignored by USB CDC ports, "
                    "used to size the telemetry rates tried)")
    ap.add_argument("--json", metavar="FILE|-", type=argtypes.new_file_or_dash,
                    help="write the JSON report here (- = stdout; "
                    "the text report then goes to stderr)")
    ap.add_argument("--only", metavar="CHECK,...", type=argtypes.comma_list(CHECKS, "check"),
                    help="run only these checks")
    ap.add_argument("--timeout-scale", type=argtypes.finite_float(0, 100, lo_open=True),
                    default=1.0, metavar="X",
                    help="multiply every host-side timeout and wall-time tolerance (slow links, "
                    "loaded hosts); default 1")
    ap.add_argument("-v", "--verbose", action="store_true", help="print every item")
    return ap


def main(argv: list[str] | None = None) -> int:
    ap = build_parser()
    args = ap.parse_args(argv)
    if args.baud <= 0:
        ap.error("--baud must be > 0")
    if not args.timeout_scale > 0:
        ap.error("--timeout-scale must be > 0")
    names = list(CHECKS)
    if args.only:
        names = [n.strip() for n in args.only.split(",") if n.strip()]
        unknown = [n for n in names if n not in CHECKS]
        if unknown or not names:
            ap.error(f"--only: unknown check(s) {', '.join(unknown) or '(none given)'}; "
                     f"known: {', '.join(CHECKS)}")
        names = [n for n in CHECKS if n in names]  # the documented order
    text_out = sys.stderr if args.json == "-" else sys.stdout
    started = time.time()
    t0 = time.monotonic()
    try:
        link = Link(args.port, args.baud, scale=args.timeout_scale)
    except PortError as e:
        print(f"aecom-conformance: {e}", file=sys.stderr)
        return 2
    ctx = Context(link, args.timeout_scale)
    results: list[CheckResult] = []
    link_error: str | None = None
    try:
        preflight(ctx)
        print(f"aecom-conformance: {args.port} at {args.baud} baud; "
              f"{board_summary(ctx.board_info)}", file=text_out, flush=True)
        for name in names:
            res = run_check(ctx, name)
            results.append(res)
            print_report([res], text_out, args.verbose)
            text_out.flush()
    except PortError as e:
        print(f"aecom-conformance: {e}", file=sys.stderr)
        link.close()
        return 2
    except LinkError as e:
        link_error = str(e)
        print(f"aecom-conformance: link lost: {e}", file=sys.stderr)
    except KeyboardInterrupt:
        link_error = "interrupted"
        print("aecom-conformance: interrupted; leaving the board in IDLE", file=sys.stderr)
        with contextlib.suppress(Exception):
            link.keepalive_s = None
            ctx.set_mode(int(Mode.IDLE))
    finally:
        link.close()
    counts = {s: sum(r.status == s for r in results) for s in ("PASS", "FAIL", "SKIP")}
    failed = counts["FAIL"] > 0 or link_error is not None
    code = 1 if failed else 0
    print(f"{len(results)} checks: {counts['PASS']} PASS, {counts['FAIL']} FAIL, "
          f"{counts['SKIP']} SKIP in {time.monotonic() - t0:.1f} s"
          + (f"; link lost: {link_error}" if link_error else ""), file=text_out)
    if args.json:
        report = {
            "tool": "aecom-conformance",
            "port": args.port, "baud": args.baud, "timeout_scale": args.timeout_scale,
            "started_unix_s": started, "duration_s": time.monotonic() - t0,
            "protocol": {"major": m.PROTOCOL_VERSION_MAJOR, "minor": m.PROTOCOL_VERSION_MINOR,
                         "schema_hash": m.SCHEMA_HASH},
            "board_info": ctx.board_info.to_dict() if ctx.board_info else None,
            "checks": [asdict(r) for r in results],
            "summary": {"pass": counts["PASS"], "fail": counts["FAIL"],
                        "skip": counts["SKIP"], "link_error": link_error},
            "exit_code": code,
        }
        text = json.dumps(_finite(report), indent=2, default=_json_default) + "\n"
        if args.json == "-":
            sys.stdout.write(text)
        else:
            try:
                with open(args.json, "w") as f:
                    f.write(text)
            except OSError as e:
                print(f"aecom-conformance: cannot write {args.json}: {e}", file=sys.stderr)
                return 2
    return code


def _json_default(obj: object) -> object:
    return str(obj)


def _finite(obj: Any) -> Any:
    """The report with NaN and infinities as null (JSON has neither)."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_finite(v) for v in obj]
    return obj


if __name__ == "__main__":
    raise SystemExit(main())
