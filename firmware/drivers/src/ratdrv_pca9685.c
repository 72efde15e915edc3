/* PCA9685 servo-board driver (ratdrv_pca9685.h). */
#include "ratdrv/ratdrv_pca9685.h"

#include <string.h>

#define PRESCALE_MIN 3u
#define PRESCALE_MAX 255u
#define OSC_STARTUP_US 500u /* datasheet: oscillator start-up after clearing SLEEP */
#define GENERAL_CALL 0x00u
#define SWRST_BYTE 0x06u
#define COUNTS_PER_PERIOD 4096.0f

void ratdrv_pca9685_cfg_default(ratdrv_pca9685_cfg_t *cfg)
{
    cfg->osc_hz = RATDRV_PCA9685_OSC_HZ;
    cfg->pwm_hz = RATDRV_PCA9685_PWM_HZ;
    cfg->addr = RATDRV_PCA9685_ADDR;
    cfg->soft_reset = 1u;
}

void ratdrv_pca9685_cal_default(ratdrv_pca9685_cal_t *cal)
{
    uint8_t k;
    for (k = 0; k < RATDRV_PCA9685_N_SERVOS; k++) {
        cal->channel[k] = k;
        cal->min_us[k] = 700u;
        cal->max_us[k] = 2300u;
    }
}

uint8_t ratdrv_pca9685_prescale(float osc_hz, float pwm_hz)
{
    float p;
    if (!(osc_hz > 0.0f) || !(pwm_hz > 0.0f)) {
        return PRESCALE_MAX;
    }
    p = osc_hz / (COUNTS_PER_PERIOD * pwm_hz) + 0.5f; /* round half up, then - 1 */
    if (p < (float)(PRESCALE_MIN + 1u)) {
        return (uint8_t)PRESCALE_MIN;
    }
    if (p >= (float)(PRESCALE_MAX + 1u)) {
        return (uint8_t)PRESCALE_MAX;
    }
    return (uint8_t)((uint32_t)p - 1u);
}

uint16_t ratdrv_pca9685_counts(const ratdrv_pca9685_t *dev, uint16_t pulse_us)
{
    float c;
    if (pulse_us == 0u || !(dev->us_per_count > 0.0f)) {
        return 0u;
    }
    c = (float)pulse_us / dev->us_per_count + 0.5f;
    if (c < 1.0f) {
        return 1u;
    }
    if (c > 4095.0f) {
        return 4095u;
    }
    return (uint16_t)c;
}

static int cal_valid(const ratdrv_pca9685_cal_t *cal)
{
    uint16_t used = 0u;
    uint8_t k;
    for (k = 0; k < RATDRV_PCA9685_N_SERVOS; k++) {
        uint16_t bit;
        if (cal->channel[k] >= RATDRV_PCA9685_N_CHANNELS || cal->min_us[k] == 0u ||
            cal->min_us[k] > cal->max_us[k]) {
            return 0;
        }
        bit = (uint16_t)(1u << cal->channel[k]);
        if ((used & bit) != 0u) {
            return 0;
        }
        used |= bit;
    }
    return 1;
}

int ratdrv_pca9685_all_off(ratdrv_pca9685_t *dev)
{
    const uint8_t off = RATDRV_PCA9685_FULL;
    int rc = ratdrv_i2c_write_reg(dev->bus, dev->cfg.addr, RATDRV_PCA9685_ALL_LED_OFF_H, &off, 1u);
    if (rc == RATDRV_OK) {
        dev->driving = 0u;
    }
    return ratdrv_fault(&dev->faults, rc);
}

