/*
 * ratfw_port.h - the Cortex-M port of the firmware core: what a board supplies and what its
 * interrupt handlers call.  No vendor HAL: the board code (clocks, UART, timer, PWM, IMU,
 * foot sensors) sits behind the board_* hooks; board_stub.c has empty weak defaults so that
 * the image links and its footprint can be measured without a board.
 *
 *   UART RX interrupt  -> ratfw_port_uart_rx_isr(byte)        (bytes into the RX ring)
 *   UART TX interrupt  -> ratfw_port_uart_tx_isr(&byte)       (next byte of the TX ring)
 * or, with the host link on a CAN peripheral (board_link_can() returns 1; docs/can.md):
 *   CAN RX interrupt   -> ratfw_port_can_rx_isr(id, dlc, data)  (a frame record into the ring)
 *   CAN TX interrupt   -> ratfw_port_can_tx_isr(&id, &dlc, data) (next frame to a mailbox)
 *   60 Hz timer        -> ratfw_port_timer_isr()              (one servo frame is due)
 *   main loop (main.c) -> RX ring -> ratfw_rx(); per frame: board_read_sample() ->
 *                         ratfw_step() -> board_write_pulses(); ratfw_tx_pop() -> TX ring
 *
 * The core runs in the main loop only (it is not reentrant); the interrupt handlers touch the
 * rings and a frame counter, nothing else.
 *
 * Host links built in: RATFW_LINK_MAVLINK / RATFW_LINK_CAN (0 or 1; CMake's RATFW_LINKS sets
 * them, default both). With both, board_link_can() picks one at boot; with one, that one is
 * the link and board_link_can does not exist (a board that defines it does not compile: it
 * needs the image with both links).
 *
 * Calibration in flash (ratfw_port_calib.h): at boot main.c reads the record with
 * board_load_calibration and applies it; a record that is torn, foreign, of an unknown version
 * or with values the core refuses is ignored (the default table; ratfw_port_stats()->calib_load
 * says why). When the servo table or the IMU calibration changed (RAT_CALIB_SET /
 * RAT_CALIB_IMU_SET), has stayed unchanged for RATFW_PORT_CALIB_SETTLE_FRAMES frames and the
 * firmware is DISARMED, main.c writes the new record with board_store_calibration; never while
 * armed (a page erase stalls the CPU for milliseconds).
 */
#ifndef RATFW_PORT_H
#define RATFW_PORT_H

#include <stddef.h>
#include <stdint.h>

#include "ratfw/ratfw.h"

#ifndef RATFW_LINK_MAVLINK
#define RATFW_LINK_MAVLINK 1
#endif
#ifndef RATFW_LINK_CAN
#define RATFW_LINK_CAN 1
#endif
#if !RATFW_LINK_MAVLINK && !RATFW_LINK_CAN
#error "ports/cortex-m: no host link built in; RATFW_LINKS needs mavlink, can or both"
#endif

/** Ring sizes in bytes, powers of two.  RX: a tick of bytes at 1 Mbaud is 1.7 kB. */
#ifndef RATFW_PORT_RX_RING
#define RATFW_PORT_RX_RING 2048u
#endif
#ifndef RATFW_PORT_TX_RING
#define RATFW_PORT_TX_RING 1024u
#endif

/** Single-producer single-consumer byte ring (one side in an interrupt handler). */
typedef struct ratfw_port_ring {
    volatile uint32_t head; /**< written by the producer only */
    volatile uint32_t tail; /**< written by the consumer only */
    volatile uint8_t *buf;
    uint32_t mask;
} ratfw_port_ring_t;

typedef struct ratfw_port_stats {
    uint32_t rx_overflow;  /**< bytes (UART) or frames (CAN) lost: RX ring full */
    uint32_t frames;       /**< frames run */
    uint32_t frames_late;  /**< frames the main loop ran late (more than one due at once) */
    uint32_t no_sample;    /**< frames without a sensor sample (fed to the core as invalid) */
    uint32_t calib_load;   /**< the boot's record: enum ratfw_port_calib_result (0 loaded,
                                1 none stored, 2.. ignored: the default table) */
    uint32_t calib_stored; /**< records written since boot */
    uint32_t calib_store_failed; /**< board_store_calibration returned 0 (retried later) */
} ratfw_port_stats_t;

/* ---- called by the board's interrupt handlers -------------------------------------------- */
/* An image has the entry points of its links only: a board that drives a link the image was
 * built without (RATFW_LINKS) does not compile (no declaration) or link (no definition). */
void ratfw_port_timer_isr(void);
#if RATFW_LINK_MAVLINK
void ratfw_port_uart_rx_isr(uint8_t byte);
/** Returns 1 and the next byte to send, or 0 when the TX ring is empty (disable the TX IRQ). */
int ratfw_port_uart_tx_isr(uint8_t *byte);
#endif
#if RATFW_LINK_CAN
/** A received CAN frame: id as the frame record has it (11-bit or 29-bit identifier, bit 31
 *  extended, bit 30 error frame, bit 29 remote frame; ratfw_link_can.h), dlc 0..8, data[dlc].
 *  The whole record goes into the RX ring, or none of it (counted in rx_overflow). */
