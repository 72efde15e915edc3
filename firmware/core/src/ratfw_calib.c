/*
 * ratfw_calib.c - the calibrations: servo (ratfw_servo.c maps with it), IMU, foot contact
 * thresholds, the estimator's servo model and its leg table; their defaults, upload (only
 * while DISARMED), read-back (RAT_CALIB*, RAT_EST_LEGS, RAT_EST_SERVO, with hashes) and the
 * foot thresholds
 * applied to a sample.
 */
#include <math.h>
#include <string.h>

#include "ratfw_internal.h"

void core_send_calib(ratfw_t *fw, uint8_t servo, uint8_t result)
{
    ratfw_msg_calib_t m;
    const ratfw_servo_cal_t *cal = ratfw_calibration(fw, servo);
    memset(&m, 0, sizeof m);
    m.calibration_hash = ratfw_calibration_hash(fw);
    if (cal != NULL) {
        m.cal = *cal;
    }
    m.servo = servo;
    m.result = result;
    fw->link_ops->send_calib(fw, &m);
}

void core_send_calib_imu(ratfw_t *fw, uint8_t result)
{
    ratfw_msg_calib_imu_t m;
    memset(&m, 0, sizeof m);
    m.imu_calibration_hash = ratfw_imu_calibration_hash(fw);
    m.v = *ratfw_imu_calibration(fw);
    m.result = result;
    fw->link_ops->send_calib_imu(fw, &m);
}

void core_send_calib_feet(ratfw_t *fw, uint8_t result)
{
    ratfw_msg_calib_feet_t m;
    memset(&m, 0, sizeof m);
    m.foot_calibration_hash = ratfw_foot_calibration_hash(fw);
    memcpy(m.threshold, fw->foot_cal.threshold, sizeof m.threshold);
    m.result = result;
    fw->link_ops->send_calib_feet(fw, &m);
}

void core_send_est_legs(ratfw_t *fw, uint8_t row, uint8_t result)
{
    ratfw_msg_est_legs_t m;
    memset(&m, 0, sizeof m);
    m.leg_table_hash = ratfw_est_legs_hash(&fw->est.legs);
    if (row < RATFW_EST_LEG_ROWS) {
        memcpy(m.coef, fw->est.legs.poly[row / 3u][row % 3u], sizeof m.coef);
    }
    m.row = row;
    m.result = result;
    fw->link_ops->send_est_legs(fw, &m);
}

void core_send_est_servo(ratfw_t *fw, uint8_t result, uint8_t refused)
{
    ratfw_msg_est_servo_t m;
    memset(&m, 0, sizeof m);
    m.servo_model_hash = ratfw_est_servo_model_hash(&fw->est.servo_model);
    m.model = fw->est.servo_model;
    m.result = result;
    m.refused = refused;
    fw->link_ops->send_est_servo(fw, &m);
}

/* ---- defaults ---------------------------------------------------------------------------- */

int ratfw_foot_cal_valid(const float threshold[RATFW_N_FEET])
{
    uint32_t k;
    if (threshold == NULL) {
        return 0;
    }
    for (k = 0u; k < RATFW_N_FEET; ++k) {
        float t = threshold[k];
        if (!isnan(t) && !(fabsf(t) <= RATFW_FOOT_THRESHOLD_MAX)) { /* also refuses inf */
            return 0;
        }
    }
    return 1;
}

uint32_t ratfw_foot_cal_hash(const float threshold[RATFW_N_FEET])
{
    uint8_t b[RATFW_N_FEET * 4u];
    uint32_t k;
    for (k = 0u; k < RATFW_N_FEET; ++k) {
        uint32_t u = 0x7FC00000u; /* one NaN, whatever its payload */
        if (!isnan(threshold[k])) {
            memcpy(&u, &threshold[k], sizeof u);
        }
        b[4u * k] = (uint8_t)(u & 0xFFu);
        b[4u * k + 1u] = (uint8_t)((u >> 8) & 0xFFu);
        b[4u * k + 2u] = (uint8_t)((u >> 16) & 0xFFu);
        b[4u * k + 3u] = (uint8_t)((u >> 24) & 0xFFu);
    }
    return ratfw_fnv1a(RATFW_FNV1A_BASIS, b, (uint32_t)sizeof b);
}

static void foot_cal_default(ratfw_foot_cal_t *c)
{
    uint32_t k;
    for (k = 0u; k < RATFW_N_FEET; ++k) {
        c->threshold[k] = NAN;
    }
    c->mask = 0u;
}

/* The calibrations after a boot: each servo's default, IMU identity, no foot thresholds. */
void core_calib_default(ratfw_t *fw)
{
    uint32_t i;
    for (i = 0u; i < RATFW_N_SERVOS; ++i) {
        ratfw_servo_cal_default(&fw->cal[i]);
    }
    ratfw_imu_cal_default(&fw->imu_cal);
    foot_cal_default(&fw->foot_cal);
}

