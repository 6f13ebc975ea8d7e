"""qemu's input timing replayed in the differential harness (docs/firmware.md, "The qemu
board"): the checker's velocity-limit / slew-limit / out-of-range traffic reaches the board a
few bytes a tick (qemu's USART takes one byte per main-loop round trip, so frames arrive late
and split across ticks) while the board skips ticks in bursts (qemu not scheduled). firmware_c
and firmware_py stay bit-identical, and both behave as the spec says under that timing, which
is what the old checks misjudged: the slew ramp ends after its ticks *run* (later in board time
by the missed ticks), a frame sent before a command arrived still shows the previous command,
and TORQUE_CLAMPED is set in exactly the frames whose last_command_seq names a setpoint beyond
the ceiling."""

from __future__ import annotations

import random
from dataclasses import dataclass, replace

import pytest

from aecom.conformance.checks_motion import _ticks_run
from protocol import messages as m
from protocol.base import Message
from protocol.framing import StreamDecoder
from tests.firmware_c.harness import CBoard, Pair, TickInput, need
from tests.firmware_c.sessions import PERIOD_US, Session
from tests.firmware_c.test_differential import _describe, last_velocity

SAT = int(m.StatusFlag.VELOCITY_SATURATED)
CLAMPED = int(m.StatusFlag.TORQUE_CLAMPED)
#: slew-limit's step and slew (conformance checks_motion): 10 mrad/s per tick, 200 ticks
SLEW_LIMIT = 100
STEP_MRAD_S = 2000
RAMP_TICKS = STEP_MRAD_S // (SLEW_LIMIT * 100 // 1000)


class QemuTimedHost:
    """The checker's frames through a qemu-like receive path: queued, handed to the board
    0-3 bytes a tick; the board clock skipping ticks in bursts."""

    def __init__(self, seed: int) -> None:
        self.session = Session(seed=seed, ticks=0)
        self.rng = random.Random(seed)
        self.backlog = bytearray()
        self.now = 5_000

    def send(self, msg: Message) -> int:
        seq = self.session.host.next_seq()
        self.backlog += self.session.frame(msg)
        return seq

    def inputs(self, motor: list[int]) -> TickInput:
        inp = self.session.inputs(motor)  # the plant, the sensors (noisy), no host frames
        r = self.rng
        n = r.choice((0, 1, 1, 2, 2, 3))
        rx, self.backlog = bytes(self.backlog[:n]), self.backlog[n:]
        # qemu not scheduled now and then: 2-25 periods at once (a quarter of the ticks)
        step = PERIOD_US * (r.randint(2, 25) if r.random() < 0.03 else 1)
        self.now += step
        return replace(inp, now_us=self.now, timer_us=(self.now, self.now + 40), rx=rx,
                       rx_early=b"")


@dataclass
class Replay:
    """What the run showed: the telemetry, (board time, motor command) per tick, the seqs of
    the step commands and of the setpoints inside and beyond the ceiling, the bytes left."""

    tel: list[m.Telemetry]
    ramp: list[tuple[int, list[int]]]
    steps: list[int]
    inside: list[int]
    beyond: list[int]
    backlog: int


