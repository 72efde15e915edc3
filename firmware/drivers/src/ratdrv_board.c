/* Board aggregation (ratdrv_board.h). */
#include "ratdrv/ratdrv_board.h"

#include <string.h>

#define DEFAULT_MAX_BAD_TICKS 15u /* 250 ms at 60 Hz: the core's default watchdog */

static void set_oe(ratdrv_board_t *b, uint8_t on)
{
    if (b->cfg.output_enable != NULL) {
        /* a GPIO write, not the bus: a failure is retried by the next call */
        if (b->cfg.output_enable(b->cfg.oe_ctx, on) == RATDRV_OK) {
            b->oe_on = on;
        }
    }
}

static void go_safe(ratdrv_board_t *b, uint8_t reason)
{
    if (!b->safe) {
        b->safe_entries++;
        b->reason = reason;
    }
    b->safe = 1u;
    set_oe(b, 0u); /* first: it works with the bus dead */
    (void)ratdrv_pca9685_all_off(b->pwm); /* a reset chip is off already; best effort */
}

static void note(ratdrv_board_t *b, int rc)
{
    if (rc != RATDRV_OK) {
        b->tick_bad = 1u;
        b->last_error = (int8_t)rc;
        if (rc == RATDRV_E_BUS_STUCK && b->cfg.bus_recovery && b->bus->recover != NULL) {
            b->bus_recoveries++;
            (void)b->bus->recover(b->bus->ctx);
        }
    }
}

static int init_all(ratdrv_board_t *b)
{
    int rc = ratdrv_pca9685_reinit(b->pwm);
    if (rc != RATDRV_OK) {
        note(b, rc);
        go_safe(b, RATDRV_REASON_PWM_INIT);
        return rc;
    }
    if ((rc = ratdrv_mpu6050_reinit(b->imu)) != RATDRV_OK) {
        note(b, rc);
        go_safe(b, RATDRV_REASON_IMU_INIT);
        return rc;
    }
    if (b->cfg.feet == RATDRV_FEET_ADC) {
        ratdrv_ads1x15_cfg_t c = b->adc->cfg;
        if ((rc = ratdrv_ads1x15_init(b->adc, b->bus, &c)) != RATDRV_OK) {
            note(b, rc);
            go_safe(b, RATDRV_REASON_FEET_INIT);
            return rc;
        }
    }
    return RATDRV_OK;
}

int ratdrv_board_init(ratdrv_board_t *b, const ratdrv_board_cfg_t *cfg, ratdrv_i2c_t *bus,
                      ratdrv_pca9685_t *pwm, ratdrv_mpu6050_t *imu, ratdrv_ads1x15_t *adc,
                      ratdrv_gpio_feet_t *gpio)
{
    if (b == NULL || cfg == NULL || bus == NULL || pwm == NULL || imu == NULL ||
        (cfg->feet == RATDRV_FEET_ADC && adc == NULL) ||
        (cfg->feet == RATDRV_FEET_GPIO && gpio == NULL) || cfg->feet > RATDRV_FEET_GPIO) {
        return RATDRV_E_ARG;
    }
    memset(b, 0, sizeof *b);
    b->cfg = *cfg;
    set_oe(b, 0u); /* nothing before ARM */
    if (b->cfg.max_bad_ticks == 0u) {
        b->cfg.max_bad_ticks = DEFAULT_MAX_BAD_TICKS;
    }
    b->bus = bus;
    b->pwm = pwm;
    b->imu = imu;
    b->adc = adc;
    b->gpio = gpio;
    /* the caller ran each device's init (its configuration); a device that did not come up
     * puts the board in its safe state with the reason */
    if (!pwm->ready) {
        go_safe(b, RATDRV_REASON_PWM_INIT);
        b->last_error = pwm->faults.last;
        return pwm->faults.last != 0 ? pwm->faults.last : RATDRV_E_NOT_READY;
    }
    if (!imu->ready) {
        go_safe(b, RATDRV_REASON_IMU_INIT);
        b->last_error = imu->faults.last;
        return imu->faults.last != 0 ? imu->faults.last : RATDRV_E_NOT_READY;
    }
    if (cfg->feet == RATDRV_FEET_ADC && !adc->ready) {
        go_safe(b, RATDRV_REASON_FEET_INIT);
        b->last_error = adc->faults.last;
        return adc->faults.last != 0 ? adc->faults.last : RATDRV_E_NOT_READY;
    }
    (void)ratdrv_pca9685_all_off(pwm); /* init left it off; nothing before ARM */
    return RATDRV_OK;
}

