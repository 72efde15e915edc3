/* The board layer of the ports with real drivers (ratboard.h). */
#include "ratboard.h"

#include <math.h>
#include <string.h>

void ratboard_cfg_default(ratboard_cfg_t *cfg)
{
    memset(cfg, 0, sizeof *cfg);
    cfg->feet = (uint8_t)RATDRV_FEET_ADC;
    cfg->adc_variant = (uint8_t)RATDRV_ADS1115;
    cfg->adc_schedule = (uint8_t)RATDRV_ADS_SINGLE_SHOT;
    cfg->bus_recovery = 1u;
    cfg->foot_n_per_v = RATBOARD_FOOT_N_PER_V;
    cfg->foot_v_zero = 0.0f;
    cfg->contact_n = RATBOARD_CONTACT_N;
    ratdrv_pca9685_cfg_default(&cfg->pwm);
    ratdrv_pca9685_cal_default(&cfg->pwm_cal);
    ratdrv_mpu6050_cfg_default(&cfg->imu);
}

size_t ratboard_sizeof(int which)
{
    switch (which) {
    case 0: return sizeof(ratboard_t);
    case 1: return sizeof(ratboard_cfg_t);
    case 2: return sizeof(ratboard_status_t);
    default: return 0u;
    }
}

int ratboard_init(ratboard_t *b, const ratboard_cfg_t *cfg, ratdrv_i2c_t *bus)
{
    ratdrv_board_cfg_t bc;
    ratdrv_ads1x15_cfg_t ac;
    int rc, first = RATDRV_OK;
    if (b == NULL || cfg == NULL || bus == NULL ||
        (cfg->feet == (uint8_t)RATDRV_FEET_GPIO && cfg->gpio_read == NULL)) {
        return RATDRV_E_ARG;
    }
    memset(b, 0, sizeof *b);
    b->cfg = *cfg;
    b->bus = bus;
    /* every device is tried, so that the status says what was found; the board then
       latches the first that failed */
    rc = ratdrv_pca9685_init(&b->pwm, bus, &b->cfg.pwm, &b->cfg.pwm_cal);
    first = rc;
    rc = ratdrv_mpu6050_init(&b->imu, bus, &b->cfg.imu);
    first = first != RATDRV_OK ? first : rc;
    if (cfg->feet == (uint8_t)RATDRV_FEET_ADC) {
        ratdrv_ads1x15_cfg_default(&ac, cfg->adc_variant);
        ac.schedule = cfg->adc_schedule;
        rc = ratdrv_ads1x15_init(&b->adc, bus, &ac);
        first = first != RATDRV_OK ? first : rc;
    } else if (cfg->feet == (uint8_t)RATDRV_FEET_GPIO) {
        rc = ratdrv_gpio_feet_init(&b->gpio, cfg->gpio_read, cfg->gpio_ctx, &cfg->gpio);
        first = first != RATDRV_OK ? first : rc;
    }
    memset(&bc, 0, sizeof bc);
    bc.max_bad_ticks = cfg->max_bad_ticks;
    bc.feet = cfg->feet;
    bc.bus_recovery = cfg->bus_recovery;
    bc.output_enable = cfg->output_enable;
    bc.oe_ctx = cfg->oe_ctx;
    rc = ratdrv_board_init(&b->board, &bc, bus, &b->pwm, &b->imu, &b->adc, &b->gpio);
    first = first != RATDRV_OK ? first : rc;
    b->init_rc = first;
    b->was_safe = b->board.safe;
    return first;
}

int ratboard_output(ratboard_t *b, const ratfw_servo_out_t *out)
{
    uint16_t off[RATDRV_PCA9685_N_SERVOS] = {0};
    if (b == NULL || out == NULL) {
        return RATDRV_E_ARG;
    }
    /* RATFW_N_SERVOS == RATDRV_PCA9685_N_SERVOS (checked below) */
    return ratdrv_board_output(&b->board, out->enabled ? out->pulse_us : off, out->enabled != 0u);
}

