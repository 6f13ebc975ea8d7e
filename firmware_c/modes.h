/* The mode state machine (firmware_py/modes.py): the catalogue's [modes] table
 * (protocol.messages.MODE_TRANSITIONS, STICKY_MODES) as a const bitmask per mode.
 * tests/firmware_c/test_build.py checks it row by row against protocol.messages. */
#ifndef AECOM_FW_MODES_H
#define AECOM_FW_MODES_H

#include <stdint.h>
#include "aecom_protocol.h"

#define FW_MODE_BIT(m) ((uint16_t)(1u << (m)))
#define FW_MODE_COUNT 9u

/* ALLOWED_TRANSITIONS[current]: the modes SET_MODE may request (ACK). */
#define FW_TRANSITIONS_IDLE_LIKE (FW_MODE_BIT(AECOM_MODE_IDLE) | FW_MODE_BIT(AECOM_MODE_INIT) | \
    FW_MODE_BIT(AECOM_MODE_TORQUE) | FW_MODE_BIT(AECOM_MODE_VELOCITY) | \
    FW_MODE_BIT(AECOM_MODE_HOLD) | FW_MODE_BIT(AECOM_MODE_ESTOP))
#define FW_ALLOWED_TRANSITIONS_INIT { \
    /* BOOT */ FW_MODE_BIT(AECOM_MODE_ESTOP), \
    /* IDLE */ FW_TRANSITIONS_IDLE_LIKE, \
    /* INIT */ FW_TRANSITIONS_IDLE_LIKE, \
    /* TORQUE */ FW_TRANSITIONS_IDLE_LIKE, \
    /* VELOCITY */ FW_TRANSITIONS_IDLE_LIKE, \
    /* HOLD */ FW_TRANSITIONS_IDLE_LIKE, \
    /* FAULT */ FW_MODE_BIT(AECOM_MODE_IDLE) | FW_MODE_BIT(AECOM_MODE_ESTOP), \
    /* ESTOP */ FW_MODE_BIT(AECOM_MODE_IDLE) | FW_MODE_BIT(AECOM_MODE_ESTOP), \
    /* LOCKOUT */ FW_MODE_BIT(AECOM_MODE_ESTOP) }
/* STICKY_MODES: an accepted SET_MODE does not leave them */
#define FW_STICKY_MODES FW_MODE_BIT(AECOM_MODE_LOCKOUT)
/* LATCHED_MODES: SET_MODE IDLE out of them is the operator's clear (R2) */
#define FW_LATCHED_MODES (FW_MODE_BIT(AECOM_MODE_FAULT) | FW_MODE_BIT(AECOM_MODE_ESTOP))
/* WATCHDOG_MODES: the host watchdog acts */
#define FW_WATCHDOG_MODES (FW_MODE_BIT(AECOM_MODE_INIT) | FW_MODE_BIT(AECOM_MODE_TORQUE) | \
    FW_MODE_BIT(AECOM_MODE_VELOCITY))
/* PARAMETER_MODES: SET_PARAMETERS accepted */
#define FW_PARAMETER_MODES (FW_MODE_BIT(AECOM_MODE_IDLE) | FW_MODE_BIT(AECOM_MODE_HOLD))

#define FW_IN(set, m) ((((uint32_t)(set)) >> (m)) & 1u)

#endif
