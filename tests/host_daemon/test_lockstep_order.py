"""Lockstep order: the tick at which a lockstep board handles a command the daemon wrote must
not depend on how the host's writes were split into the board's reads (wall-clock timing).

The board here is scripted, in the test's event loop: it sends one telemetry frame, waits for
its answer, handles the host's frames, then sends the next. `split` handles only the frames up
to and including the answer (its read caught the answer alone: what the host wrote after it
waits for the next tick); `merged` waits a moment after the answer and handles everything the
host wrote meanwhile. A command written in front of the answer (`host_daemon.lockstep`'s
WriteGate) lands on the same tick both ways; one written after it, at once, does not.
"""

from __future__ import annotations

import asyncio

import pytest
import structlog

from host_daemon.config import load_config
from host_daemon.daemon import Daemon
from host_daemon.modes import RunMode
from host_daemon.plausibility import IMPLAUSIBLE_HOLD_S
from host_daemon.urlhandlers.peer import ScriptedBoard, telemetry
from host_daemon.urlhandlers.protocol_mem import fresh_url
from protocol import messages as m
from protocol.base import Message

PERIOD_US = 4000  # 250 Hz telemetry
RESUME_S = 0.2  # IMPLAUSIBLE_RESUME_INIT_S here (1 s: five times the frames)
ANSWERS = (m.Heartbeat, m.TorqueSetpoint, m.VelocityCommand)


class LockstepBoard(ScriptedBoard):
    """Answers the handshake at once; once `run` starts, one telemetry frame per answer."""

    def __init__(self, url: str, *, split: bool, saturated: range) -> None:
        super().__init__(url)
        self.split = split
        self.saturated = saturated  # the frames whose EE gyro sits at its rail
        self.lockstep = False
        self.inbox: list[tuple[int, Message]] = []
        self.arrived = asyncio.Event()
        #: (the telemetry frame index at whose answer it was handled, the mode) per SET_MODE
        self.set_modes: list[tuple[int, int]] = []
        self.frame = 0

    def _readable(self) -> None:
        if not self.lockstep:
            super()._readable()
            return
        try:
            data = self.port.read(65536)
        except (OSError, AttributeError):
            self.close()
            return
        self.inbox.extend(self.dec.feed(data))
        self.arrived.set()

    def _handle(self, frames: list[tuple[int, Message]]) -> None:
        for seq, msg in frames:
            self._record(seq, msg)
            if isinstance(msg, m.SetMode):
                self.set_modes.append((self.frame, msg.mode))
            self._answer(seq, msg)

    async def run(self, frames: int) -> None:
        self.lockstep = True
        for self.frame in range(frames):
            gyro = (32767, 0, 0) if self.frame in self.saturated else (0, 0, 0)
            t = telemetry(1_000_000 + self.frame * PERIOD_US, mode=self.mode, ee_gyro=gyro)
            seq = self.enc.seq
            self.send(t)
            answered = None
            while answered is None:
                answered = next((i for i, (_, msg) in enumerate(self.inbox)
                                 if isinstance(msg, ANSWERS) and msg.telemetry_seq == seq), None)
                if answered is None:
                    self.arrived.clear()
                    await asyncio.wait_for(self.arrived.wait(), 5.0)
            if not self.split:
                await asyncio.sleep(0.002)  # the host's continuations have all run
                answered = len(self.inbox) - 1
            frames_now, self.inbox = self.inbox[:answered + 1], self.inbox[answered + 1:]
            self._handle(frames_now)


async def _run(split: bool) -> tuple[list[tuple[int, int]], list[str]]:
    """INIT, a plausibility HOLD (the EE gyro at its rail for longer than IMPLAUSIBLE_HOLD_S),
    then plausible frames until the initialization resumes: the board's SET_MODEs by tick."""
    url = fresh_url("lockstep-order")
    hold_frames = round(IMPLAUSIBLE_HOLD_S * 1e6 / PERIOD_US) + 3
    resume_frames = round(RESUME_S * 1e6 / PERIOD_US)
    board = LockstepBoard(url, split=split, saturated=range(20, 20 + hold_frames)).open()
    daemon = Daemon(url, load_config(None), logger=structlog.get_logger("test"),
                    clock="telemetry")
    events: list[str] = []
    daemon.event_listeners.append(lambda name, _: events.append(name))
    try:
        await daemon.start()
        init = asyncio.ensure_future(daemon.set_run_mode("init"))
        await board.run(20 + hold_frames + resume_frames + 20)
        await init
        assert daemon.run_mode == RunMode.INIT
    finally:
        await daemon.stop()
        board.close()
    return board.set_modes, events


async def test_a_plausibility_holds_resume_lands_on_the_same_tick_however_the_writes_split(
        monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr("host_daemon.policy.IMPLAUSIBLE_RESUME_INIT_S", RESUME_S)
    split, split_events = await _run(split=True)
    merged, _ = await _run(split=False)
    # INIT, the HOLD (twice: the second frame past IMPLAUSIBLE_HOLD_S still saw INIT), the
    # resumed INIT
    modes = [mode for _, mode in split]
    assert modes[0] == m.Mode.TORQUE and modes[-1] == m.Mode.TORQUE and m.Mode.HOLD in modes
    assert "implausible_hold_over" in split_events
    assert merged == split, (merged, split)

