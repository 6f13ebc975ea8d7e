/* The synthetic plant of the qemu board (synthetic.h). */
#include "synthetic.h"

#include "config.h"

#define NANO_PER_MILLI 1000000

static int64_t angle_nrad[4]; /* motor angle since power-on, 1e-9 rad */
static int32_t velocity[4];   /* mrad/s, as commanded */
static int enabled;
static uint32_t lcg;

static const int32_t pretension_offset[4] = {0, 20, -20, 10};

/* Numerical Recipes' LCG; the high bits are the random ones */
static uint32_t next_random(void)
{
    lcg = lcg * 1664525u + 1013904223u;
    return lcg >> 16;
}

/* -span..+span */
static int32_t noise(int32_t span)
{
    return (int32_t)(next_random() % (uint32_t)(2 * span + 1)) - span;
}

void syn_init(uint32_t seed)
{
    int i;
    for (i = 0; i < 4; i++) {
        angle_nrad[i] = 0;
        velocity[i] = 0;
    }
    enabled = 1;
    lcg = seed;
}

void syn_step(uint32_t dt_us)
{
    int i;
    if (dt_us > SYN_MAX_STEP_US) {
        dt_us = SYN_MAX_STEP_US;
    }
    if (!enabled) {
        return;
    }
    for (i = 0; i < 4; i++) {
        angle_nrad[i] += (int64_t)velocity[i] * (int64_t)dt_us; /* mrad/s * us = nrad */
    }
}

void syn_set_velocity(const int32_t velocity_mrad_s[4])
{
    int i;
    for (i = 0; i < 4; i++) {
        velocity[i] = velocity_mrad_s[i];
    }
}

void syn_set_enabled(int on) { enabled = on != 0; }

void syn_torque_adc(int32_t adc[4])
{
    int i;
    for (i = 0; i < 4; i++) {
        int64_t tension = SYN_PRETENSION + pretension_offset[i] +
                          SYN_STIFFNESS_PER_MRAD * (angle_nrad[i] / NANO_PER_MILLI);
        int64_t counts;
        if (tension < 0) {
            tension = 0; /* slack */
        }
        /* the inverse of the firmware's calibration: T = (adc - offset) * gain / 2^16 */
        counts = FW_TORQUE_OFFSET_COUNTS + (tension * 65536) / FW_TORQUE_GAIN_Q16 + noise(2);
        /* never at a rail: 0 and 4095 are the firmware's wiring faults */
        adc[i] = (int32_t)(counts < 1 ? 1 : (counts > 4094 ? 4094 : counts));
    }
}

void syn_encoders(int32_t enc[4])
{
    int i;
    for (i = 0; i < 4; i++) {
        /* counts = angle / (mrad_per_count_q16 / 2^16 mrad) */
        int64_t q = (angle_nrad[i] * 65536) /
                    ((int64_t)FW_ENCODER_MRAD_PER_COUNT_Q16 * NANO_PER_MILLI);
        enc[i] = (int32_t)(uint32_t)(uint64_t)q; /* int32, wrapping */
    }
}

void syn_imu(int16_t imu[6])
{
    int i;
    for (i = 0; i < 6; i++) {
        imu[i] = (int16_t)((i == 2 ? 16384 : 0) + noise(3));
    }
}
