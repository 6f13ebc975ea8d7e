"""`aecom-dump`: the wire sniffer. Decodes the AeCoM serial protocol, live or from a capture.

    aecom-dump --port /dev/ttyUSB0 --link /tmp/aecom-tap   # tap: the daemon opens /tmp/aecom-tap
    aecom-daemon --port /tmp/aecom-tap --init               # (in another terminal)
    aecom-dump capture.bin                                  # a byte capture (one direction each)
    aecom-dump --spy wire.txt                               # pyserial's spy:// hex dump
    aecom-dump --json --only TELEMETRY capture.bin | jq .fields.tendon_torque

Tap (--port): opens the board's port (a device, /dev/pts/N or any pyserial URL), makes a new
pty for the host and prints its path first (--link PATH: a symlink to it as well), forwards
every byte both ways unchanged and decodes both directions with `protocol.framing`'s
StreamDecoder. A second reader on the board's own port would steal bytes from the daemon; a
tap sees them all. Ctrl-C (or --duration-s) ends it.

Capture (FILE...): the bytes one side sent, e.g. what `socat -r FILE` writes per direction;
each file is decoded by a decoder of its own, frames labelled by their catalogue direction.
--spy FILE: the hex dump of pyserial's spy:// (`aecom-daemon --port
'spy:///dev/ttyUSB0?file=wire.txt'`), both directions, with its times.

One line per frame: time (s since the tap started; the byte offset for a capture), direction
(B>H board to host, H>B host to board), sequence number, message name, then every field in
physical units (the catalogue's scale and unit, `protocol.messages.CONVERTERS`), modes and
codes by name, flags as NAME|NAME. Whenever a decoder rejects bytes (bad CRC, bad length,
unknown id, garbage, sequence gaps) a `decoder` line gives its counters; the totals come
last. --json: the same as one JSON object per line (`{"event": "frame", ...}`,
`{"event": "decoder", ...}`; fields physical, raw values under `raw`). Recipes with pyserial's
spy:// and socat: docs/sniffer.md.
"""

from __future__ import annotations

import argparse
import contextlib
import errno
import json
import os
import queue
import re
import select
import signal
import sys
import termios
import threading
import time
import tty
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from types import FrameType
from typing import IO, Any, NoReturn

from host_daemon.api import TransportError, open_port
from protocol import messages as m
from protocol.argtypes import (
    ArgumentParser,
    comma_list,
    existing_file,
    existing_port,
    finite_float,
    int_range,
    new_file,
)
from protocol.base import Message
from protocol.catalogue import Direction, load_catalogue
from protocol.framing import MAX_FRAME_SIZE, DecoderStats, StreamDecoder, encode_frame
from protocol.release import version_line

PROG = "aecom-dump"
#: the short labels of the two directions
ARROW = {Direction.BOARD_TO_HOST: "B>H", Direction.HOST_TO_BOARD: "H>B"}
#: decoder counters whose change is reported as it happens (frames_ok and bytes_in are not)
REPORTED = ("garbage_bytes", "bad_crc", "bad_length", "unknown_id", "oversize",
            "sequence_gaps", "frames_lost")
#: fields that hold a message id (ACK/NACK name the command they answer)
ID_FIELDS = frozenset({"command_id"})
MESSAGE_NAMES = [cls.NAME for cls in m.MESSAGES_BY_ID.values()]
#: fields shown in hexadecimal
HEX_FIELDS = frozenset({"schema_hash", "firmware_version", "board_id", "magic"})


def _field_names() -> dict[str, dict[str, tuple[str, dict[int, str]]]]:
    """message -> field -> ("enum" | "flags", value or bit -> member name), from the
    catalogue."""
    cat = load_catalogue()
    tables = {e.name: (e.kind, {x.value: x.name for x in e.members}) for e in cat.enums}
    out: dict[str, dict[str, tuple[str, dict[int, str]]]] = {}
    for spec in cat.messages:
        for f in spec.fields:
            ref = f.enum or f.flags
            if ref is not None:
                out.setdefault(spec.name, {})[f.name] = tables[ref]
    return out


NAMED_FIELDS = _field_names()


def flag_names(value: int, bits: dict[int, str]) -> str:
    """`A|B` for the set bits of `value` (an unknown bit as BIT<n>), `0` for none."""
    names = [bits.get(b, f"BIT{b}") for b in range(32) if value >> b & 1]
    return "|".join(names) if names else "0"


