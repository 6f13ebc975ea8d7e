"""The emulated board: `firmware_py` running on simulated hardware (the HAL over a `Plant`), or
`firmware_c` on the same HAL (`firmware="c"`: the Cortex-M4 ELF under unicorn; `"c-host"`: the
host build; `sim_board.firmware_c`).

`EmulatedBoard.step()` is one firmware tick followed by one plant step of the tick period. The
board's UART is two byte queues (`feed_rx`, `take_tx`) that `sim_board.uart` bridges to a pty
or a TCP socket and `sim_board.runner` paces in real time, free-running or in lockstep.
Ground truth (`truth()`) is reachable here and through the runner's truth file, never through
the serial protocol. The plant is whatever `sim_board.plant_api.Plant` a factory builds (by
default `sim_board.plant.ArmPlant`): the board uses nothing else of it.
"""

from __future__ import annotations

import math
import random
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from firmware_py.config import FirmwareConfig
from firmware_py.firmware import Firmware
from protocol import messages as m
from sim_board.base_c import make_flying_base
from sim_board.base_motion import BaseMotion, PushDisturbance
from sim_board.firmware_c import FIRMWARES, CFirmware, Target, make_target
from sim_board.flight_controller import FlightPath
from sim_board.flying_base import FlyingBase
from sim_board.fwc_build import calibration_defines
from sim_board.plant_api import Plant, PlantFactory, PlantTruth, load_plant_factory
from sim_board.plant_params import PlantParams, load_plant_params
from sim_board.uav_params import UavConfig

U32 = 0xFFFF_FFFF
#: the STM32's UART TX DMA buffer: frames that do not fit are dropped by the firmware
TX_QUEUE_BYTES = 1024


def board_uid_for_seed(seed: int) -> int:
    """The emulated board's default 32-bit id: a fixed bijective mix of the seed (murmur3's
    finaliser), so two seeds (mod 2**32) give two ids and a seed always the same one."""
    x = (seed ^ 0xAEC0_0001) & U32
    x ^= x >> 16
    x = (x * 0x85EB_CA6B) & U32
    x ^= x >> 13
    x = (x * 0xC2B2_AE35) & U32
    x ^= x >> 16
    return x


def parse_board_id(text: str) -> int:
    """`--board-id HEX` (with or without 0x) -> a uint32; ValueError otherwise."""
    try:
        value = int(text, 16)
    except ValueError:
        raise ValueError(f"board id {text!r} is not hexadecimal") from None
    if not 0 <= value <= U32:
        raise ValueError(f"board id {text!r} does not fit 32 bits")
    return value


#: the firmware's counters the board reports (BOARD_STATS), summed over resets by the runner
FIRMWARE_COUNTERS = ("pongs_sent", "pongs_dropped", "fault_episodes", "clears_refused")


@dataclass
class LinkFaults:
    """Byte-level damage on the serial link, both directions (probabilities per byte)."""

    drop: float = 0.0
    corrupt: float = 0.0
    #: extra latency of every byte, seconds (applied by the runner in real time)
    delay_s: float = 0.0
    #: a stall: no byte crosses until this board time (s)
    stall_until_s: float = -1.0
    #: an unplug (a pulled USB cable): the runner closes the port until this board time (s)
    #: and opens a new one at the same path; no byte crosses meanwhile (it is also a stall)
    unplug_until_s: float = -1.0

    def validate(self) -> None:
        for name in ("drop", "corrupt"):
            v = getattr(self, name)
            if not 0.0 <= v <= 1.0:
                raise ValueError(f"link fault {name} must be within 0..1, got {v}")
        if self.delay_s < 0:
            raise ValueError("link delay must be >= 0")


@dataclass
class SensorFaults:
    """Sensor-level faults the HAL applies to what the firmware reads."""

    stuck_torque: dict[int, int] = field(default_factory=dict)   # channel -> frozen count
    noisy_torque: dict[int, int] = field(default_factory=dict)   # channel -> noise amplitude
    stuck_imu_ee: list[int] | None = None
    stuck_imu_base: list[int] | None = None
    fault_line: bool = False


