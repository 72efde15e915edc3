/* fake_chips.h - a small register-level fake of the board's three chips (PCA9685, MPU-6050,
 * ADS1x15) behind the drivers' I2C ops table: register files with the behaviour the drivers
 * rely on. Shared by the host unit tests (test_drivers.c, ctest) and the Cortex-M4F
 * instruction-count image (ports/qemu-netduinoplus2/drivers_bench.c); the Python device
 * models (rat_hil/devices) are the thorough, datasheet-level check. */
#ifndef FAKE_CHIPS_H
#define FAKE_CHIPS_H

#include "ratdrv/ratdrv_i2c.h"

typedef struct fake {
    uint8_t pca[256];
    uint8_t mpu[128];
    uint16_t ads_cfg, ads_conv;
    uint8_t ads_ptr;
    uint16_t fifo_frames; /* frames the MPU reports (the caller sets them per tick) */
    int nack_left;        /* transfers to NACK */
    int oe_on;            /* the OE line as the board drives it */
    uint32_t xfers;
} fake_t;

/** The PCA9685's power-on registers (MODE1 0x11: asleep; every channel full-off). */
void fake_pca_power_on(fake_t *f);
/** All three chips at power-on (the MPU-6050 asleep, WHO_AM_I 0x68). */
void fake_power_on(fake_t *f);
/** A ratdrv_i2c_xfer_fn: ctx is the fake_t. */
int fake_xfer(void *ctx, uint8_t addr, const uint8_t *wr, size_t n_wr, uint8_t *rd,
              size_t n_rd);

#endif /* FAKE_CHIPS_H */
