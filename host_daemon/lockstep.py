"""What makes a lockstep run bit-for-bit repeatable on the host side (`Daemon`, telemetry-driven).

A lockstep board advances only once it has the answer to its last TELEMETRY, so the one
instant both sides agree on is that answer. Two things must therefore not depend on the wall
clock:

- **When the board sees a command.** A command written at any other moment (a scenario step's
  SET_MODE, a parameter change) lands at whatever board tick the board happens to be on when
  the bytes arrive. `WriteGate` holds every frame written while the gate is closed and writes
  them in front of the next answer, in one write: the board handles them at the tick it
  answers, every run.
- **What the host has done when the next frame is handled.** A wait that ends at a frame
  (`Daemon.wait_for`), an ACK that completes a request: their continuations run a few event-loop
  iterations later, and a frame that arrives meanwhile would be handled before or after them
  depending on how fast the bytes came. `OrderedInbox` hands the daemon one board frame at a
  time, each only once the event loop has nothing else ready (every continuation has run up
  to its next wait).

An estop never waits (`WriteGate.bypass`); a frame held longer than `MAX_HOLD_S` of wall time
(no answer is coming: a stalled link) is written anyway, so the gate can never starve a
request.
"""

from __future__ import annotations

import asyncio
import contextlib
from collections import deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

from host_daemon.transport import OnBytes, OnLost, Transport, TransportFactory

#: a held frame is written anyway after this much wall time (an answer is not coming)
MAX_HOLD_S = 0.2
#: event-loop iterations `OrderedInbox` waits at most for the loop to become idle
MAX_SPINS = 10_000


class WriteGate:
    """Holds frames written while `holding()` is true until the next `answer` write."""

    def __init__(self, holding: Callable[[], bool]) -> None:
        self.holding = holding
        self._held: list[bytes] = []
        self._bypass = 0
        #: set while the answer to a telemetry is written: held frames go in front of it
        self.answering = False
        self._valve: asyncio.TimerHandle | None = None
        self._inner: Transport | None = None
        #: frames that went out in front of an answer, and those the valve let out
        self.held_frames = 0
        self.valve_releases = 0

    def factory(self, inner: TransportFactory) -> TransportFactory:
        """A transport factory whose transports write through this gate."""
        def make(url: str, baud: int, on_bytes: OnBytes, on_lost: OnLost) -> Transport:
            t = _GatedTransport(inner(url, baud, on_bytes, on_lost), self)
            self._inner = t.inner
            return t
        return make

    @contextlib.contextmanager
    def bypass(self) -> Iterator[None]:
        """Frames written inside go out at once (an estop)."""
        self._bypass += 1
        try:
            yield
        finally:
            self._bypass -= 1

    def write(self, inner: Transport, data: bytes) -> None:
        if self.answering or self._bypass or not self.holding():
            if self._held:
                data = b"".join(self._held) + data
                self._held.clear()
                self._cancel_valve()
            inner.write(data)
            return
        self._held.append(data)
        self.held_frames += 1
        if self._valve is None:
            with contextlib.suppress(RuntimeError):
                self._valve = asyncio.get_running_loop().call_later(MAX_HOLD_S, self._release)

    def _cancel_valve(self) -> None:
        if self._valve is not None:
            self._valve.cancel()
            self._valve = None

    def _release(self) -> None:
        self._valve = None
        if self._held and self._inner is not None:
            self.valve_releases += 1
            data = b"".join(self._held)
            self._held.clear()
            self._inner.write(data)

    def flush(self) -> None:
        """Writes what is held now (the daemon stops)."""
        self._cancel_valve()
        self._release()


