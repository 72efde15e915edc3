/* MPU-6050 driver (ratdrv_mpu6050.h). */
#include "ratdrv/ratdrv_mpu6050.h"

#include <string.h>

#define RESET_WAIT_US 100000u /* the register map's 100 ms after DEVICE_RESET */
#define RESET_POLLS 10u
#define DEG_TO_RAD 0.017453292519943295f
#define FS_16G_2000DPS 0x18u /* AFS_SEL / FS_SEL = 3 in bits 4:3 */

void ratdrv_mpu6050_cfg_default(ratdrv_mpu6050_cfg_t *cfg)
{
    cfg->addr = RATDRV_MPU6050_ADDR;
    cfg->who_am_i = RATDRV_MPU6050_WHO_AM_I_VALUE;
    cfg->dlpf_cfg = 2u;   /* 94 Hz accel / 98 Hz gyro: below the 250 Hz Nyquist of 500 Hz */
    cfg->smplrt_div = 1u; /* 1 kHz / 2 = 500 Hz, >= 480 Hz: 8.3 frames per 60 Hz tick */
}

float ratdrv_mpu6050_rate_hz(const ratdrv_mpu6050_cfg_t *cfg)
{
    /* the gyro output rate is 8 kHz with the DLPF off (0 or 7), 1 kHz otherwise */
    float base = (cfg->dlpf_cfg == 0u || cfg->dlpf_cfg == 7u) ? 8000.0f : 1000.0f;
    return base / (float)(1u + cfg->smplrt_div);
}

static int wr1(ratdrv_mpu6050_t *dev, uint8_t reg, uint8_t v)
{
    return ratdrv_i2c_write_reg(dev->bus, dev->cfg.addr, reg, &v, 1u);
}

static int rd(ratdrv_mpu6050_t *dev, uint8_t reg, uint8_t *v, size_t n)
{
    return ratdrv_i2c_read_reg(dev->bus, dev->cfg.addr, reg, v, n);
}

static int configure(ratdrv_mpu6050_t *dev)
{
    uint8_t v, cfgs[4], back[4];
    uint32_t i;
    int rc;
    if ((rc = rd(dev, RATDRV_MPU6050_WHO_AM_I, &v, 1u)) != RATDRV_OK) {
        return rc;
    }
    dev->who_am_i_read = v;
    if (v != dev->cfg.who_am_i) {
        return RATDRV_E_WHO_AM_I;
    }
    if ((rc = wr1(dev, RATDRV_MPU6050_PWR_MGMT_1, RATDRV_MPU6050_PWR_DEVICE_RESET)) != RATDRV_OK) {
        return rc;
    }
    for (i = 0;; i++) { /* DEVICE_RESET clears itself when the reset is done */
        ratdrv_delay(dev->bus, RESET_WAIT_US / RESET_POLLS);
        if ((rc = rd(dev, RATDRV_MPU6050_PWR_MGMT_1, &v, 1u)) != RATDRV_OK) {
            return rc;
        }
        if ((v & RATDRV_MPU6050_PWR_DEVICE_RESET) == 0u) {
            break;
        }
        if (i + 1u >= RESET_POLLS) {
            return RATDRV_E_TIMEOUT;
        }
    }
    /* wake (SLEEP is set after reset) on the X gyro's PLL, the register map's advice */
    if ((rc = wr1(dev, RATDRV_MPU6050_PWR_MGMT_1, RATDRV_MPU6050_CLKSEL_PLL_XGYRO)) != RATDRV_OK) {
        return rc;
    }
    /* SMPLRT_DIV, CONFIG, GYRO_CONFIG, ACCEL_CONFIG are consecutive: one burst */
    cfgs[0] = dev->cfg.smplrt_div;
    cfgs[1] = (uint8_t)(dev->cfg.dlpf_cfg & 0x07u);
    cfgs[2] = FS_16G_2000DPS;
    cfgs[3] = FS_16G_2000DPS;
    if ((rc = ratdrv_i2c_write_reg(dev->bus, dev->cfg.addr, RATDRV_MPU6050_SMPLRT_DIV, cfgs, 4u)) !=
        RATDRV_OK) {
        return rc;
    }
    if ((rc = wr1(dev, RATDRV_MPU6050_FIFO_EN, RATDRV_MPU6050_FIFO_EN_XYZG_ACCEL)) != RATDRV_OK) {
        return rc;
    }
    if ((rc = wr1(dev, RATDRV_MPU6050_USER_CTRL,
                  RATDRV_MPU6050_USER_FIFO_EN | RATDRV_MPU6050_USER_FIFO_RESET)) != RATDRV_OK) {
        return rc;
    }
    if ((rc = rd(dev, RATDRV_MPU6050_SMPLRT_DIV, back, 4u)) != RATDRV_OK) {
        return rc;
    }
    if (memcmp(back, cfgs, 4u) != 0) {
        return RATDRV_E_VERIFY;
    }
    if ((rc = rd(dev, RATDRV_MPU6050_INT_STATUS, &v, 1u)) != RATDRV_OK) { /* clears it */
        return rc;
    }
    return RATDRV_OK;
}