def physical_fields(msg: Message) -> dict[str, Any]:
    """Field -> its value for people: physical (raw x scale) where the catalogue gives a unit,
    an enum member's or a message's name, flags as `A|B`, else the raw integer."""
    conv = m.CONVERTERS.get(msg.NAME, {})
    named = NAMED_FIELDS.get(msg.NAME, {})
    out: dict[str, Any] = {}
    for name, raw in msg.to_dict().items():
        if name in conv and conv[name].scale != 1.0:  # (a scale of 1: the integer itself)
            f = conv[name].from_raw
            out[name] = [f(v) for v in raw] if isinstance(raw, list) else f(raw)
        elif name in named:
            kind, table = named[name]
            out[name] = (flag_names(raw, table) if kind == "flags"
                         else table.get(raw, f"UNKNOWN({raw})"))
        elif name in ID_FIELDS and isinstance(raw, int):
            cls = m.MESSAGES_BY_ID.get(raw)
            out[name] = cls.NAME if cls is not None else f"0x{raw:02X}"
        else:
            out[name] = raw
    return out


def _num(v: Any, name: str) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    if isinstance(v, int) and name in HEX_FIELDS:
        return f"0x{v:08X}"
    return str(v)


def format_frame(t: float, direction: Direction, seq: int, msg: Message, *,
                 offset: bool = False) -> str:
    """One text line: `   1.234567 B>H #17 TELEMETRY board_time_us=4000 us, ...`."""
    phys = physical_fields(msg)
    units = m.CONVERTERS.get(msg.NAME, {})
    parts = []
    for name, v in phys.items():
        text = ("[" + ", ".join(_num(x, name) for x in v) + "]" if isinstance(v, list)
                else _num(v, name))
        unit = units[name].unit if name in units else ""
        parts.append(f"{name}={text}{' ' + unit if unit else ''}")
    stamp = f"{'@' + str(int(t)):>11s}" if offset else f"{t:11.6f}"
    return f"{stamp} {ARROW[direction]} #{seq:<3d} {msg.NAME} " + ", ".join(parts)


def frame_record(t: float, direction: Direction, seq: int, msg: Message, *,
                 offset: bool = False) -> dict[str, Any]:
    """The frame as a JSON-able object (`--json`)."""
    where: dict[str, Any] = {"offset": int(t)} if offset else {"t_s": round(t, 6)}
    return {"event": "frame", **where, "dir": direction.value, "seq": seq, "id": msg.MSG_ID,
            "name": msg.NAME, "fields": physical_fields(msg), "raw": msg.to_dict()}


#: lines a tap may hold for a slow reader of its output before it drops some
QUEUE_LINES = 200_000

#: what the writer is handed: a frame (t, direction, seq, message, offset?) or a ready line
_Item = tuple[float, Direction, int, Message, bool] | tuple[dict[str, Any], str]


@dataclass
class Printer:
    """Writes frames and decoder counters, text or JSON lines. `start_writer()` (the tap)
    moves formatting and writing to a thread of its own behind a bounded queue, so that a
    slow reader of the output (a pipe, a terminal) never holds up the bytes being forwarded:
    past QUEUE_LINES waiting lines, lines are dropped and counted (`dropped`)."""

    out: IO[str]
    json_lines: bool = False
    only: frozenset[str] | None = None
    frames: int = 0
    dropped: int = 0
    _queue: queue.Queue[_Item | None] | None = None
    _writer: threading.Thread | None = None

    def start_writer(self) -> None:
        self._queue = queue.Queue(QUEUE_LINES)
        self._writer = threading.Thread(target=self._drain, name="dump-writer", daemon=True)
        self._writer.start()

    def close(self) -> None:
        """Writes what is queued and stops the writer thread."""
        if self._queue is not None and self._writer is not None:
            self._queue.put(None)
            self._writer.join()
            self._queue = None

    def _drain(self) -> None:
        assert self._queue is not None
        while (item := self._queue.get()) is not None:
            self._write(item)
            if self._queue.empty():
                self.out.flush()

    def _put(self, item: _Item) -> None:
        if self._queue is None:
            self._write(item)
            self.out.flush()
            return
        try:
            self._queue.put_nowait(item)
        except queue.Full:
            self.dropped += 1

    def _write(self, item: _Item) -> None:
        if len(item) == 2:
            obj, text = item
            line = json.dumps(obj) if self.json_lines else text
        else:
            t, direction, seq, msg, offset = item
            line = (json.dumps(frame_record(t, direction, seq, msg, offset=offset))
                    if self.json_lines else format_frame(t, direction, seq, msg, offset=offset))
        self.out.write(line + "\n")

    def emit(self, obj: dict[str, Any], text: str) -> None:
        self._put((obj, text))

    def frame(self, t: float, direction: Direction, seq: int, msg: Message,
              offset: bool = False) -> None:
        if self.only is not None and msg.NAME not in self.only:
            return
        self.frames += 1
        self._put((t, direction, seq, msg, offset))

    def counters(self, label: str, stats: DecoderStats, *, final: bool = False) -> None:
        d = stats.as_dict()
        kind = "totals" if final else "decoder"
        text = f"-- {label} decoder {'totals' if final else 'rejected bytes'}: " + ", ".join(
            f"{k} {v}" for k, v in d.items() if final or v)
        self._put(({"event": kind, "dir": label, "counters": d}, text))