void ratfw_port_can_rx_isr(uint32_t id, uint8_t dlc, const uint8_t *data);
/** Returns 1 and the next frame to send (id as above, dlc, data[8]), or 0 when no whole frame
 *  waits (disable the TX-mailbox-empty IRQ; board_can_kick_tx re-enables it). */
int ratfw_port_can_tx_isr(uint32_t *id, uint8_t *dlc, uint8_t data[8]);
#endif

/* ---- supplied by the board (weak empty defaults in board_stub.c) ------------------------- */
/** Clocks, UART at the link's baud rate, the 60 Hz frame timer, PWM outputs off. */
void board_init(void);
/** Robot identifier for RAT_INFO (e.g. from the MCU's unique id); 0 = unknown. */
uint32_t board_robot_id(void);
/** Read this frame's sensor sample (IMU, velocity estimate, foot sensors); 0 if none. */
int board_read_sample(ratfw_sensor_sample_t *s);
/** Set the servo PWM pulse widths (us, 0 = no pulse) for the next PWM period. */
void board_write_pulses(const uint16_t pulse_us[RATFW_N_SERVOS]);
#if RATFW_LINK_MAVLINK
/** New bytes are in the TX ring: enable the UART's TX-empty interrupt. */
void board_uart_kick_tx(void);
#endif
#if RATFW_LINK_MAVLINK && RATFW_LINK_CAN
/** 1 if the host link is the board's CAN peripheral (the core then uses ratfw_link_can:
 *  frame records in the rings instead of UART bytes), 0 for the UART (the default). Only in
 *  an image with both links (RATFW_LINKS="mavlink;can"). */
int board_link_can(void);
#else
/* A single-link image (RATFW_LINKS=mavlink or can): the link is fixed at build time. A board
 * that chooses at run time must be built with RATFW_LINKS="mavlink;can". */
#pragma GCC poison board_link_can
#endif
#if RATFW_LINK_CAN
/** New frames are in the TX ring: enable the CAN TX-mailbox-empty interrupt. */
void board_can_kick_tx(void);
#endif
/** The MAVLink signing key (on CAN: the RAT_AUTH key and counter) and the newest signing timestamp seen, from flash (boot); 0 if the
 *  robot was never paired. Keep the key where a debugger cannot read it on a production board
 *  (read-out protection); erasing it (physical access) is how a robot is unpaired without the
 *  key. */
int board_load_signing_key(uint8_t key[RATFW_KEY_LEN], uint64_t *timestamp);
/** Store a new key (RAT_SETUP_SIGNING, `rat-hil pair`) and its timestamp in flash. Called from
 *  the main loop, disarmed; it may take a flash page erase. Boards should also store the
 *  timestamp now and then (ratfw_signing_timestamp) so replays after a reboot are refused. */
void board_store_signing_key(const uint8_t key[RATFW_KEY_LEN], uint64_t timestamp);
/** Fresh entropy at every boot for the session challenges (ratfw_set_entropy): the MCU's
 *  TRNG (STM32F4: RNG->DR), or ADC noise. The weak default returns 0; the port then relies on
 *  the stored timestamp, which it bumps and stores again at every boot. */
uint64_t board_entropy(void);
/** Copy the calibration record (ratfw_port_calib.h) from flash into blob, at most cap
 *  (RATFW_PORT_CALIB_MAX_LEN) bytes; returns the bytes copied, 0 if nothing is stored.
 *  Return the whole area reserved for it: the record says its own length, the rest is
 *  ignored, and an erased page (0xFF) is rejected as not a record. Called once at boot. */
size_t board_load_calibration(void *blob, size_t cap);
/** Write the record (n bytes) to flash, replacing the previous one; 1 if written, 0 if not
 *  (then main.c tries again later). Called from the main loop, DISARMED, at most once per
 *  RATFW_PORT_CALIB_SETTLE_FRAMES frames and only when the calibration changed; it may erase
 *  a page. A board with two pages can alternate them, so that a reset during the erase keeps
 *  the old record (load returns the one whose CRC checks). */
int board_store_calibration(const void *blob, size_t n);
/** Nothing to do until the next interrupt. An interrupt can come between the main loop's
 *  check and this call, so a board sleeps as: disable interrupts; if
 *  (!ratfw_port_work_pending()) WFI; enable interrupts (WFI wakes on a pending interrupt even
 *  while they are masked). */
void board_idle(void);

/* ---- inspection --------------------------------------------------------------------------- */
const ratfw_port_stats_t *ratfw_port_stats(void);
ratfw_t *ratfw_port_firmware(void);
/** 1 if received bytes or a due frame wait for the main loop. */
int ratfw_port_work_pending(void);
/** The main loop; never returns. ratfw_port_init() then ratfw_port_poll() forever. */
void ratfw_port_run(void);
/** Boot: board_init, the core with the board's link, the signing key and the calibration
 *  from flash. (The seam of the host test, firmware/tests/test_port_main.c.) */
void ratfw_port_init(void);
/** One pass of the main loop: received bytes, a due frame (and the calibration store), the
 *  TX ring, board_idle when nothing waits. */
void ratfw_port_poll(void);

#endif /* RATFW_PORT_H */