class DirectedPush:
    """A push mostly along one horizontal direction (azimuth `dir_rad` in W): `amplitude_n`
    along it under the push's envelope, plus the random push's wobble at a third of its size;
    zero exactly where the push is zero."""

    def __init__(self, push: PushDisturbance, amplitude_n: float, dir_rad: float) -> None:
        self.push = push
        self.amplitude_n = amplitude_n
        self.ux, self.uy = math.cos(dir_rad), math.sin(dir_rad)

    def force_at(self, t_s: float) -> tuple[float, float, float]:
        p = self.push
        u = t_s - p.start_s
        if u <= 0.0 or u >= p.duration_s:
            return (0.0, 0.0, 0.0)
        env = min(1.0, u, p.duration_s - u) * self.amplitude_n
        w = p.force_at(t_s)
        return (env * self.ux + w[0] / 3, env * self.uy + w[1] / 3, w[2] / 3)


class SimHal:
    """The HAL of `firmware_py.hal.Hal` on a `Plant`."""

    def __init__(self, board: EmulatedBoard) -> None:
        self._board = board
        self.motor_velocity_mrad_s = [0, 0, 0, 0]
        self.motors_enabled = True
        self.rx = bytearray()
        self.tx: deque[bytes] = deque()
        self.tx_bytes = 0
        self.reset_requested = False

    # Hal ---------------------------------------------------------------------------------------
    def now_us(self) -> int:
        b = self._board
        if b.wall_clock_tick_timer:
            # real time: the board clock is the wall clock (a free-running timer), so a frame
            # handled between ticks (the UART interrupt) is stamped when it arrived
            return ((time.perf_counter_ns() - b.wall_start_ns) // 1000 + b.wall_offset_us) & U32
        return b.time_us & U32

    def tick_timer_us(self) -> int:
        if self._board.wall_clock_tick_timer:
            return (time.perf_counter_ns() // 1000) & U32
        return self._board.time_us & U32

    def read_torque_adc(self) -> list[int]:
        counts = self._board.plant.read_torque_adc_counts()
        faults = self._board.sensor_faults
        if faults.stuck_torque or faults.noisy_torque:
            rng = self._board.fault_rng
            for ch, value in faults.stuck_torque.items():
                counts[ch] = value
            for ch, amp in faults.noisy_torque.items():
                counts[ch] = min(4095, max(0, counts[ch] + rng.randint(-amp, amp)))
        return counts

    def read_encoders(self) -> list[int]:
        return self._board.plant.read_encoder_counts()

    def read_imu_ee(self) -> list[int]:
        stuck = self._board.sensor_faults.stuck_imu_ee
        if stuck is not None:
            return list(stuck)
        return self._board.plant.read_imu_ee_raw()

    def read_imu_base(self) -> list[int]:
        stuck = self._board.sensor_faults.stuck_imu_base
        if stuck is not None:
            return list(stuck)
        return self._board.plant.read_imu_base_raw()

    def set_motor_velocity(self, velocity_mrad_s: list[int]) -> None:
        self.motor_velocity_mrad_s = list(velocity_mrad_s)

    def set_motors_enabled(self, enabled: bool) -> None:
        self.motors_enabled = enabled

    def uart_read(self) -> bytes:
        if not self.rx:
            return b""
        data = bytes(self.rx)
        self.rx.clear()
        return data

    def tx_room(self) -> int:
        """Bytes the TX queue takes now (firmware_c's mailbox is told before each call)."""
        return TX_QUEUE_BYTES - self.tx_bytes

    def uart_write(self, data: bytes) -> bool:
        if self.tx_bytes + len(data) > TX_QUEUE_BYTES:
            return False
        self.tx.append(data)
        self.tx_bytes += len(data)
        return True

    def fault_line(self) -> bool:
        return self._board.sensor_faults.fault_line

    def reset_cause(self) -> int:
        return self._board.reset_cause

    def request_reset(self) -> None:
        self.reset_requested = True

    def board_uid(self) -> int:
        return self._board.board_uid


class EmulatedBoard:
    """The firmware, its HAL and the plant, stepped one tick at a time."""

    def __init__(
        self,
        plant_params: PlantParams | None = None,
        *,
        seed: int = 0,
        tick_rate_hz: int = 1000,
        lockstep: bool = False,
        wall_clock_tick_timer: bool = False,
        base_motion: BaseMotion | None = None,
        board_uid: int | None = None,
        plant_factory: PlantFactory | None = None,
        firmware: str = "py",
    ) -> None:
        if firmware not in FIRMWARES:
            raise ValueError(f"firmware must be one of {', '.join(FIRMWARES)}, got {firmware!r}")
        #: which firmware runs: py (firmware_py), c (the ELF under unicorn), c-host
        self.firmware_kind = firmware
        self._c_target: Target | None = None
        if tick_rate_hz < 1 or 1_000_000 % tick_rate_hz:
            raise ValueError("tick_rate_hz must divide 1 000 000 (e.g. 500, 1000, 2000)")
        self.params = plant_params or load_plant_params()
        self.seed = seed
        self.tick_rate_hz = tick_rate_hz
        self.period_us = 1_000_000 // tick_rate_hz
        self.dt_s = self.period_us * 1e-6
        self.lockstep = lockstep
        self.wall_clock_tick_timer = wall_clock_tick_timer
        self.wall_start_ns = time.perf_counter_ns()
        self.wall_offset_us = 0
        #: the UAV's attitude profile; None keeps the base level and still (the fast path)
        self.base_motion = base_motion
        #: the flying base (quadrotor + flight controller, `fly()`); None: a fixed base
        self.flying_base: FlyingBase | None = None
        #: the UAV's attitude is sampled every 10 ms (its motion is far slower than that)
        self._base_every = max(1, tick_rate_hz // 100)
        #: BOARD_INFO's board_id: given, or derived from the seed (nothing random per boot)
        self.board_uid = board_uid_for_seed(seed) if board_uid is None else board_uid & U32
        factory = plant_factory if plant_factory is not None else load_plant_factory()
        self.plant: Plant = factory(self.params, seed)
        self.time_us = 0
        self.ticks = 0
        self.resets = 0
        self.reset_cause = int(m.ResetCause.POWER_ON)
        self.link_faults = LinkFaults()
        self.sensor_faults = SensorFaults()
        self.fault_rng = random.Random(seed ^ 0x5EED)
        self.disturbance: PushDisturbance | DirectedPush | None = None
        self.link_stats = {"rx_dropped": 0, "rx_corrupted": 0, "tx_dropped": 0,
                           "tx_corrupted": 0}
        self._rx_delayed: deque[tuple[float, bytes]] = deque()
        self._tx_delayed: deque[tuple[float, bytes]] = deque()
        self.hal = SimHal(self)
        self.firmware: Firmware | CFirmware = self._boot()

    # firmware ------------------------------------------------------------------------------
    def firmware_config(self) -> FirmwareConfig:
        """The calibration page: nominal sensor constants (the true errors stay in the plant)."""
        p = self.params
        gain_q16 = round(1e4 / p.torque_adc_counts_per_nm * 65536)
        offset = round(p.torque_adc_zero_counts)
        extra = int(m.CapabilitiesFlag.LOCKSTEP) if self.lockstep else 0
        return FirmwareConfig(
            tick_rate_hz=self.tick_rate_hz,
            torque_offset_counts=(offset, offset, offset, offset),
            torque_gain_q16=(gain_q16, gain_q16, gain_q16, gain_q16),
            encoder_mrad_per_count_q16=round(2 * math.pi * 1000 / p.encoder_counts_per_rev
                                             * 65536),
            extra_capabilities=extra,
        )

    def _boot(self) -> Firmware | CFirmware:
        self.hal.reset_requested = False
        self.hal.rx.clear()
        self.hal.motors_enabled = True
        if self.firmware_kind == "py":
            return Firmware(self.hal, self.firmware_config())
        if self._c_target is None:  # built (cached) and loaded once; every boot reuses it
            self._c_target = make_target(self.firmware_kind,
                                         calibration_defines(self.firmware_config()))
        return CFirmware(self.hal, self._c_target, wall_clock=self.wall_clock_tick_timer)

    def reset(self, cause: int = m.ResetCause.POWER_ON) -> None:
        """Reboots the MCU (the plant keeps its state: the arm does not teleport)."""
        self.reset_cause = int(cause)
        self.resets += 1
        self.hal.motor_velocity_mrad_s = [0, 0, 0, 0]
        self.firmware = self._boot()

    def fly(self, cfg: UavConfig | None = None, path: FlightPath | None = None,
            impl: str | None = None) -> FlyingBase:
        """Puts the arm under a flying base (`aecom-board --base flying`): from now on every
        plant step also steps the quadrotor and its flight controller, and the base's motion
        feeds the arm (it replaces `base_motion`). Starts in hover (uav_params' start height).
        `impl`: py, c or auto (`sim_board.base_c.make_flying_base`; None: $AECOM_BASE_IMPL)."""
        self.flying_base = make_flying_base(self.plant, cfg, path=path, impl=impl)
        self.base_motion = None
        return self.flying_base

    def firmware_counters(self) -> dict[str, int]:
        """The running firmware's safety counters since its boot (PONGs, fault episodes,
        refused clears) and whether it is locked out."""
        fw = self.firmware
        out = {name: int(getattr(fw, name)) for name in FIRMWARE_COUNTERS}
        out["lockout"] = int(fw.mode == m.Mode.LOCKOUT)
        return out

    # the UART ----------------------------------------------------------------------------
    def feed_rx(self, data: bytes) -> None:
        """Bytes from the host, through the link faults."""
        lf = self.link_faults
        if lf.stall_until_s > self.time_s:
            self.link_stats["rx_dropped"] += len(data)
            return
        if lf.drop or lf.corrupt:
            data = self._damage(data, "rx")
        if lf.delay_s > 0 or self._rx_delayed:
            self._rx_delayed.append((self.time_s + lf.delay_s, data))
            return
        self.hal.rx += data

    def take_tx(self, max_bytes: int | None = None) -> bytes:
        """Bytes to the host (at most max_bytes; the rest stays queued), through the faults."""
        hal = self.hal
        out = bytearray()
        while hal.tx and (max_bytes is None or len(out) + len(hal.tx[0]) <= max_bytes):
            frame = hal.tx.popleft()
            hal.tx_bytes -= len(frame)
            out += frame
        if max_bytes is not None and hal.tx and len(out) < max_bytes:
            # part of the next frame fits: send it, keep the rest at the head of the queue
            frame = hal.tx.popleft()
            cut = max_bytes - len(out)
            out += frame[:cut]
            hal.tx.appendleft(frame[cut:])
            hal.tx_bytes -= cut
        lf = self.link_faults
        data = bytes(out)
        if data and lf.stall_until_s > self.time_s:
            self.link_stats["tx_dropped"] += len(data)
            data = b""
        if data and (lf.drop or lf.corrupt):
            data = self._damage(data, "tx")
        if lf.delay_s > 0 or self._tx_delayed:
            if data:
                self._tx_delayed.append((self.time_s + lf.delay_s, data))
            now = self.time_s
            due = bytearray()
            while self._tx_delayed and self._tx_delayed[0][0] <= now:
                due += self._tx_delayed.popleft()[1]
            return bytes(due)
        return data

    def _damage(self, data: bytes, side: str) -> bytes:
        lf = self.link_faults
        rng = self.fault_rng
        out = bytearray()
        for b in data:
            if lf.drop and rng.random() < lf.drop:
                self.link_stats[f"{side}_dropped"] += 1
                continue
            if lf.corrupt and rng.random() < lf.corrupt:
                b ^= 1 << rng.randrange(8)
                self.link_stats[f"{side}_corrupted"] += 1
            out.append(b)
        return bytes(out)

    # time ----------------------------------------------------------------------------------
    @property
    def time_s(self) -> float:
        return self.time_us * 1e-6

    def service_uart(self) -> None:
        """Handles received frames between ticks (the UART's idle-line interrupt)."""
        self.firmware.service_uart()

    def step(self, n: int = 1) -> None:
        """n firmware ticks, each followed by one plant step of the tick period."""
        for _ in range(n):
            self.tick_firmware()
            self.advance_plant()

    def tick_firmware(self) -> None:
        """The firmware's half of a tick (its frames are queued for the UART when it returns,
        so a real-time runner can start sending them before the plant's half, as a UART's DMA
        starts sending while the MCU goes on)."""
        hal = self.hal
        if self._rx_delayed:
            now = self.time_s
            while self._rx_delayed and self._rx_delayed[0][0] <= now:
                hal.rx += self._rx_delayed.popleft()[1]
        self.firmware.tick()
        if hal.reset_requested:
            self.reset(m.ResetCause.COMMAND)

    def advance_plant(self) -> None:
        """The world's half of a tick: the plant moves one tick period under the motors'
        commands; the board clock advances."""
        hal = self.hal
        v = hal.motor_velocity_mrad_s if hal.motors_enabled else (0, 0, 0, 0)
        base = None
        if self.disturbance is not None:
            self._apply_disturbance()
        if self.flying_base is not None:
            base = self.flying_base.step(self.dt_s, self.plant)
        elif self.base_motion is not None and self.ticks % self._base_every == 0:
            base = self.base_motion.state(self.time_s)
        self.plant.step(self.dt_s, [x * 1e-3 for x in v], base)
        self.time_us += self.period_us
        self.ticks += 1

    def skip(self, n_ticks: int) -> None:
        """Time passes for n ticks without the firmware running (a late timer interrupt in real
        time): the plant moves on under the last motor command; the firmware sees the gap."""
        if n_ticks <= 0:
            return
        hal = self.hal
        v = hal.motor_velocity_mrad_s if hal.motors_enabled else (0, 0, 0, 0)
        base = None
        fb = self.flying_base
        if fb is not None:  # the UAV does not skip: it flies the n ticks at its own rate
            for _ in range(n_ticks):
                base = fb.step(self.dt_s, self.plant) or base
            base = fb.state
        self.plant.step(self.dt_s * n_ticks, [x * 1e-3 for x in v], base)
        self.time_us += self.period_us * n_ticks

    def _apply_disturbance(self) -> None:
        d = self.disturbance
        assert d is not None
        force = d.force_at(self.time_s)
        if any(force):
            self.plant.set_disturbance(force_n=force, frame="W")
        else:
            self.plant.clear_disturbance()
        if self.flying_base is not None:  # the push reaches the UAV through the arm
            self.flying_base.set_push(force)

    def set_initial_condition(self, bend_rad: float, bend_phi_rad: float,
                              slack_m: list[float]) -> None:
        """The arm bent by `bend_rad` toward `bend_phi_rad` (evenly over the joints) with
        tendon i `slack_m[i]` slack in that pose, before the first tick (the motor angles take
        up the difference: the firmware zeroes its encoders at boot). Needs a plant with
        `set_joint_state`, `set_motor_angles` and an `ArmModel` (`model`); ValueError else."""
        plant: Any = self.plant
        model = getattr(plant, "model", None)
        if model is None or not hasattr(plant, "set_joint_state"):
            raise ValueError("this plant has no initial-condition support (needs ArmPlant)")
        n = model.n
        q = np.zeros(2 * n)
        q[0::2] = bend_rad / n * math.sin(bend_phi_rad) * -1.0
        q[1::2] = bend_rad / n * math.cos(bend_phi_rad)
        plant.set_joint_state(q)
        lengths = model.tendons(q).length_m
        straight = model.straight_tendon_length_m()
        rp = self.params.pulley_radius_m
        stretch = self.params.tendon_initial_stretch_m
        # s_i = L_i(q) - l0_i + rp * theta_i = -slack_i, with l0_i = straight - stretch_i
        plant.set_motor_angles([(straight - stretch[i] - lengths[i] - slack_m[i]) / rp
                                for i in range(4)])

    def truth(self) -> PlantTruth:
        """The simulator's ground truth (the paper's VICON)."""
        return self.plant.truth()

    # fault injection -----------------------------------------------------------------------
    def inject(self, kind: str, **args: float) -> None:
        """Applies one fault now. Kinds: drop, corrupt, delay, stall_link, unplug, reset,
        stuck_torque, noisy_torque, stuck_imu, snap, motor_stall, fault_line, disturbance,
        payload."""
        channel = int(args.get("channel", 0))
        if kind in ("drop", "corrupt"):
            setattr(self.link_faults, kind, float(args.get("p", 0.01)))
        elif kind == "delay":
            self.link_faults.delay_s = float(args.get("s", 0.01))
        elif kind == "stall_link":
            self.link_faults.stall_until_s = self.time_s + float(args.get("s", 0.2))
        elif kind == "unplug":
            # the port itself disappears (sim_board.runner closes it and opens a new one at
            # the same --link path when the time is up); in-process it is a stall of s
            until = self.time_s + float(args.get("s", 2.0))
            self.link_faults.unplug_until_s = until
            self.link_faults.stall_until_s = max(self.link_faults.stall_until_s, until)
        elif kind == "reset":
            self.reset(int(args.get("cause", m.ResetCause.BROWNOUT)))
        elif kind == "stuck_torque":
            self.sensor_faults.stuck_torque[channel] = int(
                args.get("count", self.plant.read_torque_adc_counts()[channel]))
        elif kind == "noisy_torque":
            self.sensor_faults.noisy_torque[channel] = int(args.get("amplitude", 200))
        elif kind == "stuck_imu":
            which = "ee" if int(args.get("base", 0)) == 0 else "base"
            sample = self.hal.read_imu_ee() if which == "ee" else self.hal.read_imu_base()
            setattr(self.sensor_faults, f"stuck_imu_{which}", sample)
        elif kind == "snap":
            self.plant.snap_tendon(channel)
        elif kind == "motor_stall":
            self.plant.stall_motor(channel, bool(args.get("on", 1)))
        elif kind == "fault_line":
            self.sensor_faults.fault_line = bool(args.get("on", 1))
        elif kind == "disturbance":
            push = PushDisturbance(
                seed=self.seed, start_s=self.time_s, duration_s=float(args.get("s", 30.0)),
                amplitude_n=float(args.get("n", 1.5)))
            self.disturbance = (push if "dir" not in args else
                                DirectedPush(push, float(args.get("n", 1.5)),
                                             math.radians(float(args["dir"]))))
        elif kind == "payload":
            self.plant.set_payload(float(args.get("kg", 0.26)))
        else:
            raise ValueError(f"unknown fault {kind!r} (see sim_board.board.FAULT_KINDS)")
        self.link_faults.validate()


FAULT_KINDS = ("drop", "corrupt", "delay", "stall_link", "unplug", "reset", "stuck_torque",
               "noisy_torque", "stuck_imu", "snap", "motor_stall", "fault_line", "disturbance",
               "payload")