class DirectionDecoder:
    """One direction's StreamDecoder and the counters it last reported."""

    def __init__(self, label: str, printer: Printer, direction: Direction | None) -> None:
        self.label = label
        self.printer = printer
        self.direction = direction
        self.decoder = StreamDecoder()
        #: a capture: the bytes after the last frame found, and their offset in the file
        self._window = bytearray()
        self._window_at = 0
        self._reported = tuple(0 for _ in REPORTED)

    def feed(self, data: bytes, t: float, *, offset: bool = False) -> None:
        """Decodes `data` received at time `t`; for a capture (`offset`) each frame is
        stamped with the offset of its first byte in the file instead."""
        frames = self.decoder.feed(data)
        if offset:
            # a decoded frame re-encodes to its own bytes: found in the bytes not yet matched
            win = self._window
            win += data
            for seq, msg in frames:
                raw = encode_frame(msg, seq, check=False)
                i = win.find(raw)
                self.printer.frame(self._window_at + i, self.direction or msg.DIRECTION, seq,
                                   msg, offset=True)
                del win[:i + len(raw)]
                self._window_at += i + len(raw)
            if len(win) > MAX_FRAME_SIZE:  # (never part of a frame still to come)
                self._window_at += len(win) - MAX_FRAME_SIZE
                del win[:len(win) - MAX_FRAME_SIZE]
        else:
            for seq, msg in frames:
                self.printer.frame(t, self.direction or msg.DIRECTION, seq, msg)
        stats = self.decoder.stats
        now = tuple(getattr(stats, k) for k in REPORTED)
        if now != self._reported:
            self._reported = now
            self.printer.counters(self.label, stats)

    def totals(self) -> None:
        self.printer.counters(self.label, self.decoder.stats, final=True)


# ------------------------------------------------------------------------------------------
# capture files
# ------------------------------------------------------------------------------------------

#: bytes fed to the decoder at a time
CAPTURE_CHUNK = 4096


def dump_capture(paths: Iterable[Path], printer: Printer) -> int:
    """Decodes each capture file with its own decoder; prints its totals after it."""
    for path in paths:
        dec = DirectionDecoder(str(path), printer, None)
        data = path.read_bytes()
        for i in range(0, len(data), CAPTURE_CHUNK):
            chunk = data[i:i + CAPTURE_CHUNK]
            dec.feed(chunk, i, offset=True)
        dec.totals()
    return 0


# ------------------------------------------------------------------------------------------
# pyserial's spy:// hex dump
# ------------------------------------------------------------------------------------------

#: a spy:// line: `000001.234 RX   0010  A5 02 ...  ascii`: time, label, offset, then 16 hex
#: columns in a fixed-width field (8 bytes, a space, 8 bytes)
_SPY_LINE = re.compile(r"^(\d+\.\d+) (RX|TX)\s+[0-9A-F]{4}  ")
_SPY_HEX_WIDTH = 16 * 3 + 1
_HEX_BYTE = re.compile(r"[0-9A-F]{2}")
_COLOR = re.compile(r"\x1b\[[0-9;]*m")


