/* The HAL: the firmware's only way out, method for method firmware_py/hal.py.
 * Every value is an integer in the unit the function names; all calls are non-blocking.
 * The board (an STM32 port, or the host mailbox of firmware_c/hal_mailbox.c) defines them. */
#ifndef AECOM_FW_HAL_H
#define AECOM_FW_HAL_H

#include <stddef.h>
#include <stdint.h>

/* Hal.now_us: the board clock, free-running, wraps (TIM2). */
uint32_t hal_now_us(void);
/* Hal.tick_timer_us: a free-running us timer for the tick's own duration (DWT CYCCNT). */
uint32_t hal_tick_timer_us(void);
/* Hal.read_torque_adc: T1..T4, 12-bit ADC counts 0..4095. */
void hal_read_torque_adc(int32_t adc[4]);
/* Hal.read_encoders: M1..M4 in counts since power-on, int32, wrapping. */
void hal_read_encoders(int32_t enc[4]);
/* Hal.read_imu_ee: accel x, y, z then gyro x, y, z, raw int16. */
void hal_read_imu_ee(int16_t imu[6]);
/* Hal.read_imu_base: same layout as hal_read_imu_ee. */
void hal_read_imu_base(int16_t imu[6]);
/* Hal.set_motor_velocity: M1..M4 in mrad/s (positive winds the tendon in). */
void hal_set_motor_velocity(const int32_t velocity_mrad_s[4]);
/* Hal.set_motors_enabled: enables (1) or cuts (0) the motor power stage. */
void hal_set_motors_enabled(int enabled);
/* Hal.uart_read: copies at most cap received bytes (the RX ring) into buf; returns the count.
 * firmware_py's uart_read returns every byte received since the last call: a board whose ring
 * holds more than cap is read again in the same service (see firmware.c). */
size_t hal_uart_read(uint8_t *buf, size_t cap);
/* Hal.uart_write: queues n bytes; 0 (nothing queued) if the TX queue lacks room, else 1. */
int hal_uart_write(const uint8_t *data, size_t n);
/* Hal.fault_line: the hardware fault / e-stop input, 1 when asserted. */
int hal_fault_line(void);
/* Hal.reset_cause: why the MCU last started (AECOM_RESET_CAUSE_*). */
uint8_t hal_reset_cause(void);
/* Hal.request_reset: reboots the MCU after the current tick. */
void hal_request_reset(void);
/* Hal.board_uid: a 32-bit unique id of the board. */
uint32_t hal_board_uid(void);

#endif
