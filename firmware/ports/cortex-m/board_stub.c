/*
 * board_stub.c - weak empty board hooks (ratfw_port.h), so that the port links without a
 * board: the footprint build.  A board file defines the same functions (strong symbols) with
 * its UART, timer, PWM and sensor code and calls the ratfw_port_*_isr() entry points from its
 * interrupt handlers.
 */
#include "ratfw_port.h"

#define RATFW_WEAK __attribute__((weak))

RATFW_WEAK void board_init(void)
{
}

RATFW_WEAK uint32_t board_robot_id(void)
{
    return 0u;
}

RATFW_WEAK int board_read_sample(ratfw_sensor_sample_t *s)
{
    (void)s;
    return 0;
}

RATFW_WEAK void board_write_pulses(const uint16_t pulse_us[RATFW_N_SERVOS])
{
    (void)pulse_us;
}

#if RATFW_LINK_MAVLINK
RATFW_WEAK void board_uart_kick_tx(void)
{
}
#endif

#if RATFW_LINK_MAVLINK && RATFW_LINK_CAN
RATFW_WEAK int board_link_can(void)
{
    return 0;
}
#endif

#if RATFW_LINK_CAN
RATFW_WEAK void board_can_kick_tx(void)
{
}
#endif

RATFW_WEAK int board_load_signing_key(uint8_t key[RATFW_KEY_LEN], uint64_t *timestamp)
{
    (void)key;
    (void)timestamp;
    return 0;
}

RATFW_WEAK uint64_t board_entropy(void)
{
    return 0u;
}

RATFW_WEAK void board_store_signing_key(const uint8_t key[RATFW_KEY_LEN], uint64_t timestamp)
{
    (void)key;
    (void)timestamp;
}

RATFW_WEAK size_t board_load_calibration(void *blob, size_t cap)
{
    (void)blob;
    (void)cap;
    return 0u; /* nothing stored: the default table */
}

RATFW_WEAK int board_store_calibration(const void *blob, size_t n)
{
    (void)blob;
    (void)n;
    return 0; /* no flash: not written */
}

RATFW_WEAK void board_idle(void)
{
}
