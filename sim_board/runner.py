"""Clocks of the emulated board: real time, free-running, lockstep; and the truth file.

- real time: one tick per period of the wall clock, sleeping (in `select`, so host bytes are
  taken as they arrive) to absolute deadlines; a deadline missed by more than a period is
  skipped, not caught up in a burst: the plant moves on and the firmware sees the late tick.
  Bytes to the host are paced at the baud rate (8N1: 10 bits a byte), so a telemetry rate the
  line cannot carry fills the board's TX queue and shows as TX_OVERFLOW, as on a cable.
- fast: ticks as fast as the machine allows, no pacing.
- lockstep (as PX4 SITL does it): the board advances only once the host has answered the last
  TELEMETRY frame (a command naming its sequence number), so a run with the real daemon is
  deterministic for a seed and as fast as both sides allow. If no answer comes within
  `lockstep_timeout_s` of wall time the board advances to its next telemetry anyway, so a
  board without a host still lives (slowly).
"""

from __future__ import annotations

import json
import select
import time
from pathlib import Path
from typing import IO, Any

from sim_board.board import EmulatedBoard
from sim_board.uart import UartPort

CLOCKS = ("realtime", "fast", "lockstep")


def truth_record(board: EmulatedBoard) -> dict[str, Any]:
    """One line of the truth file: the simulator's VICON, SI units."""
    t = board.truth()
    return {
        "t_s": round(board.time_s, 6),
        "theta_rad": t.theta_rad, "phi_rad": t.phi_rad,
        "ee_pos_b_m": t.ee_pos_b_m.tolist(), "ee_quat_b_wxyz": t.ee_quat_b_wxyz.tolist(),
        "ee_pos_w_m": t.ee_pos_w_m.tolist(), "ee_quat_w_wxyz": t.ee_quat_w_wxyz.tolist(),
        "joint_angles_rad": t.joint_angles_rad.tolist(), "tension_n": t.tension_n.tolist(),
        "slack": t.slack.tolist(), "payload_kg": t.payload_kg,
        "mode": board.firmware.mode, "resets": board.resets,
    }


class BoardRunner:
    """Runs an EmulatedBoard behind a UART port with one of the clocks."""

    def __init__(self, board: EmulatedBoard, port: UartPort, *, clock: str = "realtime",
                 baud: int = 921600, lockstep_timeout_s: float = 1.0,
                 truth_path: Path | None = None, truth_rate_hz: float = 50.0,
                 scheduled_faults: list[tuple[float, str, dict[str, float]]] | None = None
                 ) -> None:
        if clock not in CLOCKS:
            raise ValueError(f"clock must be one of {CLOCKS}, got {clock!r}")
        if baud <= 0:
            raise ValueError("baud must be > 0")
        self.board = board
        self.port = port
        self.clock = clock
        self.bytes_per_s = baud / 10.0
        self.lockstep_timeout_s = lockstep_timeout_s
        self.truth_every = max(1, round(board.tick_rate_hz / truth_rate_hz))
        self._truth_file: IO[str] | None = truth_path.open("w") if truth_path else None
        self.faults = sorted(scheduled_faults or [], key=lambda f: f[0])
        self.missed_deadlines = 0
        self.stopped = False

    def stop(self) -> None:
        self.stopped = True

    def _after_tick(self) -> None:
        board = self.board
        while self.faults and self.faults[0][0] <= board.time_s:
            _, kind, args = self.faults.pop(0)
            board.inject(kind, **args)
        if self._truth_file is not None and board.ticks % self.truth_every == 0:
            self._truth_file.write(json.dumps(truth_record(board)) + "\n")

    def _take_input(self) -> bool:
        self.port.poll()
        data = self.port.read()
        if data:
            self.board.feed_rx(data)
        return bool(data)

    def run(self, duration_s: float | None = None) -> None:
        """Runs until `stop()` or until `duration_s` of board time has passed."""
        try:
            if self.clock == "realtime":
                self._run_realtime(duration_s)
            else:
                self._run_unpaced(duration_s)
        finally:
            if self._truth_file is not None:
                self._truth_file.close()

    def _done(self, duration_s: float | None) -> bool:
        return self.stopped or (duration_s is not None and self.board.time_s >= duration_s)

    def _run_realtime(self, duration_s: float | None) -> None:
        board, port = self.board, self.port
        period = board.dt_s
        fd = port.fileno()
        start = time.monotonic()
        board.wall_start_ns = time.perf_counter_ns()
        board.wall_offset_us = board.time_us
        deadline = start + period
        last_tx = start
        budget = 0.0
        max_budget = self.bytes_per_s * 0.005  # a UART FIFO's worth of burst, 5 ms of line
        while not self._done(duration_s):
            timeout = deadline - time.monotonic()
            if timeout > 0:
                fd = port.fileno()
                select.select([fd], [], [], timeout)
            if self._take_input():
                board.service_uart()  # the RX interrupt: commands are handled as they arrive
            now = time.monotonic()
            if now < deadline:
                continue
            late = int((now - deadline) // period)
            if late:
                self.missed_deadlines += late
                board.skip(late)
                deadline += late * period
            board.step(1)
            self._after_tick()
            deadline += period
            budget = min(max_budget, budget + (now - last_tx) * self.bytes_per_s)
            last_tx = now
            out = board.take_tx(int(budget))
            if out:
                budget -= port.write(out)

    def _run_unpaced(self, duration_s: float | None) -> None:
        board, port = self.board, self.port
        lockstep = self.clock == "lockstep"
        waited_since: float | None = None
        while not self._done(duration_s):
            self._take_input()
            fw = board.firmware
            if lockstep and fw.reply_pending:
                board.service_uart()
                out = board.take_tx()  # answers to commands go out while the clock waits
                if out:
                    port.write(out)
                if board.firmware.reply_pending:
                    now = time.monotonic()
                    if waited_since is None:
                        waited_since = now
                    if now - waited_since < self.lockstep_timeout_s:
                        select.select([port.fileno()], [], [], 0.05)
                        continue
            waited_since = None
            board.step(1)
            self._after_tick()
            out = board.take_tx()
            if out:
                port.write(out)
