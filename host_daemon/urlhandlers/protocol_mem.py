"""`mem://NAME`: the two ends of an in-process byte pipe, for tests, benches and tools.

    a = serial.serial_for_url("mem://x")   # the first open of NAME: one end, waiting
    b = serial.serial_for_url("mem://x")   # the second: the other end, connected to a
    a.write(b"hi"); b.read(2) == b"hi"     # a pair, not an echo as pyserial's loop://

Two opens of one NAME make a pair; a third starts a new pair. Closing an end closes the link:
the other end reads end-of-file (pyserial: SerialException; the daemon: the port is lost and
it reopens `mem://NAME`, i.e. waits for a new peer), and a first end closed before its peer
came frees the NAME. The pair is a `socket.socketpair()`: thread-safe, a file descriptor for
`select` and `loop.add_reader`, non-blocking underneath; `read` honours pyserial's `timeout`
(None: block, 0: what is there now, t > 0: at most t seconds), `write` its `write_timeout`.
Only inside one process: a board in another process is reached by pty or socket://.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import itertools
import select
import socket
import struct
import termios
import threading
import urllib.parse
from typing import Any

from serial.serialutil import (
    PortNotOpenError,
    SerialBase,
    SerialException,
    SerialTimeoutException,
    Timeout,
)

_lock = threading.Lock()
#: NAME -> (the Serial that opened it first, the far end of its socket pair, not yet taken)
_waiting: dict[str, tuple[object, socket.socket]] = {}
_RETRY = (errno.EAGAIN, errno.EWOULDBLOCK, errno.EINTR)
_fresh = itertools.count(1)


def fresh_url(tag: str = "link") -> str:
    """A `mem://` URL no other open in this process has used (`mem://TAG-N`)."""
    with _lock:
        return f"mem://{tag}-{next(_fresh)}"


def name_of(url: str) -> str:
    """NAME of `mem://NAME` (no options); SerialException on anything else."""
    parts = urllib.parse.urlsplit(url)
    name = parts.netloc + parts.path
    if parts.scheme.lower() != "mem" or not name or parts.query or parts.fragment:
        raise SerialException(f"expected mem://NAME (a non-empty name, no options): {url!r}")
    return name


def _take(owner: object, name: str) -> socket.socket:
    """This open's end of NAME's pair: the waiting far end, or a new pair's near end."""
    with _lock:
        pending = _waiting.pop(name, None)
        if pending is not None:
            return pending[1]
        near, far = socket.socketpair()
        _waiting[name] = (owner, far)
        return near


def _release(owner: object, name: str) -> None:
    """A first end closes before its peer came: NAME is free again."""
    with _lock:
        pending = _waiting.get(name)
        if pending is not None and pending[0] is owner:
            del _waiting[name]
            pending[1].close()


class Serial(SerialBase):  # type: ignore[misc]
    """One end of a `mem://NAME` pair (line settings are accepted and ignored)."""

    #: host_daemon.transport: fileno() is a non-blocking descriptor that carries the bytes
    #: themselves, so the event loop reads and writes it with os.read/os.write (end of file:
    #: an empty read). Checked on this class only, not on subclasses.
    direct_fd = True
    is_open: bool

    def open(self) -> None:
        if self._port is None:
            raise SerialException("Port must be configured before it can be used.")
        if self.is_open:
            raise SerialException("Port is already open.")
        self._name = name_of(self.portstr)
        self._socket: socket.socket | None = _take(self, self._name)
        self._socket.setblocking(False)
        self.is_open = True

    def close(self) -> None:
        if not self.is_open:
            return
        self.is_open = False
        _release(self, self._name)
        sock, self._socket = self._socket, None
        if sock is not None:
            with contextlib.suppress(OSError):
                sock.shutdown(socket.SHUT_RDWR)
            sock.close()

    def _reconfigure_port(self, *args: Any) -> None:
        """Baud rate, parity and timeouts need nothing from a socket pair."""

    def _sock(self) -> socket.socket:
        if not self.is_open or self._socket is None:
            raise PortNotOpenError()
        return self._socket

    @property
    def in_waiting(self) -> int:
        buf = fcntl.ioctl(self._sock().fileno(), termios.FIONREAD, b"\0\0\0\0")
        return int(struct.unpack("i", buf)[0])

    def read(self, size: int = 1) -> bytes:
        sock = self._sock()
        out = bytearray()
        timeout = Timeout(self._timeout)
        while len(out) < size:
            left = timeout.time_left()
            ready, _, _ = select.select([sock], [], [], left)
            if ready:
                try:
                    chunk = sock.recv(size - len(out))
                except OSError as e:
                    if e.errno in _RETRY:
                        continue
                    raise SerialException(f"mem://{self._name}: read failed: {e}") from e
                if not chunk:
                    if out:
                        break  # hand over what came; the next read reports the end
                    raise SerialException(f"mem://{self._name}: the other end closed")
                out += chunk
                if timeout.is_non_blocking:
                    continue  # take what else is there now, never wait
            if timeout.expired():
                break
        return bytes(out)

    def write(self, data: bytes | bytearray | memoryview) -> int:
        sock = self._sock()
        view = memoryview(bytes(data))
        timeout = Timeout(self._write_timeout)
        sent = 0
        while sent < len(view):
            try:
                sent += sock.send(view[sent:])
                continue
            except OSError as e:
                if e.errno not in _RETRY:
                    raise SerialException(f"mem://{self._name}: write failed: {e}") from e
            if timeout.is_non_blocking:
                break  # what the buffer takes now
            _, ready, _ = select.select([], [sock], [], timeout.time_left())
            if not ready:
                raise SerialTimeoutException("Write timeout")
        return sent

    def flush(self) -> None:
        """Written bytes are in the peer's buffer already."""

    def reset_input_buffer(self) -> None:
        sock = self._sock()
        while select.select([sock], [], [], 0)[0]:
            try:
                if not sock.recv(65536):
                    return  # end of file: the next read says so
            except OSError as e:
                if e.errno not in _RETRY:
                    raise SerialException(f"mem://{self._name}: {e}") from e
                return

    def reset_output_buffer(self) -> None:
        self._sock()

    def send_break(self, duration: float = 0.25) -> None:
        self._sock()

    def _update_break_state(self) -> None:
        pass

    def _update_rts_state(self) -> None:
        pass

    def _update_dtr_state(self) -> None:
        pass

    @property
    def cts(self) -> bool:
        self._sock()
        return True

    @property
    def dsr(self) -> bool:
        self._sock()
        return True

    @property
    def ri(self) -> bool:
        self._sock()
        return False

    @property
    def cd(self) -> bool:
        self._sock()
        return True

    def fileno(self) -> int:
        return self._sock().fileno()