def dump_spy(path: Path, printer: Printer) -> int:
    """Decodes what pyserial's `spy://PORT?file=PATH` wrote: RX lines are what the host read
    (board to host), TX what it wrote (host to board); each line is fed with its time."""
    decs = {"RX": DirectionDecoder("board>host", printer, Direction.BOARD_TO_HOST),
            "TX": DirectionDecoder("host>board", printer, Direction.HOST_TO_BOARD)}
    lines = 0
    with path.open(errors="replace") as fh:
        for line in fh:
            line = _COLOR.sub("", line)  # (spy://...&color)
            found = _SPY_LINE.match(line)
            if found is None:
                continue
            lines += 1
            start = found.end()
            data = bytes(int(h, 16) for h in _HEX_BYTE.findall(line[start:start +
                                                                     _SPY_HEX_WIDTH]))
            decs[found.group(2)].feed(data, float(found.group(1)))
    if not lines:
        print(f"{PROG}: {path}: no RX/TX lines of a spy:// hex dump", file=sys.stderr)
        return 2
    for dec in decs.values():
        dec.totals()
    return 0


# ------------------------------------------------------------------------------------------
# the tap
# ------------------------------------------------------------------------------------------

class HostPty:
    """The pty the host opens: raw, its slave kept open by the tap so that the daemon may
    open and close it at will (without that the master reads EIO while no host has it)."""

    def __init__(self, link: Path | None) -> None:
        self.master, self._slave = os.openpty()
        tty.setraw(self._slave, termios.TCSANOW)
        attrs = termios.tcgetattr(self._slave)
        attrs[3] &= ~termios.ECHO
        termios.tcsetattr(self._slave, termios.TCSANOW, attrs)
        os.set_blocking(self.master, False)
        self.path = os.ttyname(self._slave)
        self.link = link
        if link is not None:
            tmp = link.with_name(f"{link.name}.{os.getpid()}.tmp")
            with contextlib.suppress(FileNotFoundError):
                tmp.unlink()
            os.symlink(self.path, tmp)
            os.replace(tmp, link)
        #: bytes for the host the pty could not take (no host reading, its buffer full)
        self.dropped = 0

    @property
    def url(self) -> str:
        return str(self.link) if self.link is not None else self.path

    def write(self, data: bytes) -> None:
        view = memoryview(data)
        deadline = time.monotonic() + 0.05
        while view:
            try:
                n = os.write(self.master, view)
            except BlockingIOError:
                if time.monotonic() > deadline:  # nobody reads: drop rather than stall
                    self.dropped += len(view)
                    return
                select.select([], [self.master], [], 0.01)
                continue
            except OSError as e:
                if e.errno != errno.EIO:
                    raise
                self.dropped += len(view)
                return
            view = view[n:]

    def close(self) -> None:
        for fd in (self.master, self._slave):
            with contextlib.suppress(OSError):
                os.close(fd)
        if self.link is not None:
            with contextlib.suppress(FileNotFoundError):
                self.link.unlink()


class Tap:
    """Forwards board <-> host bytes, decoding both; a thread per direction."""

    def __init__(self, board: Any, host: HostPty, printer: Printer) -> None:
        self.board = board
        self.host = host
        self.printer = printer
        self.b2h = DirectionDecoder("board>host", printer, Direction.BOARD_TO_HOST)
        self.h2b = DirectionDecoder("host>board", printer, Direction.HOST_TO_BOARD)
        self.stop = threading.Event()
        self.error: str | None = None
        self.t0 = time.monotonic()

    def _board_to_host(self) -> None:
        while not self.stop.is_set():
            try:
                data = self.board.read(max(1, self.board.in_waiting))
            except Exception as e:  # pyserial raises SerialException and OSError subclasses
                self._fail(f"board port: {e}")
                return
            if data:
                self.host.write(data)
                self.b2h.feed(data, time.monotonic() - self.t0)

    def _host_to_board(self) -> None:
        fd = self.host.master
        while not self.stop.is_set():
            ready, _, _ = select.select([fd], [], [], 0.1)
            if not ready:
                continue
            try:
                data = os.read(fd, 65536)
            except BlockingIOError:
                continue
            except OSError as e:
                if e.errno == errno.EIO:
                    time.sleep(0.05)
                    continue
                self._fail(f"host pty: {e}")
                return
            try:
                self.board.write(data)
            except Exception as e:
                self._fail(f"board port: {e}")
                return
            self.h2b.feed(data, time.monotonic() - self.t0)

    def _fail(self, why: str) -> None:
        if not self.stop.is_set():
            self.error = why
        self.stop.set()

    def run(self, duration_s: float | None) -> None:
        threads = [threading.Thread(target=f, name=f.__name__, daemon=True)
                   for f in (self._board_to_host, self._host_to_board)]
        for th in threads:
            th.start()
        self.stop.wait(duration_s)
        self.stop.set()
        for th in threads:
            th.join(timeout=2.0)
        self.b2h.totals()
        self.h2b.totals()


