/*
 * ratfw_port_ring.h - the single-producer single-consumer byte ring of the Cortex-M ports
 * (ratfw_port_ring_t, ratfw_port.h): one side in an interrupt handler, the other in the main
 * loop.  Used by ports/cortex-m/main.c and ports/qemu-netduinoplus2.
 */
#ifndef RATFW_PORT_RING_H
#define RATFW_PORT_RING_H

#include <stdint.h>

#include "ratfw_port.h"

static inline uint32_t ratfw_ring_used(const ratfw_port_ring_t *r)
{
    return r->head - r->tail;
}

/** Returns 1, or 0 when the ring is full (the byte is dropped). */
static inline int ratfw_ring_put(ratfw_port_ring_t *r, uint8_t b)
{
    uint32_t head = r->head;
    if (head - r->tail > r->mask) {
        return 0; /* full */
    }
    r->buf[head & r->mask] = b;
    r->head = head + 1u; /* publish after the byte (both volatile: not reordered) */
    return 1;
}

/** Returns 1 and the oldest byte, or 0 when the ring is empty. */
static inline int ratfw_ring_get(ratfw_port_ring_t *r, uint8_t *b)
{
    uint32_t tail = r->tail;
    if (r->head == tail) {
        return 0;
    }
    *b = r->buf[tail & r->mask];
    r->tail = tail + 1u;
    return 1;
}

#endif /* RATFW_PORT_RING_H */
