/* A byte ring with one producer and one consumer (an interrupt on one side, the main loop on
 * the other): free-running 32-bit indices, a power-of-two size, no lock. */
#ifndef AECOM_RING_H
#define AECOM_RING_H

#include <stddef.h>
#include <stdint.h>

typedef struct {
    volatile uint32_t head; /* written by the producer only */
    volatile uint32_t tail; /* written by the consumer only */
    uint32_t mask;          /* size - 1 */
    uint8_t *buf;
} ring_t;

static inline uint32_t ring_used(const ring_t *r) { return r->head - r->tail; }
static inline uint32_t ring_free(const ring_t *r) { return r->mask + 1u - ring_used(r); }

/* One byte in; 0 when full. */
static inline int ring_put(ring_t *r, uint8_t b)
{
    uint32_t h = r->head;
    if (h - r->tail > r->mask) {
        return 0;
    }
    r->buf[h & r->mask] = b;
    __asm__ volatile("" ::: "memory");
    r->head = h + 1u;
    return 1;
}

/* n bytes in, all or none (the HAL's uart_write contract); 0 when they do not fit. */
static inline int ring_put_all(ring_t *r, const uint8_t *data, size_t n)
{
    uint32_t h = r->head;
    size_t i;
    if (n > ring_free(r)) {
        return 0;
    }
    for (i = 0; i < n; i++) {
        r->buf[(h + (uint32_t)i) & r->mask] = data[i];
    }
    __asm__ volatile("" ::: "memory");
    r->head = h + (uint32_t)n;
    return 1;
}

/* One byte out into *b; 0 when empty. */
static inline int ring_get(ring_t *r, uint8_t *b)
{
    uint32_t t = r->tail;
    if (t == r->head) {
        return 0;
    }
    *b = r->buf[t & r->mask];
    __asm__ volatile("" ::: "memory");
    r->tail = t + 1u;
    return 1;
}

/* Up to cap bytes out; returns the count. */
static inline size_t ring_read(ring_t *r, uint8_t *out, size_t cap)
{
    size_t n = 0;
    while (n < cap && ring_get(r, &out[n])) {
        n++;
    }
    return n;
}

#endif
