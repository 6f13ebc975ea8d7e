"""Sessions for the differential test: a host, a crude plant and fault injection producing one
TickInput per tick, scripted (a schedule of events) or random (a seed)."""

from __future__ import annotations

import random
from collections import Counter
from dataclasses import dataclass, field

from protocol import messages as m
from protocol.base import Message
from protocol.framing import FrameEncoder, StreamDecoder, encode_frame
from tests.firmware_c.harness import TX_CAP, TickInput

PERIOD_US = 1000
#: an event: (tick, action, argument)
Event = tuple[int, str, object]


@dataclass
class Coverage:
    """What the board's TX and the injected input showed (counted on firmware_py's side)."""

    counts: Counter[str] = field(default_factory=Counter)

    def add(self, key: str, n: int = 1) -> None:
        self.counts[key] += n


class Session:
    """One session: host, plant, faults. `events` force actions at ticks; `rng` adds random
    ones when `chaos` > 0."""

    def __init__(self, seed: int, ticks: int, events: list[Event] | None = None,
                 chaos: float = 0.0, start_us: int = 5_000) -> None:
        self.rng = random.Random(seed)
        self.ticks = ticks
        self.events: dict[int, list[tuple[str, object]]] = {}
        for t, action, arg in events or []:
            self.events.setdefault(t, []).append((action, arg))
        self.chaos = chaos
        self.now = start_us
        self.host = FrameEncoder(self.rng.randrange(256))
        self.rx_decoder = StreamDecoder()
        self.tension = [300, 300, 300, 300]
        self.enc = [self.rng.randrange(-2**31, 2**31) for _ in range(4)]
        self.adc_mode = ["live"] * 4
        self.adc_hold = [0, 0, 0, 0]
        self.imu_stuck = [False, False]
        self.imu_hold: list[tuple[int, ...]] = [(0,) * 6, (0,) * 6]
        self.enc_frozen = False
        self.fault_line = False
        self.mode = int(m.Mode.BOOT)
        self.last_telemetry_seq = 0
        self.stream = False        # send setpoints / velocity commands every few ticks
        self.heartbeat = False
        self.session_open = False
        #: the host stops streaming until this tick (a watchdog expiry)
        self.pause_until = 0
        self.pending_rx = b""      # a frame split across ticks
        self.tx_room = TX_CAP
        self.cov = Coverage()
        #: the tick about to run (the driver advances it)
        self.tick = 0

    # host frames -----------------------------------------------------------------------------

    def frame(self, msg: Message) -> bytes:
        return self.host.encode(msg, check=False)

    def raw_frame(self, cls: type[Message], values: tuple[int, ...]) -> bytes:
        """A frame whose values may lie outside the wire range (the encoding must hold them)."""
        msg = cls.from_values(values)
        frame = encode_frame(msg, self.host.seq, check=False)
        self.host.seq = (self.host.seq + 1) & 0xFF
        return frame

    def hello(self) -> bytes:
        return self.frame(m.Hello(protocol_major=m.PROTOCOL_VERSION_MAJOR,
                                  protocol_minor=m.PROTOCOL_VERSION_MINOR,
                                  schema_hash=m.SCHEMA_HASH))

    def set_mode(self, mode: int) -> bytes:
        return self.frame(m.SetMode(mode=mode))

    def setpoint(self) -> bytes:
        r = self.rng
        if r.random() < 0.2:
            vals = [r.randrange(-32768, 32768) for _ in range(4)]  # clamped by the board
        else:
            vals = [r.randrange(0, 4000) for _ in range(4)]
        return self.frame(m.TorqueSetpoint(telemetry_seq=self.last_telemetry_seq,
                                           tendon_torque=vals))

    def velocity(self) -> bytes:
        r = self.rng
        vals = [r.randrange(-12000, 12000) for _ in range(4)]
        return self.frame(m.VelocityCommand(telemetry_seq=self.last_telemetry_seq,
                                            motor_velocity=vals))

    def set_parameters(self) -> bytes:
        r = self.rng
        d = dict(m.PARAMETER_DEFAULTS)
        for i, name in enumerate(m.SetParameters.FIELD_NAMES):
            lo, hi = m.PARAMETER_LIMITS[name]
            wire_lo, wire_hi = m.SetParameters.VALUE_MIN[i], m.SetParameters.VALUE_MAX[i]
            roll = r.random()
            if roll < 0.5:
                continue
            if roll < 0.85:
                d[name] = r.randint(lo, hi)
            else:
                # beyond the hardware limit, or beyond the wire range (both NACKed)
                d[name] = r.choice([min(hi + r.randint(1, 5), 0xFFFF), wire_lo - 1 if wire_lo
                                    else lo, wire_hi + 1 if wire_hi < 0x7FFF else hi])
        if r.random() < 0.1:
            d["pretension_floor"] = min(1000, d["torque_ceiling"] + 1)
        return self.frame(m.SetParameters(**d))

    def ping(self) -> bytes:
        return self.frame(m.Ping(token=self.rng.randrange(2**32)))

    def reset(self, good: bool) -> bytes:
        return self.frame(m.Reset(magic=m.RESET_MAGIC if good else 0xDEADBEEF))

    def malformed(self) -> bytes:
        r = self.rng
        kind = r.randrange(6)
        self.cov.add("malformed")
        frame = bytearray(self.set_mode(int(m.Mode.IDLE)) if r.random() < 0.5 else self.ping())
        if kind == 0:  # bad CRC
            frame[-1] ^= 0x5A
            return bytes(frame)
        if kind == 1:  # garbage
            return bytes(r.randrange(256) for _ in range(r.randrange(1, 40)))
        if kind == 2:  # a known id with a wrong length
            return bytes([0xA5, 3, 0, 0x43, 1, 2, 3, 0, 0])
        if kind == 3:  # an unknown id
            return bytes([0xA5, 1, 0, 0x7E, 1, 0, 0])
        if kind == 4:  # out of the wire range (SET_MODE 9), a board-to-host message
            return (self.raw_frame(m.SetMode, (9,))
                    + self.frame(m.Ack(command_id=0x43, command_seq=0)))
        return bytes([0xA5, 200, 0, 0x43])  # oversize length

    # the tick ----------------------------------------------------------------------------------

    def observe(self, tx: bytes) -> None:
        """What the host reads from the board: mode, telemetry seq, coverage."""
        cov = self.cov
        for seq, msg in self.rx_decoder.feed(tx):
            if isinstance(msg, m.Telemetry):
                self.mode = msg.mode
                self.last_telemetry_seq = seq
                if msg.status_flags & m.StatusFlag.TORQUE_CLAMPED:
                    cov.add("clamp")
                if msg.status_flags & m.StatusFlag.TX_OVERFLOW:
                    cov.add("tx_overflow")
                if msg.status_flags & m.StatusFlag.PONG_DROPPED:
                    cov.add("pong_dropped")
                if msg.status_flags & m.StatusFlag.MISSED_TICK:
                    cov.add("missed_tick")
                if msg.mode == m.Mode.FAULT and msg.fault_flags & m.FaultFlag.OVER_TENSION:
                    cov.add("over_tension_telemetry")
            elif isinstance(msg, m.FaultEvent):
                cov.add(f"fault_event_{m.FaultCode(msg.fault_code).name}")
                self.mode = msg.mode_after
            elif isinstance(msg, m.Nack):
                cov.add(f"nack_{m.Error(msg.error).name}")
            elif isinstance(msg, m.Ack):
                cov.add("ack")
                if msg.command_id == m.Reset.MSG_ID:
                    cov.add("reset")
                elif msg.command_id == m.Hello.MSG_ID:
                    self.session_open = True
            elif isinstance(msg, m.Pong):
                cov.add("pong")

    def apply(self, action: str, arg: object) -> bytes:
        """One scheduled or random action; the bytes it sends."""
        if action == "send":
            assert isinstance(arg, str)
            return self.send_named(arg)
        if action == "stream":
            self.stream = bool(arg)
        elif action == "pause":
            assert isinstance(arg, int)
            self.pause_until = self.tick + arg
        elif action == "repair":  # every injected fault goes away
            self.adc_mode = ["live"] * 4
            self.imu_stuck = [False, False]
            self.enc_frozen = False
            self.fault_line = False
            self.tension = [min(t, 3000) for t in self.tension]
        elif action == "heartbeat":
            self.heartbeat = bool(arg)
        elif action == "adc":
            assert isinstance(arg, tuple)
            ch, mode_ = arg
            self.adc_mode[ch] = mode_
            if mode_ == "stuck":
                self.adc_hold[ch] = self.adc_value(ch)
        elif action == "tension":
            assert isinstance(arg, tuple)
            ch, value = arg
            self.tension[ch] = value
        elif action == "imu_stuck":
            assert isinstance(arg, tuple)
            k, on = arg
            self.imu_stuck[k] = bool(on)
        elif action == "enc_frozen":
            self.enc_frozen = bool(arg)
        elif action == "fault_line":
            self.fault_line = bool(arg)
        elif action == "tx_room":
            assert isinstance(arg, int)
            self.tx_room = arg
        return b""

    def send_named(self, name: str) -> bytes:
        if name == "hello":
            return self.hello()
        if name.startswith("mode:"):
            return self.set_mode(int(m.Mode[name[5:]]))
        if name == "params":
            return self.set_parameters()
        if name == "ping":
            return self.ping()
        if name == "reset":
            return self.reset(True)
        if name == "bad_reset":
            return self.reset(False)
        if name == "malformed":
            return self.malformed()
        if name == "vel_const":  # a steady wind-out on every motor
            return self.frame(m.VelocityCommand(telemetry_seq=self.last_telemetry_seq,
                                                motor_velocity=[-3000] * 4))
        if name == "heartbeat":
            return self.frame(m.Heartbeat(telemetry_seq=self.last_telemetry_seq))
        raise ValueError(name)

    def random_actions(self, t: int) -> bytes:
        """The chaos host: what a confused or hostile host and a failing board might do."""
        r = self.rng
        p = self.chaos
        out = b""
        if r.random() < 0.02 * p:
            out += self.malformed()
        mode = self.mode
        if not self.session_open and r.random() < 0.02:
            out += self.hello()
        if (mode in (m.Mode.TORQUE, m.Mode.VELOCITY, m.Mode.INIT) and self.stream
                and r.random() < 0.004):
            self.pause_until = t + r.randint(50, 400)
        if mode in (m.Mode.FAULT, m.Mode.ESTOP) and r.random() < 0.03 * p:
            out += self.set_mode(int(m.Mode.IDLE))
        elif mode == m.Mode.IDLE and r.random() < 0.02 * p:
            out += self.set_mode(r.choice([int(m.Mode.TORQUE), int(m.Mode.VELOCITY),
                                           int(m.Mode.INIT), int(m.Mode.HOLD)]))
            self.stream = True
        elif r.random() < 0.003 * p:
            out += self.set_mode(r.randrange(9))
        if r.random() < 0.004 * p:
            out += self.set_parameters()
        if r.random() < 0.01 * p:
            out += self.ping()
        if r.random() < 0.0015 * p:
            out += self.reset(r.random() < 0.6)
        if r.random() < 0.0015 * p:
            out += self.hello()
        if r.random() < 0.004 * p:
            self.stream = not self.stream  # stopping is a watchdog expiry later
        if r.random() < 0.002 * p:
            self.heartbeat = not self.heartbeat
        if r.random() < 0.001 * p:
            ch = r.randrange(4)
            self.apply("adc", (ch, r.choice(["live", "live", "stuck", "rail0", "rail1"])))
        if r.random() < 0.004:  # a failed sensor comes back (a connector reseated)
            self.adc_mode[r.randrange(4)] = "live"
        if r.random() < 0.0005 * p:
            self.tension[r.randrange(4)] = r.choice([4500, 3900, 100])
        if r.random() < 0.001 * p:
            k = r.randrange(2)
            self.imu_stuck[k] = not self.imu_stuck[k]
        if r.random() < 0.001 * p:
            self.enc_frozen = not self.enc_frozen
        if r.random() < 0.001 * p:
            self.fault_line = not self.fault_line
        if r.random() < 0.002 * p:
            self.tx_room = r.choice([0, 20, 100, TX_CAP, TX_CAP])
        return out

    def adc_value(self, ch: int) -> int:
        mode = self.adc_mode[ch]
        if mode == "stuck":
            return self.adc_hold[ch]
        if mode == "rail0":
            return 0
        if mode == "rail1":
            return 4095
        v = 200 + (self.tension[ch] * 4) // 5 + self.rng.randint(-3, 3)
        return max(0, min(4095, v))

    def inputs(self, motor: list[int]) -> TickInput:
        """The next tick's input; `motor` is the last motor command the board gave."""
        r = self.rng
        t = self.tick
        out = b""
        for action, arg in self.events.get(t, []):
            out += self.apply(action, arg)
        if self.chaos:
            out += self.random_actions(t)
        if self.stream and t % 4 == 0 and t >= self.pause_until:
            if self.mode == m.Mode.TORQUE:
                out += self.setpoint()
            elif self.mode == m.Mode.VELOCITY:
                out += self.velocity()
            elif self.mode in (m.Mode.INIT, m.Mode.HOLD):
                out += self.frame(m.Heartbeat(telemetry_seq=self.last_telemetry_seq))
        if self.heartbeat and t % 20 == 0 and t >= self.pause_until:
            out += self.frame(m.Heartbeat(telemetry_seq=self.last_telemetry_seq))
        # split some frames across ticks (the decoder buffers them)
        out = self.pending_rx + out
        self.pending_rx = b""
        if len(out) > 3 and r.random() < 0.05:
            cut = r.randrange(1, len(out))
            out, self.pending_rx = out[:cut], out[cut:]
        # the plant
        for i in range(4):
            self.tension[i] = max(-100, min(4600, self.tension[i] + motor[i] // 400))
            if not self.enc_frozen:
                self.enc[i] = ((self.enc[i] + motor[i] // 1500 + r.choice((0, 0, 1, -1))
                                + 2**31) % 2**32) - 2**31
        # the clock: mostly on time, sometimes late or skipping ticks
        roll = r.random()
        step = PERIOD_US
        if roll < 0.01:
            step = PERIOD_US * r.randint(2, 6) + r.randrange(PERIOD_US)
        elif roll < 0.1:
            step = PERIOD_US + r.randint(-30, 30)
        early = b""
        early_us = 0
        if out and step > 1 and r.random() < 0.25:  # arrived between ticks: the idle-line IRQ
            early, out = out, b""
            early_us = (self.now + r.randrange(1, step)) & 0xFFFF_FFFF
            self.cov.add("idle_line_service")
        self.now = (self.now + step) & 0xFFFF_FFFF
        duration = 1500 if r.random() < 0.003 else r.randint(5, 80)
        imu = [tuple(r.randint(-2000, 2000) for _ in range(6)) for _ in range(2)]
        for k in range(2):
            if self.imu_stuck[k]:
                imu[k] = self.imu_hold[k]
            else:
                self.imu_hold[k] = imu[k]
        return TickInput(
            now_us=self.now, timer_us=(self.now, (self.now + duration) & 0xFFFF_FFFF),
            adc=(self.adc_value(0), self.adc_value(1), self.adc_value(2), self.adc_value(3)),
            enc=(self.enc[0], self.enc[1], self.enc[2], self.enc[3]),
            imu_ee=imu[0], imu_base=imu[1], fault_line=self.fault_line, rx=out,
            tx_room=self.tx_room, rx_early=early, early_us=early_us)

