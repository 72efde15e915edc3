/*
 * main.c - Cortex-M port of the firmware core: UART (or CAN) rings, the frame hook, the
 * calibration in flash and the main loop (ratfw_port.h).  Static memory only: the firmware
 * state, the two rings.  With the host link on CAN the rings carry 13-byte frame records
 * (docs/can.md) instead of UART bytes.  Built with RATFW_PORT_NO_MAIN for the host test
 * (firmware/tests/test_port_main.c), which drives ratfw_port_init / ratfw_port_poll.
 */
#include <string.h>

#include "ratfw_port.h"
#include "ratfw_port_calib.h"
#include "ratfw_port_ring.h"

#if defined(__GNUC__)
#define RATFW_PORT_NOINLINE __attribute__((noinline))
#else
#define RATFW_PORT_NOINLINE
#endif

static ratfw_t g_fw;
static volatile uint8_t g_rx_buf[RATFW_PORT_RX_RING];
static volatile uint8_t g_tx_buf[RATFW_PORT_TX_RING];
static ratfw_port_ring_t g_rx = {0u, 0u, g_rx_buf, RATFW_PORT_RX_RING - 1u};
static ratfw_port_ring_t g_tx = {0u, 0u, g_tx_buf, RATFW_PORT_TX_RING - 1u};
static volatile uint32_t g_frames_due; /* incremented by the timer interrupt */
static ratfw_port_stats_t g_stats;
static uint32_t g_frames_done; /* frames the main loop has run (or dropped) */
#if RATFW_LINK_MAVLINK && RATFW_LINK_CAN
static uint8_t g_can; /* 1: the host link is CAN (board_link_can) */
#define RATFW_PORT_CAN g_can
#elif RATFW_LINK_CAN
#define RATFW_PORT_CAN 1u
#else
#define RATFW_PORT_CAN 0u
#endif
static uint64_t g_ts_stored; /* the signing freshness last written to flash */
static ratfw_port_calib_store_t g_cal; /* what the flash holds, and when to write it */

typedef char ratfw_port_rx_pow2[(RATFW_PORT_RX_RING & (RATFW_PORT_RX_RING - 1u)) == 0u ? 1 : -1];
typedef char ratfw_port_tx_pow2[(RATFW_PORT_TX_RING & (RATFW_PORT_TX_RING - 1u)) == 0u ? 1 : -1];

/* ---- interrupt side ------------------------------------------------------------------------ */

#if RATFW_LINK_MAVLINK
void ratfw_port_uart_rx_isr(uint8_t byte)
{
    if (!ratfw_ring_put(&g_rx, byte)) {
        g_stats.rx_overflow++;
    }
}

int ratfw_port_uart_tx_isr(uint8_t *byte)
{
    return ratfw_ring_get(&g_tx, byte);
}
#endif

void ratfw_port_timer_isr(void)
{
    g_frames_due++;
}

#if RATFW_LINK_CAN
void ratfw_port_can_rx_isr(uint32_t id, uint8_t dlc, const uint8_t *data)
{
    uint8_t i;
    if (g_rx.mask + 1u - ratfw_ring_used(&g_rx) < RATFW_CAN_RECORD_LEN) {
        g_stats.rx_overflow++; /* the whole record or nothing: the core stays in step */
        return;
    }
    if (dlc > 8u) {
        dlc = 8u;
    }
    for (i = 0u; i < 4u; ++i) {
        (void)ratfw_ring_put(&g_rx, (uint8_t)(id >> (8u * i)));
    }
    (void)ratfw_ring_put(&g_rx, dlc);
    for (i = 0u; i < 8u; ++i) {
        (void)ratfw_ring_put(&g_rx, i < dlc ? data[i] : 0u);
    }
}

int ratfw_port_can_tx_isr(uint32_t *id, uint8_t *dlc, uint8_t data[8])
{
    uint8_t rec[RATFW_CAN_RECORD_LEN];
    uint32_t i;
    if (ratfw_ring_used(&g_tx) < RATFW_CAN_RECORD_LEN) {
        return 0; /* the main loop is still moving the rest of the record in */
    }
    for (i = 0u; i < RATFW_CAN_RECORD_LEN; ++i) {
        (void)ratfw_ring_get(&g_tx, &rec[i]);
    }
    *id = (uint32_t)rec[0] | ((uint32_t)rec[1] << 8) | ((uint32_t)rec[2] << 16) |
          ((uint32_t)rec[3] << 24);
    *dlc = rec[4];
    memcpy(data, &rec[5], 8u);
    return 1;
}
#endif

/* ---- main loop ----------------------------------------------------------------------------- */

static void pump_rx(void)
{
    uint8_t chunk[64];
    uint32_t n = 0u;
    uint8_t b;
    while (n < sizeof chunk && ratfw_ring_get(&g_rx, &b)) {
        chunk[n++] = b;
    }
    if (n > 0u) {
        uint8_t key[RATFW_KEY_LEN];
        uint64_t ts;
        (void)ratfw_rx(&g_fw, chunk, n);
        if (ratfw_take_signing_key(&g_fw, key, &ts)) { /* paired (or unpaired) just now */
            board_store_signing_key(key, ts);
            g_ts_stored = ts;
        }
    }
}

/* The newest signing freshness, now and then (the MAVLink guidance): at most one flash write
   per minute of signed traffic (serial: 60 s of timestamps; CAN: 4096 counters), only while
   disarmed (a write may stall for a page erase). Defence in depth: the session challenge
   (ratfw_set_entropy) is what refuses a recorded session after a power cut. */