static int configure(ratdrv_pca9685_t *dev)
{
    /* ALL_LED_ON_L..ALL_LED_OFF_H: on 0, full-off (full-off wins over any on) */
    static const uint8_t all_off[4] = {0u, 0u, 0u, RATDRV_PCA9685_FULL};
    uint8_t b, rd[2];
    int rc;
    ratdrv_i2c_t *bus = dev->bus;
    const uint8_t a = dev->cfg.addr;

    if (dev->cfg.soft_reset) {
        b = SWRST_BYTE;
        rc = ratdrv_i2c_transfer(bus, GENERAL_CALL, &b, 1u, NULL, 0u);
        if (rc != RATDRV_OK) {
            return rc;
        }
    }
    /* asleep with auto-increment: PRE_SCALE is writable only while SLEEP = 1 */
    b = RATDRV_PCA9685_MODE1_SLEEP | RATDRV_PCA9685_MODE1_AI;
    if ((rc = ratdrv_i2c_write_reg(bus, a, RATDRV_PCA9685_MODE1, &b, 1u)) != RATDRV_OK) {
        return rc;
    }
    if ((rc = ratdrv_i2c_write_reg(bus, a, RATDRV_PCA9685_ALL_LED_ON_L, all_off, 4u)) != RATDRV_OK) {
        return rc;
    }
    dev->driving = 0u;
    if ((rc = ratdrv_i2c_write_reg(bus, a, RATDRV_PCA9685_PRE_SCALE, &dev->prescale, 1u)) !=
        RATDRV_OK) {
        return rc;
    }
    b = RATDRV_PCA9685_MODE2_OUTDRV; /* totem pole, not inverted, outputs change on STOP */
    if ((rc = ratdrv_i2c_write_reg(bus, a, RATDRV_PCA9685_MODE2, &b, 1u)) != RATDRV_OK) {
        return rc;
    }
    b = dev->mode1; /* wake; RESTART is not needed: every channel is rewritten each tick */
    if ((rc = ratdrv_i2c_write_reg(bus, a, RATDRV_PCA9685_MODE1, &b, 1u)) != RATDRV_OK) {
        return rc;
    }
    ratdrv_delay(bus, OSC_STARTUP_US);
    /* read back: MODE1 and MODE2 in one auto-increment read, then PRE_SCALE */
    if ((rc = ratdrv_i2c_read_reg(bus, a, RATDRV_PCA9685_MODE1, rd, 2u)) != RATDRV_OK) {
        return rc;
    }
    if ((uint8_t)(rd[0] & (uint8_t)~RATDRV_PCA9685_MODE1_RESTART) != dev->mode1 ||
        (rd[1] & 0x1Fu) != RATDRV_PCA9685_MODE2_OUTDRV) {
        return RATDRV_E_VERIFY;
    }
    if ((rc = ratdrv_i2c_read_reg(bus, a, RATDRV_PCA9685_PRE_SCALE, rd, 1u)) != RATDRV_OK) {
        return rc;
    }
    return rd[0] == dev->prescale ? RATDRV_OK : RATDRV_E_VERIFY;
}

int ratdrv_pca9685_init(ratdrv_pca9685_t *dev, ratdrv_i2c_t *bus, const ratdrv_pca9685_cfg_t *cfg,
                        const ratdrv_pca9685_cal_t *cal)
{
    uint8_t k;
    if (dev == NULL || bus == NULL) {
        return RATDRV_E_ARG;
    }
    memset(dev, 0, sizeof *dev);
    dev->bus = bus;
    if (cfg != NULL) {
        dev->cfg = *cfg;
    } else {
        ratdrv_pca9685_cfg_default(&dev->cfg);
    }
    if (dev->cfg.osc_hz <= 0.0f) {
        dev->cfg.osc_hz = RATDRV_PCA9685_OSC_HZ;
    }
    if (dev->cfg.pwm_hz <= 0.0f) {
        dev->cfg.pwm_hz = RATDRV_PCA9685_PWM_HZ;
    }
    if (dev->cfg.addr == 0u) {
        dev->cfg.addr = RATDRV_PCA9685_ADDR;
    }
    if (cal != NULL) {
        dev->cal = *cal;
    } else {
        ratdrv_pca9685_cal_default(&dev->cal);
    }
    if (!cal_valid(&dev->cal) || dev->cfg.addr > 0x7Fu) {
        return ratdrv_fault(&dev->faults, RATDRV_E_ARG);
    }
    dev->prescale = ratdrv_pca9685_prescale(dev->cfg.osc_hz, dev->cfg.pwm_hz);
    /* one count lasts (prescale + 1) oscillator periods */
    dev->us_per_count = (float)(dev->prescale + 1u) * 1.0e6f / dev->cfg.osc_hz;
    dev->mode1 = RATDRV_PCA9685_MODE1_AI;
    dev->first_ch = RATDRV_PCA9685_N_CHANNELS - 1u;
    dev->last_ch = 0u;
    for (k = 0; k < RATDRV_PCA9685_N_SERVOS; k++) {
        if (dev->cal.channel[k] < dev->first_ch) {
            dev->first_ch = dev->cal.channel[k];
        }
        if (dev->cal.channel[k] > dev->last_ch) {
            dev->last_ch = dev->cal.channel[k];
        }
    }
    return ratdrv_pca9685_reinit(dev);
}