int ratdrv_board_output(ratdrv_board_t *b, const uint16_t pulse_us[RATDRV_PCA9685_N_SERVOS],
                        int armed)
{
    int rc;
    if (b == NULL || pulse_us == NULL) {
        return RATDRV_E_ARG;
    }
    b->tick_bad = 0u;
    if (b->safe || !armed) {
        set_oe(b, 0u);
        if (b->pwm->driving || (armed == 0 && b->armed)) {
            rc = ratdrv_pca9685_all_off(b->pwm);
        } else if (b->pwm->ready) {
            rc = ratdrv_pca9685_check(b->pwm); /* a reset must show while disarmed too */
        } else {
            rc = RATDRV_OK; /* safe and not ready: nothing to check until recover */
        }
        b->armed = (uint8_t)(armed != 0);
        if (rc == RATDRV_E_DEVICE_RESET) {
            go_safe(b, RATDRV_REASON_PWM_RESET);
        }
        note(b, rc);
        return rc;
    }
    b->armed = 1u;
    rc = ratdrv_pca9685_write(b->pwm, pulse_us);
    if (rc == RATDRV_E_DEVICE_RESET || rc == RATDRV_E_NOT_READY) {
        go_safe(b, RATDRV_REASON_PWM_RESET);
    } else if (rc == RATDRV_OK && !b->oe_on) {
        set_oe(b, 1u); /* after the first good write: never the stale registers */
    }
    note(b, rc);
    return rc;
}

int ratdrv_board_input(ratdrv_board_t *b, ratdrv_board_sample_t *out)
{
    int rc, first = RATDRV_OK;
    uint8_t k;
    if (b == NULL || out == NULL) {
        return RATDRV_E_ARG;
    }
    memset(out, 0, sizeof *out);
    if (b->tick_bad) {
        first = b->last_error;
    }
    rc = ratdrv_mpu6050_read(b->imu, &out->imu);
    if (rc == RATDRV_E_DEVICE_RESET) {
        /* the IMU lost its setup (power glitch): set it up again, this tick has no sample */
        (void)ratdrv_mpu6050_reinit(b->imu);
    }
    note(b, rc);
    if (first == RATDRV_OK) {
        first = rc;
    }
    if (b->cfg.feet == RATDRV_FEET_ADC) {
        rc = ratdrv_ads1x15_read(b->adc);
        note(b, rc);
        if (first == RATDRV_OK) {
            first = rc;
        }
        for (k = 0; k < RATDRV_ADS1X15_N_CH; k++) {
            out->foot[k] = b->adc->volts[k];
        }
        out->foot_fresh = b->adc->fresh;
    } else if (b->cfg.feet == RATDRV_FEET_GPIO) {
        rc = ratdrv_gpio_feet_read(b->gpio);
        note(b, rc);
        if (first == RATDRV_OK) {
            first = rc;
        }
        out->contacts = b->gpio->contacts;
        for (k = 0; k < RATDRV_GPIO_N_FEET; k++) {
            out->foot[k] = (b->gpio->contacts >> k) & 1u ? 1.0f : 0.0f;
        }
        out->foot_fresh = 0x0Fu;
    }
    b->ticks++;
    if (b->tick_bad) {
        b->bad_ticks_total++;
        if (b->bad_ticks < UINT16_MAX) {
            b->bad_ticks++;
        }
        if (b->bad_ticks >= b->cfg.max_bad_ticks) {
            go_safe(b, RATDRV_REASON_BAD_TICKS);
        }
    } else {
        b->bad_ticks = 0u;
    }
    out->valid = (uint8_t)(!b->tick_bad && out->imu.n_frames > 0u);
    return first;
}

int ratdrv_board_recover(ratdrv_board_t *b)
{
    int rc;
    if (b == NULL) {
        return RATDRV_E_ARG;
    }
    if (b->armed) {
        return RATDRV_E_NOT_READY;
    }
    if (b->bus->recover != NULL) {
        (void)b->bus->recover(b->bus->ctx);
    }
    b->safe = 0u;
    b->reason = RATDRV_REASON_NONE;
    b->bad_ticks = 0u;
    rc = init_all(b);
    return rc;
}
