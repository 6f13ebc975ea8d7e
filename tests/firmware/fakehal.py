"""A scriptable HAL for firmware unit tests: a clock the test advances, settable sensors,
and the UART as two byte buffers."""

from __future__ import annotations

from protocol.base import Message
from protocol.framing import FrameEncoder, StreamDecoder


class FakeHal:
    def __init__(self, period_us: int = 1000) -> None:
        self.t_us = 0
        self.period_us = period_us
        self.tick_cost_us = 30
        self._in_tick_t0 = 0
        self.adc = [205 + 40, 205 + 40, 205 + 40, 205 + 40]  # ~0.005 N*m above zero
        self.adc_noise = True
        #: channel -> a frozen ADC count (a stuck sensor), applied after the noise
        self.stuck: dict[int, int] = {}
        self.encoders = [0, 0, 0, 0]
        self.motor_moves = True
        self.imu_ee = [0, 0, 8192, 0, 0, 0]
        self.imu_base = [0, 0, 8192, 0, 0, 0]
        self.imu_noise = True
        self.motor_velocity = [0, 0, 0, 0]
        self.motors_enabled = True
        #: every set_motors_enabled call, in order
        self.enable_log: list[bool] = []
        self.rx = bytearray()
        self.tx = bytearray()
        self.tx_room = True
        self.fault = False
        self.cause = 0
        self.reset_requested = False
        self._n = 0
        self._imu_reads = 0
        self._frac = [0.0, 0.0, 0.0, 0.0]
        self.host = FrameEncoder()
        self.host_decoder = StreamDecoder()

    # --- Hal --------------------------------------------------------------------------------
    def now_us(self) -> int:
        return self.t_us & 0xFFFFFFFF

    def tick_timer_us(self) -> int:
        # first call of a tick returns the start, the second start + cost
        self._n += 1
        return (self.t_us + (self.tick_cost_us if self._n % 2 == 0 else 0)) & 0xFFFFFFFF

    def read_torque_adc(self) -> list[int]:
        if self.adc_noise:
            j = (self.t_us // self.period_us) % 3 - 1
            out = [a + j for a in self.adc]
        else:
            out = list(self.adc)
        for ch, count in self.stuck.items():
            out[ch] = count
        return out

    def read_encoders(self) -> list[int]:
        return list(self.encoders)

    def read_imu_ee(self) -> list[int]:
        self._imu_reads += 1
        j = self._imu_reads % 2 if self.imu_noise else 0
        return [v + j for v in self.imu_ee]

    def read_imu_base(self) -> list[int]:
        j = self._imu_reads % 2 if self.imu_noise else 0
        return [v + j for v in self.imu_base]

    def set_motor_velocity(self, velocity_mrad_s: list[int]) -> None:
        self.motor_velocity = list(velocity_mrad_s)

    def set_motors_enabled(self, enabled: bool) -> None:
        self.motors_enabled = enabled
        self.enable_log.append(enabled)

    def uart_read(self) -> bytes:
        data = bytes(self.rx)
        self.rx.clear()
        return data

    def uart_write(self, data: bytes) -> bool:
        if not self.tx_room:
            return False
        self.tx += data
        return True

    def fault_line(self) -> bool:
        return self.fault

    def reset_cause(self) -> int:
        return self.cause

    def request_reset(self) -> None:
        self.reset_requested = True

    def board_uid(self) -> int:
        return 0xAEC0_0001

    # --- test helpers -----------------------------------------------------------------------
    def send(self, msg: Message, *, check: bool = True) -> int:
        seq = self.host.seq
        self.rx += self.host.encode(msg, check=check)
        return seq

    def advance(self) -> None:
        """Moves the clock one period; motors move their encoders (4096 counts/rev)."""
        self.t_us += self.period_us
        if self.motor_moves:
            for i in range(4):
                # 4096 counts/rev: counts = v[mrad/s] * 1e-3 s * 4096 / (2 pi 1000 mrad)
                self._frac[i] += self.motor_velocity[i] * 4096
                step = int(self._frac[i] / 6283185.307)
                self.encoders[i] += step
                self._frac[i] -= step * 6283185.307

    def received(self) -> list[Message]:
        out = [msg for _, msg in self.host_decoder.feed(bytes(self.tx))]
        self.tx.clear()
        return out