/* The contact bits of a valid sample: the port's, each calibrated foot's from its reading. */
uint8_t core_foot_contacts(const ratfw_foot_cal_t *c, const ratfw_sensor_sample_t *s)
{
    uint8_t bits = (uint8_t)(s->contacts & RATFW_FEET_MASK);
    uint32_t k;
    if (c->mask == 0u) {
        return bits; /* uncalibrated: bitwise the port's */
    }
    for (k = 0u; k < RATFW_N_FEET; ++k) {
        uint8_t bit = (uint8_t)(1u << k);
        if (c->mask & bit) {
            bits = (uint8_t)(s->foot_force[k] > c->threshold[k] ? (bits | bit)
                                                                 : (bits & ~bit));
        }
    }
    return bits;
}

/* ---- upload --------------------------------------------------------------------------------- */

int ratfw_set_calibration(ratfw_t *fw, uint8_t servo, const ratfw_servo_cal_t *cal)
{
    if (fw == NULL || cal == NULL || servo >= RATFW_N_SERVOS) {
        return (int)RATFW_RESULT_INVALID;
    }
    if (fw->state != (uint8_t)RATFW_STATE_DISARMED) {
        return (int)RATFW_RESULT_DENIED;
    }
    if (!ratfw_servo_cal_valid(cal)) {
        return (int)RATFW_RESULT_INVALID;
    }
    fw->cal[servo] = *cal;
    return (int)RATFW_RESULT_ACCEPTED;
}

int ratfw_set_imu_calibration(ratfw_t *fw, const ratfw_imu_cal_values_t *v)
{
    if (fw == NULL || v == NULL) {
        return (int)RATFW_RESULT_INVALID;
    }
    if (fw->state != (uint8_t)RATFW_STATE_DISARMED) {
        return (int)RATFW_RESULT_DENIED;
    }
    return ratfw_imu_cal_set(&fw->imu_cal, v) ? (int)RATFW_RESULT_ACCEPTED
                                              : (int)RATFW_RESULT_INVALID;
}

int ratfw_set_foot_calibration(ratfw_t *fw, const float threshold[RATFW_N_FEET])
{
    uint32_t k;
    if (fw == NULL || threshold == NULL) {
        return (int)RATFW_RESULT_INVALID;
    }
    if (fw->state != (uint8_t)RATFW_STATE_DISARMED) {
        return (int)RATFW_RESULT_DENIED;
    }
    if (!ratfw_foot_cal_valid(threshold)) {
        return (int)RATFW_RESULT_INVALID;
    }
    fw->foot_cal.mask = 0u;
    for (k = 0u; k < RATFW_N_FEET; ++k) {
        if (isnan(threshold[k])) {
            fw->foot_cal.threshold[k] = NAN;
        } else {
            fw->foot_cal.threshold[k] = threshold[k];
            fw->foot_cal.mask = (uint8_t)(fw->foot_cal.mask | (1u << k));
        }
    }
    return (int)RATFW_RESULT_ACCEPTED;
}

int ratfw_set_est_servo_model(ratfw_t *fw, const ratfw_est_servo_model_t *model)
{
    if (fw == NULL || model == NULL) {
        return (int)RATFW_RESULT_INVALID;
    }
    if (fw->state != (uint8_t)RATFW_STATE_DISARMED) {
        return (int)RATFW_RESULT_DENIED;
    }
    return ratfw_est_set_servo_model(&fw->est, model) == 0 ? (int)RATFW_RESULT_ACCEPTED
                                                           : (int)RATFW_RESULT_INVALID;
}

int ratfw_set_est_leg_row(ratfw_t *fw, uint8_t row, const float coef[RATFW_EST_LEG_TERMS])
{
    if (fw == NULL || coef == NULL) {
        return (int)RATFW_RESULT_INVALID;
    }
    if (fw->state != (uint8_t)RATFW_STATE_DISARMED) {
        return (int)RATFW_RESULT_DENIED;
    }
    return ratfw_est_set_leg_row(&fw->est, row, coef) == 0 ? (int)RATFW_RESULT_ACCEPTED
                                                           : (int)RATFW_RESULT_INVALID;
}

int ratfw_set_est_legs(ratfw_t *fw, const ratfw_est_legs_t *legs)
{
    if (fw == NULL || legs == NULL) {
        return (int)RATFW_RESULT_INVALID;
    }
    if (fw->state != (uint8_t)RATFW_STATE_DISARMED) {
        return (int)RATFW_RESULT_DENIED;
    }
    return ratfw_est_set_legs(&fw->est, legs) == 0 ? (int)RATFW_RESULT_ACCEPTED
                                                   : (int)RATFW_RESULT_INVALID;
}