class _GatedTransport:
    """A `Transport` writing through a `WriteGate`."""

    def __init__(self, inner: Transport, gate: WriteGate) -> None:
        self.inner = inner
        self._gate = gate

    # the counters are the inner transport's (settable, as `Transport` declares them)
    url = property(lambda self: self.inner.url,
                   lambda self, v: setattr(self.inner, "url", v))
    bytes_in = property(lambda self: self.inner.bytes_in,
                        lambda self, v: setattr(self.inner, "bytes_in", v))
    bytes_out = property(lambda self: self.inner.bytes_out,
                         lambda self, v: setattr(self.inner, "bytes_out", v))
    tx_dropped_bytes = property(lambda self: self.inner.tx_dropped_bytes,
                                lambda self, v: setattr(self.inner, "tx_dropped_bytes", v))

    @property
    def is_open(self) -> bool:
        return self.inner.is_open

    def open(self) -> None:
        self.inner.open()

    def write(self, data: bytes) -> None:
        self._gate.write(self.inner, data)

    def close(self) -> None:
        self.inner.close()

    def __getattr__(self, name: str) -> Any:
        return getattr(self.inner, name)


class OrderedInbox:
    """Runs queued handlers one at a time, each once the event loop has nothing else ready."""

    def __init__(self) -> None:
        self._queue: deque[tuple[Callable[..., None], tuple[Any, ...]]] = deque()
        self._scheduled = False
        self._spins = 0

    def __len__(self) -> int:
        return len(self._queue)

    def put(self, handler: Callable[..., None], *args: Any) -> None:
        try:
            loop = asyncio.get_running_loop()
        except RuntimeError:  # no loop (a synchronous test): nothing can be pending
            handler(*args)
            return
        if not self._queue and not self._scheduled:
            ready = getattr(loop, "_ready", None)
            if ready is not None and not ready:  # idle already: no iteration to wait
                handler(*args)
                return
        self._queue.append((handler, args))
        if not self._scheduled:
            self._scheduled = True
            loop.call_soon(self._run)

    def _run(self) -> None:
        if not self._queue:  # cleared meanwhile (the daemon stops)
            self._scheduled = False
            return
        loop = asyncio.get_running_loop()
        ready = getattr(loop, "_ready", None)  # CPython's queue of callbacks ready to run
        busy = len(ready) > 0 if ready is not None else self._spins < 16
        if busy and self._spins < MAX_SPINS:
            self._spins += 1
            loop.call_soon(self._run)
            return
        self._spins = 0
        handler, args = self._queue.popleft()
        try:
            handler(*args)
        finally:
            if self._queue:
                loop.call_soon(self._run)
            else:
                self._scheduled = False

    def clear(self) -> None:
        self._queue.clear()


@dataclass
class _Waiter:
    predicate: Callable[[], bool]
    board_deadline_s: float
    future: asyncio.Future[bool]


class Waiters:
    """`Daemon.wait_for` when telemetry-driven: predicates checked after every frame, deadlines
    in board time; its continuation runs before the next frame (`OrderedInbox`)."""

    def __init__(self) -> None:
        self._waiters: list[_Waiter] = []

    def __bool__(self) -> bool:
        return bool(self._waiters)

    async def wait(self, predicate: Callable[[], bool], board_deadline_s: float,
                   silence_wall_s: float, frames: Callable[[], int]) -> bool:
        """True once predicate() after a frame, False at board_deadline_s; also ends (with
        predicate()) when no frame came for silence_wall_s of wall time."""
        waiter = _Waiter(predicate, board_deadline_s, asyncio.get_running_loop().create_future())
        self._waiters.append(waiter)
        try:
            while not waiter.future.done():
                seen = frames()
                with contextlib.suppress(TimeoutError):
                    await asyncio.wait_for(asyncio.shield(waiter.future), silence_wall_s)
                if not waiter.future.done() and frames() == seen:
                    return predicate()  # the board went silent
            return waiter.future.result()
        finally:
            with contextlib.suppress(ValueError):
                self._waiters.remove(waiter)

    def resolve(self, now_s: float) -> None:
        for w in list(self._waiters):
            if w.future.done():
                continue
            try:
                if w.predicate():
                    w.future.set_result(True)
                elif now_s >= w.board_deadline_s:
                    w.future.set_result(False)
            except Exception as exc:  # the waiter's own bug: raised in wait_for, not here
                w.future.set_exception(exc)