static void store_freshness(void)
{
    uint64_t ts = ratfw_signing_timestamp(&g_fw);
    uint64_t step = RATFW_PORT_CAN ? 4096u : 6000000u;
    if (ratfw_paired(&g_fw) && ratfw_state(&g_fw) == (uint8_t)RATFW_STATE_DISARMED &&
        ts > g_ts_stored + step) {
        board_store_signing_key(g_fw.key, ts);
        g_ts_stored = ts;
    }
}

static void pump_tx(void)
{
    uint8_t chunk[64];
    uint32_t space = g_tx.mask + 1u - ratfw_ring_used(&g_tx);
    size_t n, i;
    if (space == 0u) {
        return;
    }
    n = ratfw_tx_pop(&g_fw, chunk, space < sizeof chunk ? space : sizeof chunk);
    for (i = 0u; i < n; ++i) {
        (void)ratfw_ring_put(&g_tx, chunk[i]); /* fits: space was checked */
    }
    if (n > 0u) {
#if RATFW_LINK_MAVLINK && RATFW_LINK_CAN
        if (g_can) {
            board_can_kick_tx();
        } else {
            board_uart_kick_tx();
        }
#elif RATFW_LINK_CAN
        board_can_kick_tx();
#else
        board_uart_kick_tx();
#endif
    }
}

static void run_frame(void)
{
    ratfw_sensor_sample_t s;
    ratfw_servo_out_t out;
    int have;
    memset(&s, 0, sizeof s);
    have = board_read_sample(&s);
    if (!have) {
        g_stats.no_sample++;
    }
    (void)ratfw_step(&g_fw, have ? &s : NULL, &out);
    board_write_pulses(out.pulse_us);
    g_stats.frames++;
}

/* After a frame: the calibration to flash if it changed and settled, DISARMED only. Not
   inlined into the main loop, so that its record (RATFW_PORT_CALIB_MAX_LEN bytes) is not on
   the stack under ratfw_step (the worst-case stack is the deeper of the two, not their sum). */
static RATFW_PORT_NOINLINE void store_calibration(void)
{
    uint8_t rec[RATFW_PORT_CALIB_MAX_LEN];
    size_t n = ratfw_port_calib_poll(&g_cal, &g_fw, rec, sizeof rec);
    if (n == 0u) {
        return;
    }
    if (board_store_calibration(rec, n)) {
        ratfw_port_calib_stored(&g_cal);
        g_stats.calib_stored++;
    } else {
        g_stats.calib_store_failed++;
    }
}

static RATFW_PORT_NOINLINE void load_calibration(void)
{
    uint8_t rec[RATFW_PORT_CALIB_MAX_LEN];
    size_t n = board_load_calibration(rec, sizeof rec);
    /* a board returning more than cap is broken: treat it as nothing readable */
    g_stats.calib_load = (uint32_t)ratfw_port_calib_unpack(&g_fw, rec, n <= sizeof rec ? n : 0u);
    ratfw_port_calib_store_init(&g_cal, &g_fw);
}

int ratfw_port_work_pending(void)
{
    return ratfw_ring_used(&g_rx) != 0u || g_frames_due != g_frames_done;
}

void ratfw_port_init(void)
{
    ratfw_config_t cfg;
    /* as at reset (the host test boots more than once; on the MCU these are zero already) */
    memset(&g_stats, 0, sizeof g_stats);
    g_rx.head = g_rx.tail = 0u;
    g_tx.head = g_tx.tail = 0u;
    board_init();
    ratfw_config_default(&cfg);
    cfg.robot_id = board_robot_id();
#if RATFW_LINK_MAVLINK && RATFW_LINK_CAN
    g_can = (uint8_t)(board_link_can() ? 1u : 0u);
    (void)ratfw_init_link(&g_fw, &cfg, g_can ? &ratfw_link_can : &ratfw_link_mavlink);
#elif RATFW_LINK_CAN
    (void)ratfw_init_link(&g_fw, &cfg, &ratfw_link_can);
#else
    (void)ratfw_init_link(&g_fw, &cfg, &ratfw_link_mavlink);
#endif
    {
        uint8_t key[RATFW_KEY_LEN];
        uint64_t ts = 0u;
        if (board_load_signing_key(key, &ts)) {
            /* one past the stored value, stored again: it never repeats across boots, so the
               challenges differ even on a board whose board_entropy() has none */
            ts += 1u;
            board_store_signing_key(key, ts);
            ratfw_set_signing_key(&g_fw, key, ts);
            g_ts_stored = ts;
        }
        ratfw_set_entropy(&g_fw, board_entropy() ^ (ts * 0x9E3779B97F4A7C15ull));
    }
    load_calibration();
    g_frames_done = g_frames_due;
}

void ratfw_port_poll(void)
{
    uint32_t due = g_frames_due;
    pump_rx();
    if (due != g_frames_done) {
        if (due - g_frames_done > 1u) { /* the loop fell behind: run one, drop the rest */
            g_stats.frames_late += due - g_frames_done - 1u;
        }
        g_frames_done = due;
        pump_rx(); /* everything received up to the frame */
        run_frame();
        store_calibration();
        store_freshness();
    }
    pump_tx();
    if (!ratfw_port_work_pending()) {
        board_idle();
    }
}

void ratfw_port_run(void)
{
    ratfw_port_init();
    for (;;) {
        ratfw_port_poll();
    }
}

const ratfw_port_stats_t *ratfw_port_stats(void)
{
    return &g_stats;
}

ratfw_t *ratfw_port_firmware(void)
{
    return &g_fw;
}

#ifndef RATFW_PORT_NO_MAIN
int main(void)
{
    ratfw_port_run();
    return 0;
}
#endif
