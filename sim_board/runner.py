"""Clocks of the emulated board: real time, free-running, lockstep; and the truth file.

- real time: one tick per period of the wall clock, sleeping (in `select`, so host bytes are
  taken as they arrive) to absolute deadlines; a deadline missed by more than a period is
  skipped, not caught up in a burst: the plant moves on and the firmware sees the late tick.
  Bytes to the host are paced at the baud rate (8N1: 10 bits a byte), so a telemetry rate the
  line cannot carry fills the board's TX queue and shows as TX_OVERFLOW, as on a cable.
- fast: ticks as fast as the machine allows, no pacing.
- lockstep (as PX4 SITL does it): the board advances past tick t + D only once the host has
  answered the TELEMETRY frame sent at tick t (a command naming its sequence number), so a run
  with the real daemon is deterministic for a seed and as fast as both sides allow. D (the
  answer ticks, `lockstep_answer_ticks`) is when a real link could deliver the answer: the
  72-byte frame and the 15-byte TORQUE_SETPOINT answering it take (72 + 15) * 10 bits / baud
  on the wire (0.94 ms at 921 600 baud), and the real board's USB CDC-ACM port adds up to a
  1 ms full-speed frame each way (`LINK_LATENCY_US`), so D = 1 + ceil((wire time + link
  latency) * tick rate), capped at the ticks per telemetry period so an answer is applied
  before the next telemetry leaves: 4 at the defaults (2 for a bare UART at 921 600 baud,
  `--lockstep-answer-ticks 2`; 1, the answer at the very next tick, no cable can do). Ticks
  t + 1 .. t + D - 1 run without reading host bytes; host bytes are read only while the clock
  waits for an answer (or for the first host), so a command is handled at tick t + D,
  whenever it was written. If no answer comes within `lockstep_timeout_s` of wall time the
  board advances to its next telemetry anyway, so a board without a host (or behind a lossy
  link that ate the telemetry or its answer) still lives (slowly); it does not wait again
  until it has sent that next telemetry. Its clock starts when a host first speaks (t = 0 is
  the host's first bytes, whenever it connects).

The `unplug` fault (a pulled USB cable) is carried out here: the port (pty master and slave,
or the TCP server and its connection) is closed, so the host's end hangs up and its reads
fail (EOF or EIO on a pty, which pyserial raises as SerialException), the
board keeps ticking with nothing crossing (its watchdog puts it in HOLD; in lockstep it runs
free, as no host can answer), and when the time is up a new port appears at the same `--link`
path (or TCP address). Each unplug and replug is one JSON line on stderr, and when the run
ends `final_stats()` (the board's own counters: link damage, the firmware decoder's
rejections, the firmware's safety counters (PONGs sent and dropped, fault episodes, refused
clears, lockouts) summed over resets, TCP clients refused) is printed there too, so a host
can check that every loss was counted on both sides.
"""

from __future__ import annotations

import json
import select
import sys
import time
from pathlib import Path
from typing import IO, Any

from protocol import messages as m
from protocol.truth import TruthRecord, truth_line
from sim_board.board import FIRMWARE_COUNTERS, EmulatedBoard
from sim_board.uart import UartPort

CLOCKS = ("realtime", "fast", "lockstep")
#: the bytes a lockstep cycle puts on the wire: a TELEMETRY frame and the TORQUE_SETPOINT
#: answering it
LOCKSTEP_WIRE_BYTES = (m.Telemetry.PAYLOAD_SIZE + m.TorqueSetpoint.PAYLOAD_SIZE
                       + 2 * m.FRAME_OVERHEAD)