def _run(cboard: CBoard) -> Replay:
    host = QemuTimedHost(seed=16)
    pair = Pair(cboard, board_uid=0x0E405F4D)
    dec = StreamDecoder()
    tel: list[m.Telemetry] = []
    motor = [0, 0, 0, 0]
    d = dict(m.PARAMETER_DEFAULTS)
    script: dict[int, list[Message]] = {
        5: [m.Hello(protocol_major=m.PROTOCOL_VERSION_MAJOR,
                    protocol_minor=m.PROTOCOL_VERSION_MINOR, schema_hash=m.SCHEMA_HASH)],
        60: [m.SetParameters(**{**d, "slew_limit": SLEW_LIMIT})],
        120: [m.SetMode(mode=int(m.Mode.VELOCITY))]}
    steps: list[int] = []
    ramp: list[tuple[int, list[int]]] = []  # (board time, motor command) of the ticks
    inside: list[int] = []
    beyond: list[int] = []
    for t in range(2_400):
        for msg in script.get(t, []):
            host.send(msg)
        if 150 <= t < 900 and t % 20 == 0:
            steps.append(host.send(m.VelocityCommand(telemetry_seq=0,
                                                     motor_velocity=[-STEP_MRAD_S] * 4)))
        if t == 950:
            host.send(m.SetMode(mode=int(m.Mode.IDLE)))
            host.send(m.SetParameters(**d))
        if t == 1040:  # TORQUE fed by the setpoints from tick 1050 on (the watchdog)
            host.send(m.SetMode(mode=int(m.Mode.TORQUE)))
        if 1050 <= t < 1350 and t % 20 == 0:
            inside.append(host.send(m.TorqueSetpoint(
                telemetry_seq=0, tendon_torque=[d["pretension_floor"] + 500] * 4)))
        if 1350 <= t < 2350 and t % 20 == 0:
            beyond.append(host.send(m.TorqueSetpoint(telemetry_seq=0, tendon_torque=[32767] * 4)))
        inp = host.inputs(motor)
        py, c = pair.step(inp)
        if py != c:
            raise AssertionError(_describe(t, py, c))
        motor = last_velocity(py.motors, motor)
        ramp.append((inp.now_us, motor))
        tel += [x for _, x in dec.feed(py.tx) if isinstance(x, m.Telemetry)]
    return Replay(tel, ramp, steps, inside, beyond, len(host.backlog))


@pytest.mark.parametrize("target", ["host", "unicorn"])
def test_qemu_timing_is_bit_identical_and_as_the_spec_says(target: str) -> None:
    run = _run(CBoard(need(target), board_uid=0))
    tel, inside, beyond = run.tel, set(run.inside), set(run.beyond)
    assert run.backlog == 0
    # the step: t0 = the board time the first command arrived (its own report)
    first = run.steps[0]
    named = [t for t in tel if t.last_command_seq == first and t.last_command_age_us < 65535]
    assert named, "no frame names the first step command"
    t0 = named[0].board_time_us - named[0].last_command_age_us
    velocity = [t for t in tel if t.mode == int(m.Mode.VELOCITY)]
    before = [t for t in velocity if (t.board_time_us - t0) & 0xFFFF_FFFF >= 1 << 31]
    assert before and not any(t.status_flags & SAT for t in before)  # command 0 until then
    ran = _ticks_run(velocity, t0, 4)
    sat = [(t, n) for t, n in zip(velocity, ran, strict=True) if t.status_flags & SAT]
    last, last_ran = sat[-1]
    # the ramp: one step of the slew per tick run, RAMP_TICKS ticks, whatever the ticks
    # missed meanwhile (BRD-VEL-2 per tick, BRD-TICK-1), so later in board time
    moving = [(now, v) for now, v in run.ramp[:950] if v[0] < 0]
    changed = [now for (now, v), (_, prev) in zip(moving[1:], moving, strict=False)
               if v != prev]
    assert moving[0][1] == [-10] * 4 and len(changed) == RAMP_TICKS - 1
    assert changed[-1] - moving[0][0] > (RAMP_TICKS + 20) * PERIOD_US
    # the checker's count of the ticks run (a lower bound from the telemetry grid and the
    # missed ticks) is below the ramp's length at its last flag: that frame is not judged
    assert last_ran <= RAMP_TICKS, last_ran
    assert (last.board_time_us - t0) & 0xFFFF_FFFF > (RAMP_TICKS + 20) * 1000
    # the clamp: exactly in the frames naming a setpoint beyond the ceiling
    torque = [t for t in tel if t.mode == int(m.Mode.TORQUE)]
    on = [t for t in torque if t.last_command_seq in beyond]
    off = [t for t in torque if t.last_command_seq in inside]
    assert len(on) > 100 and len(off) > 30
    assert all(t.status_flags & CLAMPED for t in on)
    assert not any(t.status_flags & CLAMPED for t in off[3:])  # the floor's ramp-up aside