def run_tap(args: argparse.Namespace, printer: Printer,
            error: Callable[[str], NoReturn]) -> int:
    try:  # a device is locked (exclusive): a daemon pointed at it by mistake is refused
        board = open_port(args.port, args.baud, timeout_s=0.05, write_timeout_s=None)
    except TransportError as e:
        error(f"--port {e}")
    try:
        host = HostPty(args.link)
    except OSError as e:
        board.close()
        error(f"--link {args.link}: {e}")
    tap = Tap(board, host, printer)
    printer.emit({"event": "tap", "port": host.url, "pty": host.path, "board": args.port},
                 host.url)
    printer.start_writer()

    def on_signal(signum: int, frame: FrameType | None) -> None:
        tap.stop.set()

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    try:
        tap.run(args.duration)
    finally:
        host.close()
        with contextlib.suppress(Exception):
            board.close()
        printer.close()
    if printer.dropped:
        print(f"{PROG}: {printer.dropped} lines not printed (the output was read too slowly)",
              file=sys.stderr)
    if host.dropped:
        print(f"{PROG}: {host.dropped} bytes for the host dropped (no host reading the pty)",
              file=sys.stderr)
    if tap.error is not None:
        print(f"{PROG}: {tap.error}", file=sys.stderr)
        return 1
    return 0


def build_parser() -> argparse.ArgumentParser:
    ap = ArgumentParser(prog=PROG, description=__doc__,
                        formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--version", action="version", version=version_line(PROG))
    ap.add_argument("capture", nargs="*", type=existing_file, metavar="FILE",
                    help="byte capture(s) to decode (one direction per file)")
    ap.add_argument("--spy", type=existing_file, metavar="FILE",
                    help="decode the hex dump pyserial's spy://PORT?file=FILE wrote")
    ap.add_argument("--port", type=existing_port, metavar="URL",
                    help="tap the board at this port: /dev/ttyUSB0, /dev/pts/N, "
                         "socket://HOST:PORT, ...")
    ap.add_argument("--link", type=new_file, metavar="PATH",
                    help="with --port: also make PATH a symlink to the host's pty")
    ap.add_argument("--baud", type=int_range(1, 10_000_000), default=921600,
                    help="the board port's baud rate (default 921600)")
    ap.add_argument("--duration-s", type=finite_float(0, 1e7, lo_open=True, unit="s"),
                    dest="duration", metavar="S",
                    help="with --port: stop after this many seconds (default: at Ctrl-C)")
    ap.add_argument("--only", type=comma_list(MESSAGE_NAMES, "message"),
                    metavar="NAME[,NAME...]", help="print only these messages (decoder "
                    "counters still count all)")
    ap.add_argument("--json", action="store_true", help="one JSON object per line")
    return ap


def main(argv: list[str] | None = None) -> int:
    ap = build_parser()
    args = ap.parse_args(argv)
    if sum(map(bool, (args.capture, args.port, args.spy))) != 1:
        ap.error("give either --port URL (a tap), --spy FILE or capture FILEs")
    if args.link is not None and not args.port:
        ap.error("--link needs --port")
    only = frozenset(n.strip() for n in args.only.split(",")) if args.only else None
    printer = Printer(sys.stdout, json_lines=args.json, only=only)
    try:
        if args.capture:
            return dump_capture(args.capture, printer)
        if args.spy:
            return dump_spy(args.spy, printer)
        return run_tap(args, printer, ap.error)
    except BrokenPipeError:  # `aecom-dump ... | head`
        with contextlib.suppress(OSError):
            sys.stdout = open(os.devnull, "w")  # noqa: SIM115 (no flush error at exit)
        return 0


if __name__ == "__main__":
    raise SystemExit(main())