def telemetry_divider(tick_rate_hz: int, telemetry_rate_hz: int | None = None) -> int:
    """Ticks per telemetry period, as the firmware computes it (ceil; at least 1)."""
    rate = telemetry_rate_hz or m.PARAMETER_DEFAULTS["telemetry_rate_hz"]
    return max(1, -(-tick_rate_hz // rate))


#: the link's latency beyond the wire time, both directions together: the real board's
#: /dev/ttyACM0 is USB CDC-ACM, whose full-speed bulk transfers move in 1 ms frames, so each
#: direction waits up to one frame (an assumption for a typical host controller; a bare UART
#: has none: `--lockstep-answer-ticks` sets D directly)
LINK_LATENCY_US = 2 * 1000


def wire_answer_ticks(tick_rate_hz: int, baud: int, divider: int,
                      link_latency_us: int = LINK_LATENCY_US) -> int:
    """Lockstep's default D: 1 + ceil((wire time + link latency) * tick rate), the wire time
    being a TELEMETRY frame and its TORQUE_SETPOINT answer at 8N1 (10 bits a byte), the link
    latency `LINK_LATENCY_US`; capped at `divider`. In integers: 4 at 1 kHz and 921 600 baud
    (0.94 ms + 2 ms)."""
    num = LOCKSTEP_WIRE_BYTES * 10 * tick_rate_hz * 1_000_000 \
        + link_latency_us * tick_rate_hz * baud
    return min(divider, 1 + -(-num // (baud * 1_000_000)))


def truth_record(board: EmulatedBoard) -> TruthRecord:
    """One line of the truth file (`protocol.truth`'s schema): the simulator's VICON, SI units."""
    # the fields of board.truth() the file holds, bit for bit (a plug-in plant without it: all)
    pose = getattr(board.plant, "truth_pose", None)
    t = pose() if pose is not None else board.truth()
    fb = board.flying_base
    uav = fb.quad.base_state() if fb is not None else None
    return {
        "t_s": round(board.time_s, 6),
        "theta_rad": t.theta_rad, "phi_rad": t.phi_rad,
        "ee_pos_b_m": t.ee_pos_b_m.tolist(), "ee_quat_b_wxyz": t.ee_quat_b_wxyz.tolist(),
        "ee_pos_w_m": t.ee_pos_w_m.tolist(), "ee_quat_w_wxyz": t.ee_quat_w_wxyz.tolist(),
        "joint_angles_rad": t.joint_angles_rad.tolist(), "tension_n": t.tension_n.tolist(),
        "slack": t.slack.tolist(), "payload_kg": t.payload_kg,
        "mode": int(board.firmware.mode), "resets": board.resets,
        "uav_pos_w_m": list(uav.pos_w_m) if uav is not None else None,
        "uav_quat_w_wxyz": list(uav.quat_wv_wxyz) if uav is not None else None,
        "uav_rotor_thrust_n": list(fb.quad.thrust_n) if fb is not None else None,
    }


class BoardRunner:
    """Runs an EmulatedBoard behind a UART port with one of the clocks."""

    def __init__(self, board: EmulatedBoard, port: UartPort, *, clock: str = "realtime",
                 baud: int = 921600, lockstep_timeout_s: float = 1.0,
                 truth_path: Path | None = None, truth_rate_hz: float = 50.0,
                 scheduled_faults: list[tuple[float, str, dict[str, float]]] | None = None,
                 mavlink: Any = None, lockstep_answer_ticks: int | None = None) -> None:
        if clock not in CLOCKS:
            raise ValueError(f"clock must be one of {CLOCKS}, got {clock!r}")
        if baud <= 0:
            raise ValueError("baud must be > 0")
        divider = int(getattr(board.firmware, "telemetry_divider", 0)) \
            or telemetry_divider(board.tick_rate_hz)
        if lockstep_answer_ticks is not None and not 1 <= lockstep_answer_ticks <= divider:
            raise ValueError(f"lockstep_answer_ticks must be 1..{divider} (the ticks per "
                             f"telemetry period), got {lockstep_answer_ticks}")
        #: lockstep: the answer to the telemetry of tick t is awaited before tick t + D (D is
        #: capped at the firmware's telemetry divider of the moment)
        self.answer_ticks = lockstep_answer_ticks or wire_answer_ticks(board.tick_rate_hz, baud,
                                                                       divider)
        #: lockstep: the last telemetry seen sent, (firmware, its seq), the board's tick count
        #: before the tick that sent it, and the ticks between the last two (a firmware without
        #: a `telemetry_divider`, firmware_c, is capped at that)
        self._telemetry_key: tuple[object, int | None] = (board.firmware, None)
        self._telemetry_tick = 0
        self._telemetry_period_ticks = divider
        self.board = board
        self.port = port
        self.clock = clock
        self.bytes_per_s = baud / 10.0
        self.lockstep_timeout_s = lockstep_timeout_s
        self.truth_every = max(1, round(board.tick_rate_hz / truth_rate_hz))
        self._truth_file: IO[str] | None = truth_path.open("w") if truth_path else None
        self.faults = sorted(scheduled_faults or [], key=lambda f: f[0])
        #: the simulated flight controller's MAVLink link (sim_board.mavlink_fc.MavlinkFc):
        #: stepped after every tick, before the tick's bytes go to the serial port
        self.mavlink = mavlink
        self.missed_deadlines = 0
        self.stopped = False
        #: the port is closed by an `unplug` fault (until board time unplug_until_s)
        self.unplugged = False
        self.unplugs = 0
        #: lockstep: the telemetry whose answer the board gave up waiting for
        self._abandoned: tuple[object, int | None] | None = None
        #: decoder counters of firmware instances that a reset replaced
        self._fw = board.firmware
        self._decoder_before: dict[str, int] = {}
        self._firmware_before: dict[str, int] = {}
        self._lockouts_before = 0

    def stop(self) -> None:
        self.stopped = True

    def _after_tick(self, truth: bool = True) -> None:
        board = self.board
        if board.firmware is not self._fw:  # a reset: keep what the old firmware counted
            for k, v in self._fw.decoder.stats.as_dict().items():
                self._decoder_before[k] = self._decoder_before.get(k, 0) + v
            for name in FIRMWARE_COUNTERS:
                self._firmware_before[name] = (self._firmware_before.get(name, 0)
                                               + int(getattr(self._fw, name)))
            self._lockouts_before += int(self._fw.mode == m.Mode.LOCKOUT)
            self._fw = board.firmware
        while self.faults and self.faults[0][0] <= board.time_s:
            _, kind, args = self.faults.pop(0)
            board.inject(kind, **args)
        if board.link_faults.unplug_until_s > board.time_s:
            if not self.unplugged:
                self._unplug()
        elif self.unplugged:
            self._replug()
        if self.mavlink is not None:
            self.mavlink.step(board.time_s)
        if truth:
            self._write_truth()

    def _write_truth(self) -> None:
        board = self.board
        if self._truth_file is not None and board.ticks % self.truth_every == 0:
            self._truth_file.write(truth_line(truth_record(board)) + "\n")

    def _event(self, name: str, **fields: Any) -> None:
        print(json.dumps({"event": name, "t_s": round(self.board.time_s, 6),
                          "wall_time": time.time(), "monotonic": time.monotonic(), **fields}),
              file=sys.stderr, flush=True)

    def _unplug(self) -> None:
        self.port.unplug()
        self.unplugged = True
        self.unplugs += 1
        self._event("unplug", until_s=round(self.board.link_faults.unplug_until_s, 6))

    def _replug(self) -> None:
        self.port.replug()
        self.unplugged = False
        self._event("replug", url=self.port.url)

    def final_stats(self) -> dict[str, Any]:
        """The board's own counters at the end of the run (for `BOARD_STATS` on stderr)."""
        board = self.board
        decoder = dict(self._decoder_before)
        for k, v in board.firmware.decoder.stats.as_dict().items():
            decoder[k] = decoder.get(k, 0) + v
        firmware = board.firmware_counters()
        lockout_now = firmware.pop("lockout")
        for k, v in self._firmware_before.items():
            firmware[k] += v
        # lockouts: boots that ended in (or are in) LOCKOUT
        firmware["lockouts"] = self._lockouts_before + lockout_now
        return {"t_s": round(board.time_s, 6), "ticks": board.ticks, "resets": board.resets,
                "missed_deadlines": self.missed_deadlines, "unplugs": self.unplugs,
                "link_stats": dict(board.link_stats), "decoder": decoder,
                "firmware": firmware, "board_id": f"0x{board.board_uid:08X}",
                "port_dropped_tx_bytes": int(getattr(self.port, "dropped_tx_bytes", 0)),
                "tcp_refused_clients": int(getattr(self.port, "refused_clients", 0)),
                "mode": board.firmware.mode, "firmware_kind": board.firmware_kind,
                "lockstep_answer_ticks": self.answer_ticks if self.clock == "lockstep" else None,
                "firmware_fault": getattr(board.firmware, "fault_reason", None)}

    def _take_input(self) -> bool:
        if self.unplugged:
            return False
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
                if self.unplugged:
                    time.sleep(timeout)
                else:
                    select.select([port.fileno()], [], [], timeout)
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
            board.tick_firmware()
            # the UART starts sending what the tick queued (its telemetry) before the plant's
            # half of the tick, so the frame leaves when it is stamped, not a plant step later
            budget = min(max_budget, budget + (now - last_tx) * self.bytes_per_s)
            last_tx = now
            out = board.take_tx(int(budget))
            if out and not self.unplugged:
                budget -= port.write(out)
            board.advance_plant()
            self._after_tick()
            deadline += period

    def _link_clean(self) -> bool:
        """No link fault is active or due at this tick (bytes cross as written, at once)."""
        lf = self.board.link_faults
        now = self.board.time_s
        return not (self.unplugged or lf.drop or lf.corrupt or lf.delay_s > 0
                    or lf.stall_until_s > now - 1.0 or lf.unplug_until_s > now - 1.0
                    or self.board._tx_delayed or (self.faults and self.faults[0][0] <= now + 1.0))

    def _wait_for_host(self) -> None:
        """Lockstep: the clock starts when a host first speaks (its first bytes are handled at
        t = 0), so how long the host took to start does not move the run on the board's time
        axis; a board nobody talks to has nothing to step for."""
        while not self.stopped and not self.unplugged:
            select.select([self.port.fileno()], [], [], 0.05)
            if self._take_input():
                return

    def _answer_due(self, fw: Any) -> bool:
        """Lockstep: the tick about to run is the one the last telemetry's answer is awaited
        before (or a later one)."""
        divider = getattr(fw, "telemetry_divider", None) or self._telemetry_period_ticks
        return self.board.ticks - self._telemetry_tick >= min(self.answer_ticks, divider)

    def _note_telemetry(self, fw: Any, tick: int) -> None:
        """Lockstep, after a tick: remembers when the firmware last sent telemetry."""
        key = (fw, fw.last_telemetry_seq)
        if key != self._telemetry_key and fw.reply_pending:
            if key[0] is self._telemetry_key[0]:
                self._telemetry_period_ticks = max(1, tick - self._telemetry_tick)
            self._telemetry_key = key
            self._telemetry_tick = tick

    def _run_unpaced(self, duration_s: float | None) -> None:
        board, port = self.board, self.port
        lockstep = self.clock == "lockstep"
        waited_since: float | None = None
        if lockstep:
            self._wait_for_host()
        while not self._done(duration_s):
            fw = board.firmware
            if not fw.reply_pending:
                self._abandoned = None
            if not lockstep:
                self._take_input()
            elif fw.reply_pending and not self.unplugged \
                    and self._abandoned != (fw, fw.last_telemetry_seq) and self._answer_due(fw):
                # lockstep: host bytes are taken only here, while the clock waits for the
                # answer, so whenever they were written the board handles them at this tick
                self._take_input()
                board.service_uart()
                out = board.take_tx()  # answers to commands go out while the clock waits
                if out:
                    port.write(out)
                fw = board.firmware
                if fw.reply_pending:
                    now = time.monotonic()
                    if waited_since is None:
                        waited_since = now
                    left = self.lockstep_timeout_s - (now - waited_since)
                    if left > 0:
                        select.select([port.fileno()], [], [], min(0.05, left))
                        continue
                    # no answer: advance to the next telemetry without waiting again
                    self._abandoned = (fw, fw.last_telemetry_seq)
            waited_since = None
            tick = board.ticks
            if lockstep and self._link_clean():
                # the telemetry leaves as soon as the firmware's half of the tick has queued it:
                # the host works on it while the plant's half runs (the board reads the answer
                # only once it waits, so the order of events is the same)
                board.tick_firmware()
                out = board.take_tx()
                if out:
                    port.write(out)
                board.advance_plant()
            else:
                board.step(1)
            if lockstep:
                self._note_telemetry(board.firmware, tick)
            self._after_tick(truth=not lockstep)
            out = board.take_tx()
            if out and not self.unplugged:
                port.write(out)
            if lockstep:
                # the truth line of this tick is written while the host works on the
                # telemetry just sent (the two processes overlap on two cores)
                self._write_truth()
