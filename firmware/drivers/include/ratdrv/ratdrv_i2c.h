/* The drivers' one bus interface: an I2C ops table in the caller's handle.
 *
 * A driver never touches a peripheral: it calls bus->xfer(bus->ctx, ...), which a port
 * supplies (Linux I2C_RDWR, an MCU's I2C peripheral, or a device model in Python through
 * ctypes). Everything is caller-owned, no malloc, no globals. */
#ifndef RATDRV_I2C_H
#define RATDRV_I2C_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/** Result codes of the bus and the drivers (0 = OK, faults negative). */
enum ratdrv_err {
    RATDRV_OK = 0,
    RATDRV_E_NACK = -1,          /**< address or data byte not acknowledged */
    RATDRV_E_TIMEOUT = -2,       /**< the transfer did not complete in time */
    RATDRV_E_BUS_STUCK = -3,     /**< SDA or SCL held low: no transfer possible */
    RATDRV_E_ARG = -4,           /**< a bad argument (a programming error) */
    RATDRV_E_WHO_AM_I = -5,      /**< the device answered with a wrong identity */
    RATDRV_E_FIFO_OVERFLOW = -6, /**< the IMU's FIFO overflowed (data lost; reset) */
    RATDRV_E_DEVICE_RESET = -7,  /**< the device lost its configuration (read-back) */
    RATDRV_E_NO_DATA = -8,       /**< no new sample this tick */
    RATDRV_E_NOT_READY = -9,     /**< the driver is not initialised (refuses to act) */
    RATDRV_E_VERIFY = -10        /**< a configuration read-back differs from what was written */
};
#define RATDRV_N_ERR 11 /* codes 0..-10 */

/** One combined transfer: write n_wr bytes, then (repeated start) read n_rd bytes, one stop.
 *  n_wr == 0: a plain read; n_rd == 0: a plain write. Returns RATDRV_OK or a negative
 *  ratdrv_err (RATDRV_E_NACK, RATDRV_E_TIMEOUT, RATDRV_E_BUS_STUCK). */
typedef int (*ratdrv_i2c_xfer_fn)(void *ctx, uint8_t addr, const uint8_t *wr, size_t n_wr,
                                  uint8_t *rd, size_t n_rd);
/** Busy-wait or sleep (oscillator start-up, conversion time); may be NULL on a bus whose
 *  transfers are slower than any wait the drivers need (never true for a real chip). */
typedef void (*ratdrv_delay_fn)(void *ctx, uint32_t us);
/** Free a stuck bus (nine SCL pulses and a STOP); returns RATDRV_OK if the bus is idle
 *  again. May be NULL (a bus leaf without recovery). */
typedef int (*ratdrv_recover_fn)(void *ctx);

typedef struct ratdrv_i2c {
    ratdrv_i2c_xfer_fn xfer;
    ratdrv_delay_fn delay_us;
    ratdrv_recover_fn recover;
    void *ctx;
    /* counted by ratdrv_i2c_transfer for the bus-time bench (docs/results/board.md) */
    uint32_t n_xfers;  /**< transfers tried */
    uint32_t n_bytes;  /**< bytes on the wire: address bytes + data, per segment */
    uint32_t n_failed; /**< transfers that returned an error */
} ratdrv_i2c_t;

/** Fault counters every driver keeps (index: -err). */
typedef struct ratdrv_faults {
    uint32_t count[RATDRV_N_ERR]; /**< count[k]: faults with code -k (count[0] unused) */
    int8_t last;                  /**< the last fault's code (0: none yet) */
} ratdrv_faults_t;

/** bus->xfer with accounting; checks its arguments. */
int ratdrv_i2c_transfer(ratdrv_i2c_t *bus, uint8_t addr, const uint8_t *wr, size_t n_wr,
                        uint8_t *rd, size_t n_rd);
/** Write reg then n bytes of data in one transfer (n <= 32). */
int ratdrv_i2c_write_reg(ratdrv_i2c_t *bus, uint8_t addr, uint8_t reg, const uint8_t *data,
                         size_t n);
/** Write reg, repeated start, read n bytes. */
int ratdrv_i2c_read_reg(ratdrv_i2c_t *bus, uint8_t addr, uint8_t reg, uint8_t *data, size_t n);
void ratdrv_delay(ratdrv_i2c_t *bus, uint32_t us);
/** Count err (< 0) in f; returns err. */
int ratdrv_fault(ratdrv_faults_t *f, int err);

#ifdef __cplusplus
}
#endif
#endif
