"""Transport: a pyserial port in the asyncio event loop (bytes only, no framing).

Ports open through `serial.serial_for_url`, so `/dev/ttyACM0`, `/dev/pts/N`,
`socket://host:port`, `rfc2217://host:port` and `loop://` all work. Where the port has a file
descriptor (ttys, ptys, sockets) it is read from the event loop with `add_reader`, no polling;
otherwise (rfc2217) a reader thread hands bytes to the loop. The layers above (framing in
`protocol.framing`, the session in `host_daemon.session`) never see pyserial.
"""

from __future__ import annotations

import asyncio
import contextlib
import threading
from collections.abc import Callable
from typing import Any

import serial


class TransportError(ConnectionError):
    """The port cannot be opened or was lost; the message says which and why."""


def open_port(url: str, baud: int, *, exclusive: bool = True) -> Any:
    """Opens a pyserial port by URL with clear errors (missing, busy, bad baud)."""
    kwargs: dict[str, Any] = {"baudrate": baud, "timeout": 0, "write_timeout": 0}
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
    """One open port: `on_bytes(data)` for every read, `on_lost(exc)` once when it fails."""

    def __init__(self, url: str, baud: int, on_bytes: Callable[[bytes], None],
                 on_lost: Callable[[Exception | None], None]) -> None:
        self.url = url
        self.baud = baud
        self._on_bytes = on_bytes
        self._on_lost = on_lost
        self._port: Any = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._fd: int | None = None
        self._thread: threading.Thread | None = None
        self._closing = False
        self.bytes_in = 0
        self.bytes_out = 0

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
            self._loop.add_reader(fd, self._on_readable)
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
        """Queues bytes on the port; a failure closes the transport and reports it lost."""
        port = self._port
        if port is None:
            return
        try:
            n = port.write(data)
        except serial.SerialTimeoutException:
            n = 0  # the OS buffer is full: drop rather than block the loop
        except (serial.SerialException, OSError) as e:
            self._lost(e)
            return
        self.bytes_out += n or 0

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
        self._fd = None
        port, self._port = self._port, None
        if port is not None:
            with contextlib.suppress(Exception):
                port.close()
