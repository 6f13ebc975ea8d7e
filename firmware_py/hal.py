"""The HAL: the firmware's only way out (what the STM32 drivers would provide).

The firmware calls nothing else: no clock, no OS, no I-O but these. `sim_board` implements it
on simulated hardware; a port to C would implement it on the STM32's timers, ADC, DMA and
UART. Every value is an integer in the unit the method names.
"""

from __future__ import annotations

from typing import Protocol


class Hal(Protocol):
    """Board peripherals. All methods are non-blocking."""

    def now_us(self) -> int:
        """The board clock in microseconds, a free-running uint32 that wraps (TIM2 on the STM32)."""
        ...

    def tick_timer_us(self) -> int:
        """A free-running microsecond timer to measure the tick's own duration (DWT CYCCNT);
        uint32, wraps. May equal now_us() where the clock is simulated."""
        ...

    def read_torque_adc(self) -> list[int]:
        """The four torque-sensor channels T1..T4, 12-bit ADC counts 0..4095."""
        ...

    def read_encoders(self) -> list[int]:
        """The four motor encoders M1..M4 in counts since power-on, int32, wrapping."""
        ...

    def read_imu_ee(self) -> list[int]:
        """EE IMU registers: accel x, y, z then gyro x, y, z, raw int16 (MPU-6050 layout)."""
        ...

    def read_imu_base(self) -> list[int]:
        """Base IMU registers, same layout as read_imu_ee."""
        ...

    def set_motor_velocity(self, velocity_mrad_s: list[int]) -> None:
        """Commands the four motor drivers M1..M4 (mrad/s, positive winds the tendon in)."""
        ...

    def set_motors_enabled(self, enabled: bool) -> None:
        """Enables or cuts the motor drivers' power stage (e-stop)."""
        ...

    def uart_read(self) -> bytes:
        """The bytes received since the last call (the RX DMA ring), possibly empty."""
        ...

    def uart_write(self, data: bytes) -> bool:
        """Queues bytes for transmission; False (nothing queued) if the TX queue lacks room."""
        ...

    def fault_line(self) -> bool:
        """The hardware fault / e-stop input: True when asserted."""
        ...

    def reset_cause(self) -> int:
        """Why the MCU last started, as a `reset_cause` value of the catalogue (RCC->CSR)."""
        ...

    def request_reset(self) -> None:
        """Reboots the MCU after the current tick (NVIC_SystemReset)."""
        ...

    def board_uid(self) -> int:
        """A 32-bit unique id of the board (folded from the STM32's 96-bit UID)."""
        ...
