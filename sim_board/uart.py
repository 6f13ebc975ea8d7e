"""The emulated board's UART to the outside world: a pty (a virtual serial port), an existing
serial device (a real null-modem cable) or TCP.

Both are non-blocking byte pipes with a file descriptor to wait on, so the runner can sleep in
`select` until the next tick deadline or the next host byte, whichever comes first.
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import socket
import sys
import termios
import time
import tty
from typing import Protocol


class UartPort(Protocol):
    """What the runner needs from a transport."""

    #: what a host opens: the pty's path or socket://host:port
    url: str

    def fileno(self) -> int: ...
    def read(self) -> bytes: ...
    def write(self, data: bytes) -> int: ...
    def poll(self) -> None: ...
    def close(self) -> None: ...
    def unplug(self) -> None: ...
    def replug(self) -> None: ...


class PtyUart:
    """A pseudo-terminal pair in raw mode; hosts open `path` like /dev/ttyACM0.

    The board keeps the slave side open too, so hosts may open and close the port at will
    (without it, the master reads EIO whenever no host has the port open).
    """

    def __init__(self, link_path: str | None = None) -> None:
        self.link_path = link_path
        self.dropped_tx_bytes = 0
        self._open()

    def _open(self) -> None:
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave, termios.TCSANOW)
        attrs = termios.tcgetattr(self._slave)
        attrs[3] &= ~termios.ECHO
        termios.tcsetattr(self._slave, termios.TCSANOW, attrs)
        os.set_blocking(self._master, False)
        self.path = os.ttyname(self._slave)
        link_path = self.link_path
        if link_path:
            # atomically: a host polling the link never sees it missing while it is replaced
            tmp = f"{link_path}.{os.getpid()}.tmp"
            with contextlib.suppress(FileNotFoundError):
                os.unlink(tmp)
            os.symlink(self.path, tmp)
            os.replace(tmp, link_path)
        self.url = link_path or self.path

    def unplug(self) -> None:
        """The cable is pulled: both ends of the pty close, so the host's end hangs up (its
        reads give EOF or EIO, which pyserial raises, as for a USB CDC-ACM device that
        disappears) and the --link path goes away."""
        self.close()

    def replug(self) -> None:
        """The cable is back: a new pty (a new /dev/pts/N) at the same --link path."""
        self._open()

    def fileno(self) -> int:
        return self._master

    def read(self) -> bytes:
        try:
            return os.read(self._master, 65536)
        except BlockingIOError:
            return b""
        except OSError as e:  # EIO: no reader on the other side right now
            if e.errno == errno.EIO:
                return b""
            raise

    def write(self, data: bytes) -> int:
        try:
            n = os.write(self._master, data)
        except BlockingIOError:
            n = 0
        except OSError as e:
            if e.errno != errno.EIO:
                raise
            n = 0
        self.dropped_tx_bytes += len(data) - n
        return n

    def poll(self) -> None:
        """Nothing to do for a pty."""

    def close(self) -> None:
        for fd in (self._master, self._slave):
            if fd >= 0:
                with contextlib.suppress(OSError):
                    os.close(fd)
        self._master = self._slave = -1  # never close a reused descriptor number later
        if self.link_path:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(self.link_path)


class DeviceUart:
    """An existing serial device (`aecom-board --device /dev/ttyUSB0`): a USB-serial adapter
    with a null-modem cable to the host's machine, or one end of a socat pty pair. Opened
    raw (8N1, no flow control, no echo) at `baud`; unplug closes it, replug opens it again.
    """

    def __init__(self, path: str, baud: int = 921600) -> None:
        speed = getattr(termios, f"B{baud}", None)
        if speed is None:
            raise ValueError(f"{baud} baud is not a standard termios rate on this system")
        self.path = self.url = path
        self._speed = speed
        self.dropped_tx_bytes = 0
        self._fd = -1
        self._open()

    def _open(self) -> None:
        fd = os.open(self.path, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        try:
            if not os.isatty(fd):
                raise OSError(errno.ENOTTY, f"{self.path} is not a serial device (a tty)")
            tty.setraw(fd, termios.TCSANOW)
            attrs = termios.tcgetattr(fd)
            attrs[2] = (attrs[2] | termios.CLOCAL | termios.CREAD) & ~termios.CRTSCTS
            attrs[3] &= ~termios.ECHO
            attrs[4] = attrs[5] = self._speed
            termios.tcsetattr(fd, termios.TCSANOW, attrs)
            termios.tcflush(fd, termios.TCIOFLUSH)
        except (OSError, termios.error) as e:
            os.close(fd)
            raise OSError(f"{self.path}: {e}") from None
        self._fd = fd

    def unplug(self) -> None:
        """The cable is pulled: the device is closed until `replug`."""
        self.close()

    def replug(self) -> None:
        self._open()

    def fileno(self) -> int:
        return self._fd

    def read(self) -> bytes:
        try:
            return os.read(self._fd, 65536)
        except BlockingIOError:
            return b""
        except OSError as e:  # EIO: the other end of a pty pair is not open right now
            if e.errno == errno.EIO:
                return b""
            raise

    def write(self, data: bytes) -> int:
        try:
            n = os.write(self._fd, data)
        except BlockingIOError:
            n = 0
        except OSError as e:
            if e.errno != errno.EIO:
                raise
            n = 0
        self.dropped_tx_bytes += len(data) - n
        return n

    def poll(self) -> None:
        """Nothing to do for a device."""

    def close(self) -> None:
        if self._fd >= 0:
            with contextlib.suppress(OSError):
                os.close(self._fd)
        self._fd = -1


class TcpUart:
    """A TCP server taking one host at a time (pyserial's `socket://host:port` reaches it).

    A second client while one is connected is refused: accepted and closed at once (it reads
    EOF), counted in `refused_clients` and logged as one JSON line on stderr; the connected host
    keeps the board. Once that host has gone (its EOF seen), the next client is taken.
    """

    def __init__(self, host: str = "127.0.0.1", port: int = 0) -> None:
        self._server = socket.create_server((host, port))
        self._server.setblocking(False)
        self.host, self.port = self._server.getsockname()[:2]
        self.url = f"socket://{self.host}:{self.port}"
        self._conn: socket.socket | None = None
        self.dropped_tx_bytes = 0
        #: clients refused because another host was connected
        self.refused_clients = 0

    def unplug(self) -> None:
        """The link is cut: the connection and the server close (connects are refused)."""
        self.close()
        self._conn = None

    def replug(self) -> None:
        """The link is back: a new server at the same address."""
        self._server = socket.create_server((self.host, self.port))
        self._server.setblocking(False)

    def fileno(self) -> int:
        return self._conn.fileno() if self._conn is not None else self._server.fileno()

    def poll(self) -> None:
        """Accepts a waiting host; refuses it while another one is connected."""
        try:
            conn, peer = self._server.accept()
        except (BlockingIOError, OSError):
            return
        if self._conn is not None and self._alive(self._conn):
            conn.close()
            self.refused_clients += 1
            print(json.dumps({"event": "tcp_client_refused", "peer": f"{peer[0]}:{peer[1]}",
                              "refused": self.refused_clients, "wall_time": time.time()}),
                  file=sys.stderr, flush=True)
            return
        if self._conn is not None:
            self._conn.close()
        conn.setblocking(False)
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._conn = conn

    @staticmethod
    def _alive(conn: socket.socket) -> bool:
        """Whether the connected host is still there (no EOF or error pending on its socket)."""
        try:
            return conn.recv(1, socket.MSG_PEEK) != b""
        except BlockingIOError:
            return True
        except OSError:
            return False

    def read(self) -> bytes:
        if self._conn is None:
            self.poll()
            return b""
        try:
            data = self._conn.recv(65536)
        except BlockingIOError:
            return b""
        except OSError:
            data = b""
        if not data:  # the host went away
            self._conn.close()
            self._conn = None
        return data

    def write(self, data: bytes) -> int:
        if self._conn is None:
            self.dropped_tx_bytes += len(data)
            return 0
        try:
            n = self._conn.send(data)
        except BlockingIOError:
            n = 0
        except OSError:
            n = 0
        self.dropped_tx_bytes += len(data) - n
        return n

    def close(self) -> None:
        if self._conn is not None:
            self._conn.close()
        self._server.close()
