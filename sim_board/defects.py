"""Deliberately defective boards, to show that `aecom-conformance` catches what it claims to.

    aecom-board --defect no-watchdog              # the host watchdog never fires
    aecom-board --defect bad-seq --defect bad-crc # defects combine

Each defect wraps the real firmware from the outside (a subclass of `firmware_py`'s `Firmware`
and of its frame encoder, built by a subclass of `EmulatedBoard`); `firmware_py` itself has no
test hooks and stays what would be flashed.

- `no-watchdog`: the host watchdog never expires (no HOLD, no FAULT_EVENT WATCHDOG); the
  `watchdog` check fails.
- `bad-seq`: the TX frame counter skips a number every `SEQ_SKIP_EVERY` frames; `sequence`.
- `bad-crc`: every `CRC_CORRUPT_EVERY`-th frame goes out with a wrong CRC; `integrity`.
- `no-nack`: out-of-range commands are ACKed (and dropped) instead of NACK OUT_OF_RANGE;
  `out-of-range`.
"""

from __future__ import annotations

from typing import Any

from firmware_py.config import FirmwareConfig
from firmware_py.firmware import Firmware
from firmware_py.hal import Hal
from protocol import messages as m
from protocol.base import Message
from protocol.framing import FrameEncoder
from sim_board.board import EmulatedBoard
from sim_board.plant_params import PlantParams

#: bad-seq: one sequence number skipped after this many frames
SEQ_SKIP_EVERY = 97
#: bad-crc: one frame in this many has its CRC damaged
CRC_CORRUPT_EVERY = 50

DEFECTS: dict[str, str] = {
    "no-watchdog": "the host watchdog never fires",
    "bad-seq": f"the frame counter skips a number every {SEQ_SKIP_EVERY} frames",
    "bad-crc": f"one frame in {CRC_CORRUPT_EVERY} goes out with a wrong CRC",
    "no-nack": "out-of-range commands are ACKed instead of NACK OUT_OF_RANGE",
}


class DefectiveEncoder(FrameEncoder):
    """The firmware's TX framing with a counter that skips and/or CRCs that break."""

    def __init__(self, *, skip_every: int = 0, corrupt_every: int = 0) -> None:
        super().__init__()
        self.skip_every = skip_every
        self.corrupt_every = corrupt_every
        self.frames = 0

    def encode(self, msg: Message, *, check: bool = True) -> bytes:
        frame = super().encode(msg, check=check)
        self.frames += 1
        if self.skip_every and self.frames % self.skip_every == 0:
            self.seq = (self.seq + 1) & 0xFF  # the next frame's number is one too far
        if self.corrupt_every and self.frames % self.corrupt_every == 0:
            frame = frame[:-1] + bytes((frame[-1] ^ 0x5A,))
        return frame


class DefectiveFirmware(Firmware):
    """The reference firmware with the named defects."""

    def __init__(self, hal: Hal, config: FirmwareConfig | None, defects: frozenset[str]
                 ) -> None:
        super().__init__(hal, config)
        self.defects = defects
        if "bad-seq" in defects or "bad-crc" in defects:
            self.encoder = DefectiveEncoder(
                skip_every=SEQ_SKIP_EVERY if "bad-seq" in defects else 0,
                corrupt_every=CRC_CORRUPT_EVERY if "bad-crc" in defects else 0)

    def tick(self) -> None:
        if "no-watchdog" in self.defects:
            self._last_feed_us = self.hal.now_us()  # as if the host had just fed it
        super().tick()

    def _nack(self, msg_id: int, seq: int, error: int, detail: int = 0) -> None:
        if "no-nack" in self.defects and error == m.Error.OUT_OF_RANGE:
            self._send(m.Ack(command_id=msg_id, command_seq=seq))  # "fine", and drops it
            return
        super()._nack(msg_id, seq, error, detail)


class DefectiveBoard(EmulatedBoard):
    """An EmulatedBoard whose firmware (at every boot) has the named defects."""

    def __init__(self, defects: list[str] | frozenset[str], plant_params: PlantParams | None = None,
                 **kwargs: Any) -> None:
        unknown = set(defects) - set(DEFECTS)
        if unknown:
            raise ValueError(f"unknown defect(s) {', '.join(sorted(unknown))}; "
                             f"one of {', '.join(DEFECTS)}")
        self.defects = frozenset(defects)
        super().__init__(plant_params, **kwargs)

    def _boot(self) -> Firmware:
        super()._boot()  # the board's own boot housekeeping (the plain firmware is discarded)
        return DefectiveFirmware(self.hal, self.firmware_config(), self.defects)


def make_board(defects: list[str], plant_params: PlantParams | None = None,
               **kwargs: Any) -> EmulatedBoard:
    """The emulated board, defective if `defects` names any."""
    if defects:
        return DefectiveBoard(defects, plant_params, **kwargs)
    return EmulatedBoard(plant_params, **kwargs)