int ratfw_set_est_legs_default(ratfw_t *fw)
{
    if (fw == NULL) {
        return (int)RATFW_RESULT_INVALID;
    }
    if (fw->state != (uint8_t)RATFW_STATE_DISARMED) {
        return (int)RATFW_RESULT_DENIED;
    }
    ratfw_est_set_legs_default(&fw->est);
    return (int)RATFW_RESULT_ACCEPTED;
}

void ratfw_core_on_calib_get(ratfw_t *fw, uint8_t servo)
{
    uint8_t i;
    if (servo == RATFW_CALIB_GET_SERVO_MODEL) {
        core_send_est_servo(fw, (uint8_t)RATFW_RESULT_ACCEPTED, 0u);
    } else if (servo == RATFW_CALIB_GET_LEGS) {
        for (i = 0u; i < (uint8_t)RATFW_EST_LEG_ROWS; ++i) {
            core_send_est_legs(fw, i, (uint8_t)RATFW_RESULT_ACCEPTED);
        }
    } else if (servo == RATFW_CALIB_GET_IMU) {
        core_send_calib_imu(fw, (uint8_t)RATFW_RESULT_ACCEPTED);
    } else if (servo == RATFW_CALIB_GET_FEET) {
        core_send_calib_feet(fw, (uint8_t)RATFW_RESULT_ACCEPTED);
    } else if (servo == 255u) {
        for (i = 0u; i < (uint8_t)RATFW_N_SERVOS; ++i) {
            core_send_calib(fw, i, (uint8_t)RATFW_RESULT_ACCEPTED);
        }
    } else {
        core_send_calib(fw, servo,
                        (uint8_t)(servo < RATFW_N_SERVOS ? RATFW_RESULT_ACCEPTED
                                                         : RATFW_RESULT_INVALID));
    }
}

void ratfw_core_on_calib_set(ratfw_t *fw, uint8_t servo, const ratfw_servo_cal_t *cal)
{
    int r = ratfw_set_calibration(fw, servo, cal);
    core_send_calib(fw, servo, (uint8_t)r);
}

void ratfw_core_on_calib_imu_set(ratfw_t *fw, const ratfw_imu_cal_values_t *v)
{
    int r = ratfw_set_imu_calibration(fw, v);
    core_send_calib_imu(fw, (uint8_t)r);
}

void ratfw_core_on_calib_feet_set(ratfw_t *fw, const float threshold[RATFW_N_FEET])
{
    int r = ratfw_set_foot_calibration(fw, threshold);
    core_send_calib_feet(fw, (uint8_t)r);
}

void ratfw_core_on_est_servo_set(ratfw_t *fw, const ratfw_est_servo_model_t *model)
{
    int r = ratfw_set_est_servo_model(fw, model);
    /* which values are out of range, so that the host can name them (state refusals: 0) */
    core_send_est_servo(fw, (uint8_t)r,
                        r == (int)RATFW_RESULT_INVALID ? ratfw_est_servo_model_check(model) : 0u);
}

void ratfw_core_on_est_legs_set(ratfw_t *fw, uint8_t row, const float coef[RATFW_EST_LEG_TERMS])
{
    int r = ratfw_set_est_leg_row(fw, row, coef);
    core_send_est_legs(fw, row, (uint8_t)r);
}

/* ---- read-back ------------------------------------------------------------------------------ */

const ratfw_servo_cal_t *ratfw_calibration(const ratfw_t *fw, uint8_t servo)
{
    return servo < RATFW_N_SERVOS ? &fw->cal[servo] : NULL;
}

uint32_t ratfw_calibration_hash(const ratfw_t *fw)
{
    return ratfw_servo_cal_hash(fw->cal, RATFW_N_SERVOS);
}

const ratfw_imu_cal_values_t *ratfw_imu_calibration(const ratfw_t *fw)
{
    return &fw->imu_cal.v;
}

uint32_t ratfw_imu_calibration_hash(const ratfw_t *fw)
{
    return ratfw_imu_cal_hash(&fw->imu_cal.v);
}

const float *ratfw_foot_calibration(const ratfw_t *fw)
{
    return fw->foot_cal.threshold;
}

uint32_t ratfw_foot_calibration_hash(const ratfw_t *fw)
{
    return ratfw_foot_cal_hash(fw->foot_cal.threshold);
}

const ratfw_est_legs_t *ratfw_est_legs(const ratfw_t *fw)
{
    return &fw->est.legs;
}

uint32_t ratfw_est_legs_hash_of(const ratfw_t *fw)
{
    return ratfw_est_legs_hash(&fw->est.legs);
}

const ratfw_est_servo_model_t *ratfw_est_servo_model(const ratfw_t *fw)
{
    return &fw->est.servo_model;
}

uint32_t ratfw_est_servo_model_hash_of(const ratfw_t *fw)
{
    return ratfw_est_servo_model_hash(&fw->est.servo_model);
}