int ratdrv_pca9685_reinit(ratdrv_pca9685_t *dev)
{
    int rc;
    if (dev == NULL || dev->bus == NULL || dev->us_per_count <= 0.0f) {
        return RATDRV_E_ARG;
    }
    dev->ready = 0u;
    rc = configure(dev);
    if (rc != RATDRV_OK) {
        (void)ratdrv_pca9685_all_off(dev); /* best effort */
        return ratdrv_fault(&dev->faults, rc);
    }
    dev->ready = 1u;
    return RATDRV_OK;
}

int ratdrv_pca9685_check(ratdrv_pca9685_t *dev)
{
    uint8_t m;
    int rc = ratdrv_i2c_read_reg(dev->bus, dev->cfg.addr, RATDRV_PCA9685_MODE1, &m, 1u);
    if (rc != RATDRV_OK) {
        return ratdrv_fault(&dev->faults, rc);
    }
    if ((uint8_t)(m & (uint8_t)~RATDRV_PCA9685_MODE1_RESTART) != dev->mode1) {
        /* power-up MODE1 is 0x11: asleep, no auto-increment. Until init: refuse. */
        dev->ready = 0u;
        dev->driving = 0u;
        dev->resets_detected++;
        return ratdrv_fault(&dev->faults, RATDRV_E_DEVICE_RESET);
    }
    return RATDRV_OK;
}

int ratdrv_pca9685_write(ratdrv_pca9685_t *dev, const uint16_t pulse_us[RATDRV_PCA9685_N_SERVOS])
{
    /* register byte + 4 per channel of the span */
    uint8_t buf[1u + 4u * RATDRV_PCA9685_N_CHANNELS];
    uint8_t k, ch, n_ch;
    uint8_t any = 0u;
    int rc;
    if (dev == NULL || pulse_us == NULL) {
        return RATDRV_E_ARG;
    }
    if (!dev->ready) {
        return ratdrv_fault(&dev->faults, RATDRV_E_NOT_READY);
    }
    if ((rc = ratdrv_pca9685_check(dev)) != RATDRV_OK) {
        return rc;
    }
    n_ch = (uint8_t)(dev->last_ch - dev->first_ch + 1u);
    buf[0] = (uint8_t)(RATDRV_PCA9685_LED0_ON_L + 4u * dev->first_ch);
    for (ch = 0; ch < n_ch; ch++) { /* channels in the span without a servo: full-off */
        buf[1u + 4u * ch] = 0u;
        buf[2u + 4u * ch] = 0u;
        buf[3u + 4u * ch] = 0u;
        buf[4u + 4u * ch] = RATDRV_PCA9685_FULL;
    }
    for (k = 0; k < RATDRV_PCA9685_N_SERVOS; k++) {
        uint16_t us = pulse_us[k];
        uint16_t off;
        uint8_t *p = &buf[1u + 4u * (uint8_t)(dev->cal.channel[k] - dev->first_ch)];
        if (us == 0u) {
            continue; /* full-off */
        }
        if (us < dev->cal.min_us[k]) {
            us = dev->cal.min_us[k];
        } else if (us > dev->cal.max_us[k]) {
            us = dev->cal.max_us[k];
        }
        off = ratdrv_pca9685_counts(dev, us);
        p[2] = (uint8_t)(off & 0xFFu);
        p[3] = (uint8_t)(off >> 8); /* bit 4 clear: not full-off */
        any = 1u;
    }
    rc = ratdrv_i2c_transfer(dev->bus, dev->cfg.addr, buf, 1u + 4u * (size_t)n_ch, NULL, 0u);
    if (rc != RATDRV_OK) {
        /* the chip keeps the previous tick's registers; the board decides on a fault */
        return ratdrv_fault(&dev->faults, rc);
    }
    dev->driving = any;
    dev->writes++;
    return RATDRV_OK;
}
