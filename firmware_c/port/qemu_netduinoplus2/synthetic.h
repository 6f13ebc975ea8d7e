/* The sensors qemu does not model: a spring per tendon on a motor that follows its command
 * (integer only). The torque sensors and IMUs carry a little noise from an LCG, so the
 * firmware's stuck-sensor checks see live sensors (identical readings would trip them within
 * 200 ticks, or 50 IMU samples). */
#ifndef AECOM_SYNTHETIC_H
#define AECOM_SYNTHETIC_H

#include <stdint.h>

/* tension per motor angle: 5 x 0.1 mN*m per mrad (0.5 N*m/rad, a tendon of ~14 kN/m on the
 * 6 mm pulley) */
#define SYN_STIFFNESS_PER_MRAD 5
/* the tendon tension at power-on, 0.1 mN*m (0.03 N*m: taut, above the 0.02 N*m floor) */
#define SYN_PRETENSION 300
/* the longest step integrated at once (a debugger stop, a stalled emulator), us */
#define SYN_MAX_STEP_US 100000u

void syn_init(uint32_t seed);
/* Advances the motors by dt_us at the commanded velocities (when enabled). */
void syn_step(uint32_t dt_us);
void syn_set_velocity(const int32_t velocity_mrad_s[4]);
void syn_set_enabled(int enabled);
/* 12-bit counts of the four torque sensors (calibration of firmware_c/config.h) */
void syn_torque_adc(int32_t adc[4]);
/* encoder counts since power-on */
void syn_encoders(int32_t enc[4]);
/* an MPU-6050-class IMU at rest: 1 g on z (16384 LSB at +-2 g), no rotation; noisy */
void syn_imu(int16_t imu[6]);

#endif
