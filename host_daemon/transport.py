"""Transport: bytes to and from the board in the asyncio event loop (no framing).

`Transport` is what the session needs; a `TransportFactory` (url, baud, on_bytes, on_lost) makes
one. The default, `SerialTransport`, opens every URL through `serial.serial_for_url`, so
`/dev/ttyACM0`, `/dev/pts/N`, `socket://host:port`, `rfc2217://host:port`, `loop://` and the
project's own handlers (`host_daemon.urlhandlers`: `mem://NAME`, imported here, so registered
for every user of this module) all work. Where the port has a file descriptor (ttys, ptys,
sockets, mem://) it is read from the event loop with `add_reader`, no polling; otherwise
(rfc2217) a reader thread hands bytes to the loop. The layers above (framing in
`protocol.framing`, the session in `host_daemon.session`) never see pyserial.
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import threading
from collections.abc import Callable
from typing import Any, Protocol

import serial
import serial.serialposix
import serial.urlhandler.protocol_socket

import host_daemon.urlhandlers  # noqa: F401  (registers mem:// and the project's handlers)

#: port classes whose descriptor is non-blocking and carries the bytes themselves, so the
#: event loop reads it with one `os.read` (pyserial's own read costs an ioctl and a select
#: more per call); any other port with a descriptor is read through pyserial. A handler class
#: of our own says so with a class attribute `direct_fd = True` (see `_is_direct`).
_DIRECT_FD_CLASSES = (serial.serialposix.Serial, serial.urlhandler.protocol_socket.Serial)
_READ_CHUNK = 4096
#: bytes a direct descriptor keeps for later when the OS buffer is full (a few frames); a
#: frame that does not fit is dropped whole and counted, never cut
_TX_BACKLOG_MAX = 1024


class TransportError(ConnectionError):
    """The port cannot be opened or was lost; the message says which and why."""


OnBytes = Callable[[bytes], None]
OnLost = Callable[[Exception | None], None]


class Transport(Protocol):
    """A byte stream to the board, driven by the running event loop.

    `open()` (inside the loop; raises TransportError) starts delivery: `on_bytes(data)` in the
    loop for every read, in order; `on_lost(exc)` once when the link fails, after the
    transport closed itself. `write` never blocks and never cuts a frame: what cannot go now
    is kept or dropped whole and counted in `tx_dropped_bytes`. `close()` is idempotent and
    nothing is delivered after it."""

    url: str
    bytes_in: int
    bytes_out: int
    tx_dropped_bytes: int

    @property
    def is_open(self) -> bool: ...
    def open(self) -> None: ...
    def write(self, data: bytes) -> None: ...
    def close(self) -> None: ...


#: makes the transport of one connection: (url, baud, on_bytes, on_lost) -> Transport
TransportFactory = Callable[[str, int, OnBytes, OnLost], Transport]


def _is_direct(port: Any) -> bool:
    """The port's descriptor may be read and written with os.read/os.write (exact classes:
    a subclass may change what read does)."""
    cls = type(port)
    return cls in _DIRECT_FD_CLASSES or vars(cls).get("direct_fd") is True


def open_port(url: str, baud: int, *, exclusive: bool = True, timeout_s: float | None = 0,
              write_timeout_s: float | None = 0) -> Any:
    """Opens a pyserial port by URL (`serial.serial_for_url`, the project's handlers
    registered) with clear errors (missing, busy, bad baud, unknown scheme). Default: the
    non-blocking port the event loop wants; a blocking reader passes its timeouts."""
    kwargs: dict[str, Any] = {"baudrate": baud, "timeout": timeout_s,
                              "write_timeout": write_timeout_s}
    is_device = "://" not in url
    if is_device:
        kwargs["exclusive"] = exclusive
    try:
        port = serial.serial_for_url(url, do_not_open=True, **kwargs)
    except (ValueError, serial.SerialException) as e:
        raise TransportError(f"{url}: {e}") from e
    try:
        port.open()
    except serial.SerialException as e:
        text = str(e)
        if "could not exclusively lock" in text or "Resource temporarily unavailable" in text:
            raise TransportError(f"{url} is busy: another program has it open ({text})") from e
        if "No such file" in text or "could not open port" in text:
            raise TransportError(f"{url}: no such port ({text})") from e
        raise TransportError(f"{url}: {text}") from e
    except (ValueError, OSError) as e:
        raise TransportError(f"{url}: {e}") from e
    if is_device:
        with contextlib.suppress(Exception):  # USB CDC-ACM: ask for 1 ms latency where possible
            port.set_low_latency_mode(True)
    return port


class SerialTransport:
    """One open pyserial port (a `Transport`, and the default `TransportFactory`):
    `on_bytes(data)` for every read, `on_lost(exc)` once when it fails."""

    def __init__(self, url: str, baud: int, on_bytes: OnBytes, on_lost: OnLost) -> None:
        self.url = url
        self.baud = baud
        self._on_bytes = on_bytes
        self._on_lost = on_lost
        self._port: Any = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._fd: int | None = None
        self._thread: threading.Thread | None = None
        self._closing = False
        self._direct = False
        self._backlog = bytearray()
        self.bytes_in = 0
        self.bytes_out = 0
        #: bytes not sent because the OS buffer stayed full (whole frames)
        self.tx_dropped_bytes = 0

    @property
    def is_open(self) -> bool:
        return self._port is not None

    def open(self) -> None:
        self._loop = asyncio.get_running_loop()
        self._port = open_port(self.url, self.baud)
        self._closing = False
        fd: int | None
        try:
            fd = self._port.fileno()
        except (AttributeError, NotImplementedError, serial.SerialException):
            fd = None
        if fd is not None and fd >= 0:
            self._fd = fd
            direct = _is_direct(self._port)
            self._direct = direct
            self._backlog.clear()
            self._loop.add_reader(fd, self._on_readable_fd if direct else self._on_readable)
        else:
            self._thread = threading.Thread(target=self._reader_thread, daemon=True,
                                            name=f"serial-reader {self.url}")
            self._thread.start()

    def _on_readable(self) -> None:
        port = self._port
        if port is None:
            return
        try:
            data = port.read(max(1, port.in_waiting))
        except (serial.SerialException, OSError) as e:
            self._lost(e)
            return
        if data:
            self.bytes_in += len(data)
            self._on_bytes(data)

    def _on_readable_fd(self) -> None:
        fd = self._fd
        if fd is None:
            return
        try:
            data = os.read(fd, _READ_CHUNK)
        except (BlockingIOError, InterruptedError):
            return
        except OSError as e:  # EIO: the other end of a pty closed; the device went away
            self._lost(e)
            return
        if not data:  # readable but empty: the device disconnected or the peer closed
            self._lost(ConnectionError(f"{self.url}: the port closed (no data on a readable "
                                       "descriptor)"))
            return
        self.bytes_in += len(data)
        self._on_bytes(data)

    def _reader_thread(self) -> None:
        port = self._port
        loop = self._loop
        assert loop is not None
        port.timeout = 0.05
        while not self._closing:
            try:
                data = port.read(max(1, port.in_waiting))
            except (serial.SerialException, OSError) as e:
                if not self._closing:
                    loop.call_soon_threadsafe(self._lost, e)
                return
            if data:
                loop.call_soon_threadsafe(self._deliver, data)

    def _deliver(self, data: bytes) -> None:
        self.bytes_in += len(data)
        self._on_bytes(data)

    def write(self, data: bytes) -> None:
        """Queues bytes on the port; a failure closes the transport and reports it lost.
        Never blocks: what the OS cannot take now waits in a small backlog (sent when the
        descriptor is writable), and a frame that does not fit there is dropped whole."""
        port = self._port
        if port is None:
            return
        if self._direct:
            self._write_fd(data)
            return
        try:
            n = port.write(data)
        except serial.SerialTimeoutException:
            n = 0  # the OS buffer is full: drop rather than block the loop
        except (serial.SerialException, OSError) as e:
            self._lost(e)
            return
        self.bytes_out += n or 0

    def _write_fd(self, data: bytes) -> None:
        fd = self._fd
        assert fd is not None and self._loop is not None
        if self._backlog:  # keep the order: behind what waits already, or not at all
            if len(self._backlog) + len(data) > _TX_BACKLOG_MAX:
                self.tx_dropped_bytes += len(data)
            else:
                self._backlog += data
            return
        try:
            n = os.write(fd, data)
        except (BlockingIOError, InterruptedError):
            n = 0
        except OSError as e:
            self._lost(e)
            return
        self.bytes_out += n
        if n < len(data):
            self._backlog += data[n:]
            self._loop.add_writer(fd, self._flush_backlog)

    def _flush_backlog(self) -> None:
        fd = self._fd
        if fd is None or self._loop is None:
            return
        try:
            n = os.write(fd, self._backlog)
        except (BlockingIOError, InterruptedError):
            return
        except OSError as e:
            self._lost(e)
            return
        self.bytes_out += n
        del self._backlog[:n]
        if not self._backlog:
            self._loop.remove_writer(fd)

    def _lost(self, exc: Exception | None) -> None:
        if self._port is None:
            return
        self.close()
        self._on_lost(exc)

    def close(self) -> None:
        self._closing = True
        if self._fd is not None and self._loop is not None:
            with contextlib.suppress(Exception):
                self._loop.remove_reader(self._fd)
            with contextlib.suppress(Exception):
                self._loop.remove_writer(self._fd)
        self._fd = None
        self._backlog.clear()
        port, self._port = self._port, None
        if port is not None:
            with contextlib.suppress(Exception):
                port.close()