int ratdrv_mpu6050_init(ratdrv_mpu6050_t *dev, ratdrv_i2c_t *bus, const ratdrv_mpu6050_cfg_t *cfg)
{
    if (dev == NULL || bus == NULL) {
        return RATDRV_E_ARG;
    }
    memset(dev, 0, sizeof *dev);
    dev->bus = bus;
    if (cfg != NULL) {
        dev->cfg = *cfg;
    } else {
        ratdrv_mpu6050_cfg_default(&dev->cfg);
    }
    if (dev->cfg.addr == 0u) {
        dev->cfg.addr = RATDRV_MPU6050_ADDR;
    }
    if (dev->cfg.who_am_i == 0u) {
        dev->cfg.who_am_i = RATDRV_MPU6050_WHO_AM_I_VALUE;
    }
    if (dev->cfg.dlpf_cfg == 0xFFu) {
        dev->cfg.dlpf_cfg = 2u;
    }
    if (dev->cfg.addr > 0x7Fu || dev->cfg.dlpf_cfg > 7u) {
        return ratdrv_fault(&dev->faults, RATDRV_E_ARG);
    }
    return ratdrv_mpu6050_reinit(dev);
}

int ratdrv_mpu6050_reinit(ratdrv_mpu6050_t *dev)
{
    int rc;
    if (dev == NULL || dev->bus == NULL) {
        return RATDRV_E_ARG;
    }
    dev->ready = 0u;
    rc = configure(dev);
    if (rc != RATDRV_OK) {
        return ratdrv_fault(&dev->faults, rc);
    }
    dev->ready = 1u;
    return RATDRV_OK;
}

static int16_t be16(const uint8_t *p)
{
    return (int16_t)(uint16_t)(((uint16_t)p[0] << 8) | p[1]);
}

static int fifo_reset(ratdrv_mpu6050_t *dev)
{
    return wr1(dev, RATDRV_MPU6050_USER_CTRL,
               RATDRV_MPU6050_USER_FIFO_EN | RATDRV_MPU6050_USER_FIFO_RESET);
}

int ratdrv_mpu6050_read(ratdrv_mpu6050_t *dev, ratdrv_imu_sample_t *out)
{
    uint8_t buf[RATDRV_MPU6050_READ_FRAMES * RATDRV_MPU6050_FRAME_BYTES];
    int32_t sum[6] = {0, 0, 0, 0, 0, 0};
    uint8_t st, cnt[2];
    uint16_t n_frames, left, j;
    int rc, k;
    if (dev == NULL || out == NULL) {
        return RATDRV_E_ARG;
    }
    memset(out, 0, sizeof *out);
    if (!dev->ready) {
        return ratdrv_fault(&dev->faults, RATDRV_E_NOT_READY);
    }
    dev->ticks++;
    if ((rc = rd(dev, RATDRV_MPU6050_INT_STATUS, &st, 1u)) != RATDRV_OK) {
        return ratdrv_fault(&dev->faults, rc);
    }
    if ((st & RATDRV_MPU6050_INT_FIFO_OFLOW) != 0u) {
        /* the FIFO dropped its oldest bytes: the frame boundaries are lost, start afresh */
        dev->overflows++;
        (void)fifo_reset(dev);
        return ratdrv_fault(&dev->faults, RATDRV_E_FIFO_OVERFLOW);
    }
    if ((rc = rd(dev, RATDRV_MPU6050_FIFO_COUNTH, cnt, 2u)) != RATDRV_OK) {
        return ratdrv_fault(&dev->faults, rc);
    }
    n_frames = (uint16_t)((((uint16_t)cnt[0] << 8) | cnt[1]) / RATDRV_MPU6050_FRAME_BYTES);
    if (n_frames == 0u) {
        uint8_t pwr;
        /* no frame in a whole tick: a chip that reset is asleep with its FIFO off */
        if ((rc = rd(dev, RATDRV_MPU6050_PWR_MGMT_1, &pwr, 1u)) != RATDRV_OK) {
            return ratdrv_fault(&dev->faults, rc);
        }
        if (pwr != RATDRV_MPU6050_CLKSEL_PLL_XGYRO) {
            dev->ready = 0u;
            return ratdrv_fault(&dev->faults, RATDRV_E_DEVICE_RESET);
        }
        return ratdrv_fault(&dev->faults, RATDRV_E_NO_DATA);
    }
    for (left = n_frames; left > 0u;) { /* bounded: at most 1024 / 12 frames */
        uint16_t m = left < RATDRV_MPU6050_READ_FRAMES ? left : (uint16_t)RATDRV_MPU6050_READ_FRAMES;
        if ((rc = rd(dev, RATDRV_MPU6050_FIFO_R_W, buf, (size_t)m * RATDRV_MPU6050_FRAME_BYTES)) !=
            RATDRV_OK) {
            /* a frame boundary may be lost with the partial read */
            (void)fifo_reset(dev);
            return ratdrv_fault(&dev->faults, rc);
        }
        for (j = 0; j < m; j++) {
            for (k = 0; k < 6; k++) {
                sum[k] += be16(&buf[j * RATDRV_MPU6050_FRAME_BYTES + 2u * (uint16_t)k]);
            }
        }
        left = (uint16_t)(left - m);
    }
    for (k = 0; k < 3; k++) {
        /* the mean in LSB first (exact in float for these sums), then one scaling */
        float acc = (float)sum[k] / (float)n_frames;
        float gyr = (float)sum[3 + k] / (float)n_frames;
        out->acc[k] = acc * (RATDRV_STANDARD_GRAVITY / RATDRV_MPU6050_ACC_LSB_PER_G);
        out->gyro[k] = gyr * (DEG_TO_RAD / RATDRV_MPU6050_GYRO_LSB_PER_DPS);
    }
    out->n_frames = n_frames;
    dev->frames += n_frames;
    return RATDRV_OK;
}
