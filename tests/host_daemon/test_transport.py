"""The transport's own descriptor path: never blocks, never cuts a frame, reports a lost port."""

from __future__ import annotations

import asyncio
import itertools
import os
import socket
import tty
from collections.abc import Callable

from host_daemon.transport import SerialTransport
from protocol import messages as m
from protocol.framing import StreamDecoder, encode_frame


def _pty() -> tuple[int, str]:
    master, slave = os.openpty()
    tty.setraw(slave)
    path = os.ttyname(slave)
    os.close(slave)
    os.set_blocking(master, False)
    return master, path


def _open(url: str) -> tuple[SerialTransport, list[bytes], list[Exception | None]]:
    """An open transport and what it hands on: the bytes read, the losses reported."""
    got: list[bytes] = []
    lost: list[Exception | None] = []
    transport = SerialTransport(url, 921600, got.append, lost.append)
    transport.open()
    return transport, got, lost


async def _until(done: Callable[[], object]) -> None:
    """Lets the event loop run until done() (at most 0.5 s)."""
    for _ in range(100):
        if done():
            return
        await asyncio.sleep(0.005)


def _drain(fd: int) -> bytes:
    out = bytearray()
    while True:
        try:
            chunk = os.read(fd, 65536)
        except (BlockingIOError, OSError):
            break
        if not chunk:
            break
        out += chunk
    return bytes(out)


async def test_a_full_buffer_drops_whole_frames_and_never_blocks() -> None:
    master, path = _pty()
    transport, _got, lost = _open(path)
    try:
        assert transport._direct  # a pty is read and written through its descriptor
        frames = [encode_frame(m.TorqueSetpoint(telemetry_seq=k & 0xFF,
                                                tendon_torque=[k, 0, 0, 0]), k & 0xFF)
                  for k in range(20_000)]
        loop = asyncio.get_running_loop()
        t0 = loop.time()
        for frame in frames:  # nobody reads the other end: the pty buffer fills
            transport.write(frame)
        assert loop.time() - t0 < 5.0  # it returned (pyserial's own write spins on EAGAIN)
        assert transport.tx_dropped_bytes > 0
        sent = bytearray(_drain(master))
        for _ in range(100):  # the backlog goes out once the reader makes room
            await asyncio.sleep(0.01)
            sent += _drain(master)
        decoder = StreamDecoder()
        decoded = list(decoder.feed(bytes(sent)))
        assert decoder.stats.bad_crc == 0 and decoder.stats.garbage_bytes == 0
        assert len(decoded) * len(frames[0]) == len(sent)  # whole frames only
        assert len(sent) + transport.tx_dropped_bytes == sum(len(f) for f in frames)
        answered = [msg.tendon_torque[0] for _, msg in decoded]
        assert all(a < b for a, b in itertools.pairwise(answered))  # in order, none twice
        assert answered[0] == 0  # the first frames went out before the buffer filled
        assert not lost
    finally:
        transport.close()
        os.close(master)


async def test_the_other_end_closing_reports_the_port_lost() -> None:
    master, path = _pty()
    transport, got, lost = _open(path)
    try:
        os.write(master, b"\xa5hello")
        await _until(lambda: got)
        assert b"".join(got) == b"\xa5hello"
        os.close(master)  # the cable is pulled: the slave reads EIO
        await _until(lambda: lost)
        assert len(lost) == 1 and not transport.is_open
    finally:
        transport.close()


async def test_a_socket_peer_closing_reports_the_port_lost() -> None:
    server = socket.create_server(("127.0.0.1", 0))
    host, port = server.getsockname()[:2]
    transport, got, lost = _open(f"socket://{host}:{port}")
    conn, _ = server.accept()
    try:
        assert transport._direct
        transport.write(b"to the board")
        assert conn.recv(100) == b"to the board"
        conn.sendall(b"from the board")
        await _until(lambda: got)
        assert b"".join(got) == b"from the board"
        conn.close()  # EOF: readable and empty
        await _until(lambda: lost)
        assert len(lost) == 1 and not transport.is_open
    finally:
        transport.close()
        server.close()