int ratboard_input(ratboard_t *b, ratfw_sensor_sample_t *s)
{
    uint8_t k, contacts = 0u;
    if (b == NULL || s == NULL) {
        return 0;
    }
    (void)ratdrv_board_input(&b->board, &b->last);
    memset(s, 0, sizeof *s);
    s->quat[0] = 1.0f; /* no sensor measures them (ratboard.h) */
    for (k = 0; k < 3u; k++) {
        s->acc[k] = b->last.imu.acc[k];
        s->gyro[k] = b->last.imu.gyro[k];
    }
    for (k = 0; k < 4u; k++) {
        float f;
        if (b->cfg.feet == (uint8_t)RATDRV_FEET_GPIO) {
            f = b->last.foot[k]; /* 1 pressed, 0 released: the threshold is 0.5 */
            contacts = b->last.contacts;
        } else {
            f = (b->last.foot[k] - b->cfg.foot_v_zero) * b->cfg.foot_n_per_v;
            if (f > b->cfg.contact_n) {
                contacts = (uint8_t)(contacts | (1u << k));
            }
        }
        s->foot_force[k] = f;
    }
    s->contacts = contacts;
    if (!b->last.valid) {
        s->acc[0] = NAN; /* the core counts it (and faults an armed robot after a few) */
        b->invalid++;
        return 0;
    }
    return 1;
}

int ratboard_recover(ratboard_t *b)
{
    return b == NULL ? RATDRV_E_ARG : ratdrv_board_recover(&b->board);
}

static void add_faults(uint32_t *sum, const ratdrv_faults_t *f)
{
    unsigned k;
    for (k = 1u; k < (unsigned)RATDRV_N_ERR; k++) {
        sum[k - 1u] += f->count[k];
    }
}

void ratboard_status(const ratboard_t *b, ratboard_status_t *st)
{
    uint8_t k;
    memset(st, 0, sizeof *st);
    st->board_ticks = b->board.ticks;
    st->bad_ticks = b->board.bad_ticks_total;
    st->safe_entries = b->board.safe_entries;
    st->i2c_xfers = b->bus->n_xfers;
    st->i2c_failed = b->bus->n_failed;
    st->fifo_overflows = b->imu.overflows;
    st->imu_frames = b->imu.frames;
    add_faults(st->faults, &b->pwm.faults);
    add_faults(st->faults, &b->imu.faults);
    add_faults(st->faults, &b->adc.faults);
    add_faults(st->faults, &b->gpio.faults);
    if (b->pwm.ready) {
        st->devices |= (uint8_t)RATBOARD_DEV_PWM;
        st->pwm_hz = b->cfg.pwm.osc_hz / (4096.0f * (float)(b->pwm.prescale + 1u));
    }
    if (b->imu.ready) {
        st->devices |= (uint8_t)RATBOARD_DEV_IMU;
        st->imu_rate_hz = ratdrv_mpu6050_rate_hz(&b->imu.cfg);
    }
    st->imu_frames_per_tick = (float)b->last.imu.n_frames;
    st->feet_kind = b->cfg.feet;
    st->adc_variant = 255u;
    if (b->cfg.feet == (uint8_t)RATDRV_FEET_ADC) {
        st->adc_addr = b->adc.cfg.addr;
        st->adc_variant = b->adc.cfg.variant;
        if (b->adc.ready) {
            st->devices |= (uint8_t)RATBOARD_DEV_ADC;
        }
    } else if (b->cfg.feet == (uint8_t)RATDRV_FEET_GPIO) {
        st->devices |= (uint8_t)RATBOARD_DEV_GPIO;
    }
    if (b->cfg.output_enable != NULL) {
        st->devices |= (uint8_t)RATBOARD_DEV_OE;
    }
    for (k = 0; k < 4u; k++) {
        st->foot_v[k] = b->last.foot[k];
        st->foot_force[k] = b->cfg.feet == (uint8_t)RATDRV_FEET_GPIO
                                ? b->last.foot[k]
                                : (b->last.foot[k] - b->cfg.foot_v_zero) * b->cfg.foot_n_per_v;
        if (st->foot_force[k] > b->cfg.contact_n && b->cfg.feet == (uint8_t)RATDRV_FEET_ADC) {
            st->contacts = (uint8_t)(st->contacts | (1u << k));
        }
    }
    if (b->cfg.feet == (uint8_t)RATDRV_FEET_GPIO) {
        st->contacts = b->last.contacts;
    }
    st->pwm_addr = b->pwm.cfg.addr;
    st->imu_addr = b->imu.cfg.addr;
    st->who_am_i = b->imu.who_am_i_read;
    st->pwm_prescale = b->pwm.prescale;
    st->safe = b->board.safe;
    st->reason = b->board.reason;
    st->last_error = b->board.last_error;
}

int ratboard_safe_changed(ratboard_t *b)
{
    if (b->board.safe != b->was_safe) {
        b->was_safe = b->board.safe;
        return 1;
    }
    return 0;
}

/* the core's servos are the servo board's */
typedef char ratboard_n_servos_check[(RATFW_N_SERVOS == RATDRV_PCA9685_N_SERVOS) ? 1 : -1];
