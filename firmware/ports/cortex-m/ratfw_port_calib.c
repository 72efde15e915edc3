/*
 * ratfw_port_calib.c - pack / check / apply the flash calibration record and decide when to
 * store it (ratfw_port_calib.h). The core's public API only.
 */
#include "ratfw_port_calib.h"

#include <math.h>
#include <string.h>

#define OFF_VERSION 4u
#define OFF_LENGTH 6u
#define NAN_BITS 0x7FC00000u /* the one NaN ratfw_foot_cal_hash covers */

uint32_t ratfw_port_crc32(const uint8_t *p, size_t n)
{
    uint32_t crc = 0xFFFFFFFFu;
    size_t i;
    for (i = 0u; i < n; ++i) {
        int k;
        crc ^= p[i];
        for (k = 0; k < 8; ++k) {
            crc = (crc >> 1) ^ (0xEDB88320u & (0u - (crc & 1u)));
        }
    }
    return ~crc;
}

static uint8_t *put_u16(uint8_t *p, uint16_t v)
{
    p[0] = (uint8_t)v;
    p[1] = (uint8_t)(v >> 8);
    return p + 2;
}

static uint8_t *put_u32(uint8_t *p, uint32_t v)
{
    p[0] = (uint8_t)v;
    p[1] = (uint8_t)(v >> 8);
    p[2] = (uint8_t)(v >> 16);
    p[3] = (uint8_t)(v >> 24);
    return p + 4;
}

static uint8_t *put_f32(uint8_t *p, float f)
{
    uint32_t v;
    memcpy(&v, &f, sizeof v);
    return put_u32(p, v);
}

static uint16_t get_u16(const uint8_t *p)
{
    return (uint16_t)(p[0] | (p[1] << 8));
}

static uint32_t get_u32(const uint8_t *p)
{
    return (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) |
           ((uint32_t)p[3] << 24);
}

static float get_f32(const uint8_t *p)
{
    uint32_t v = get_u32(p);
    float f;
    memcpy(&f, &v, sizeof f);
    return f;
}

size_t ratfw_port_calib_pack(const ratfw_t *fw, uint8_t *rec, size_t cap)
{
    const size_t body = RATFW_PORT_CALIB_HEADER_LEN + RATFW_PORT_CALIB_PAYLOAD_V4;
    const ratfw_imu_cal_values_t *imu = ratfw_imu_calibration(fw);
    const float *feet = ratfw_foot_calibration(fw);
    const float *legs = &ratfw_est_legs(fw)->poly[0][0][0];
    const ratfw_est_servo_model_t *model = ratfw_est_servo_model(fw);
    uint8_t *p = rec;
    uint8_t s;
    int i;
    if (cap < body + 4u) {
        return 0u;
    }
    p = put_u32(p, RATFW_PORT_CALIB_MAGIC);
    p = put_u16(p, (uint16_t)RATFW_PORT_CALIB_VERSION);
    p = put_u16(p, (uint16_t)RATFW_PORT_CALIB_PAYLOAD_V4);
    for (s = 0u; s < RATFW_N_SERVOS; ++s) {
        const ratfw_servo_cal_t *c = ratfw_calibration(fw, s);
        p = put_f32(p, c->centre_us);
        p = put_f32(p, c->us_per_rad);
        p = put_f32(p, c->min_rad);
        p = put_f32(p, c->max_rad);
        p = put_u16(p, c->min_us);
        p = put_u16(p, c->max_us);
        *p++ = (uint8_t)c->direction;
    }
    for (i = 0; i < 3; ++i) {
        p = put_f32(p, imu->gyro_bias[i]);
    }
    for (i = 0; i < 3; ++i) {
        p = put_f32(p, imu->acc_offset[i]);
    }
    for (i = 0; i < 3; ++i) {
        p = put_f32(p, imu->acc_scale[i]);
    }
    for (i = 0; i < 4; ++i) {
        p = put_f32(p, imu->mounting[i]);
    }
    for (i = 0; i < (int)RATFW_N_FEET; ++i) {
        p = isnan(feet[i]) ? put_u32(p, NAN_BITS) : put_f32(p, feet[i]);
    }
    for (i = 0; i < (int)(RATFW_PORT_CALIB_LEGS_LEN / 4u); ++i) {
        p = put_f32(p, legs[i]);
    }
    p = put_f32(p, model->speed_rad_s);
    p = put_f32(p, model->joint_tau_s);
    *p++ = model->latency_ticks;
    (void)put_u32(p, ratfw_port_crc32(rec, body));
    return body + 4u;
}

/* The header, length and CRC of a record of n bytes; RATFW_PORT_CALIB_LOADED if intact. */
static int check(const uint8_t *rec, size_t n)
{
    uint32_t len;
    if (n == 0u) {
        return (int)RATFW_PORT_CALIB_NONE;
    }
    if (n < 4u || get_u32(rec) != RATFW_PORT_CALIB_MAGIC) {
        return (int)RATFW_PORT_CALIB_BAD_MAGIC;
    }
    if (n < RATFW_PORT_CALIB_HEADER_LEN + 4u) {
        return (int)RATFW_PORT_CALIB_BAD_LENGTH;
    }
    len = get_u16(rec + OFF_LENGTH);
    if (RATFW_PORT_CALIB_HEADER_LEN + len + 4u > n) {
        return (int)RATFW_PORT_CALIB_BAD_LENGTH;
    }
    if (ratfw_port_crc32(rec, RATFW_PORT_CALIB_HEADER_LEN + len) !=
        get_u32(rec + RATFW_PORT_CALIB_HEADER_LEN + len)) {
        return (int)RATFW_PORT_CALIB_BAD_CRC;
    }
    /* intact: now a version (and its length) this firmware knows */
    switch (get_u16(rec + OFF_VERSION)) {
    case 1u:
        if (len == RATFW_PORT_CALIB_PAYLOAD_V1) {
            return (int)RATFW_PORT_CALIB_LOADED;
        }
        break;
    case 2u:
        if (len == RATFW_PORT_CALIB_PAYLOAD_V2) {
            return (int)RATFW_PORT_CALIB_LOADED;
        }
        break;
    case 3u:
        if (len == RATFW_PORT_CALIB_PAYLOAD_V3) {
            return (int)RATFW_PORT_CALIB_LOADED;
        }
        break;
    case 4u:
        if (len == RATFW_PORT_CALIB_PAYLOAD_V4) {
            return (int)RATFW_PORT_CALIB_LOADED;
        }
        break;
    default:
        break;
    }
    return (int)RATFW_PORT_CALIB_BAD_VERSION;
}

static const float no_feet[RATFW_N_FEET] = {NAN, NAN, NAN, NAN}; /* the default */

static void set_defaults(ratfw_t *fw)
{
    ratfw_servo_cal_t c;
    ratfw_imu_cal_values_t v;
    uint8_t s;
    ratfw_servo_cal_default(&c);
    for (s = 0u; s < RATFW_N_SERVOS; ++s) {
        (void)ratfw_set_calibration(fw, s, &c);
    }
    ratfw_imu_cal_values_default(&v);
    (void)ratfw_set_imu_calibration(fw, &v);
    (void)ratfw_set_foot_calibration(fw, no_feet);
    (void)ratfw_set_est_legs_default(fw);
    {
        ratfw_est_servo_model_t m;
        ratfw_est_servo_model_default(&m);
        (void)ratfw_set_est_servo_model(fw, &m);
    }
}

/* Row r of the record's leg table (at p) into the firmware. */
static int set_leg_row(ratfw_t *fw, const uint8_t *p, uint8_t r)
{
    float coef[RATFW_EST_LEG_TERMS];
    uint32_t i;
    for (i = 0u; i < RATFW_EST_LEG_TERMS; ++i) {
        coef[i] = get_f32(p + 4u * (RATFW_EST_LEG_TERMS * r + i));
    }
    return ratfw_set_est_leg_row(fw, r, coef) == (int)RATFW_RESULT_ACCEPTED;
}

int ratfw_port_calib_unpack(ratfw_t *fw, const uint8_t *rec, size_t n)
{
    ratfw_servo_cal_t cal[RATFW_N_SERVOS];
    ratfw_imu_cal_values_t imu;
    float feet[RATFW_N_FEET];
    const uint8_t *legs = NULL; /* the record's leg table (versions 3, 4), NULL: the default */
    ratfw_est_servo_model_t model;
    const uint8_t *p = rec + RATFW_PORT_CALIB_HEADER_LEN;
    int r = check(rec, n);
    uint32_t len = r == (int)RATFW_PORT_CALIB_LOADED ? get_u16(rec + OFF_LENGTH) : 0u;
    int v2 = len >= RATFW_PORT_CALIB_PAYLOAD_V2; /* check: only the lengths of versions 1-4 */
    int v3 = len >= RATFW_PORT_CALIB_PAYLOAD_V3;
    int v4 = len == RATFW_PORT_CALIB_PAYLOAD_V4;
    int ok = 1;
    uint8_t s;
    int i;
    if (r != (int)RATFW_PORT_CALIB_LOADED) {
        return r;
    }
    for (s = 0u; s < RATFW_N_SERVOS; ++s) {
        ratfw_servo_cal_t *c = &cal[s];
        c->centre_us = get_f32(p);
        c->us_per_rad = get_f32(p + 4);
        c->min_rad = get_f32(p + 8);
        c->max_rad = get_f32(p + 12);
        c->min_us = get_u16(p + 16);
        c->max_us = get_u16(p + 18);
        c->direction = (int8_t)(p[20] < 128u ? (int)p[20] : (int)p[20] - 256);
        p += RATFW_PORT_CALIB_SERVO_LEN;
        ok = ok && ratfw_servo_cal_valid(c);
    }
    for (i = 0; i < 3; ++i) {
        imu.gyro_bias[i] = get_f32(p + 4 * i);
        imu.acc_offset[i] = get_f32(p + 12 + 4 * i);
        imu.acc_scale[i] = get_f32(p + 24 + 4 * i);
    }
    for (i = 0; i < 4; ++i) {
        imu.mounting[i] = get_f32(p + 36 + 4 * i);
    }
    ok = ok && ratfw_imu_cal_valid(&imu);
    p += RATFW_PORT_CALIB_IMU_LEN;
    /* version 1 has no foot section (check made the length say which): the default. Not
       checked ahead: the core refuses a bad threshold and set_defaults undoes the rest. */
    for (i = 0; i < (int)RATFW_N_FEET; ++i) {
        feet[i] = v2 ? get_f32(p + 4 * i) : no_feet[i];
    }
    p += RATFW_PORT_CALIB_FEET_LEN;
    /* versions 1 and 2 have no leg table: the generated default. Read in place, row by row
       (no 480-byte copy on the boot's stack), checked whole before anything is applied */
    if (v3) {
        legs = p;
        for (i = 0; ok && i < (int)(RATFW_PORT_CALIB_LEGS_LEN / 4u); ++i) {
            ok = fabsf(get_f32(p + 4 * i)) <= RATFW_EST_LEG_COEF_MAX; /* also refuses NaN */
        }
    }
    p += RATFW_PORT_CALIB_LEGS_LEN;
    /* versions 1-3 have no servo model: the generated default */
    ratfw_est_servo_model_default(&model);
    if (v4) {
        model.speed_rad_s = get_f32(p);
        model.joint_tau_s = get_f32(p + 4);
        model.latency_ticks = p[8];
        ok = ok && ratfw_est_servo_model_check(&model) == 0u;
    }
    /* checked whole first, so that a refused servo 5 does not leave servos 0-4 applied */
    for (s = 0u; ok && s < RATFW_N_SERVOS; ++s) {
        ok = ratfw_set_calibration(fw, s, &cal[s]) == (int)RATFW_RESULT_ACCEPTED;
    }
    ok = ok && ratfw_set_imu_calibration(fw, &imu) == (int)RATFW_RESULT_ACCEPTED;
    ok = ok && ratfw_set_foot_calibration(fw, feet) == (int)RATFW_RESULT_ACCEPTED;
    if (legs == NULL) {
        ok = ok && ratfw_set_est_legs_default(fw) == (int)RATFW_RESULT_ACCEPTED;
    }
    for (s = 0u; ok && legs != NULL && s < (uint8_t)RATFW_EST_LEG_ROWS; ++s) {
        ok = set_leg_row(fw, legs, s);
    }
    ok = ok && ratfw_set_est_servo_model(fw, &model) == (int)RATFW_RESULT_ACCEPTED;
    if (!ok) {
        set_defaults(fw);
        return (int)RATFW_PORT_CALIB_REFUSED;
    }
    return (int)RATFW_PORT_CALIB_LOADED;
}

/* The hashes the record covers: servo table, IMU, feet, leg table, servo model
   (ratfw_port_calib_store_t). */
static void hashes(const ratfw_t *fw, uint32_t h[5])
{
    h[0] = ratfw_calibration_hash(fw);
    h[1] = ratfw_imu_calibration_hash(fw);
    h[2] = ratfw_foot_calibration_hash(fw);
    h[3] = ratfw_est_legs_hash_of(fw);
    h[4] = ratfw_est_servo_model_hash_of(fw);
}

void ratfw_port_calib_store_init(ratfw_port_calib_store_t *st, const ratfw_t *fw)
{
    hashes(fw, st->stored);
    memcpy(st->seen, st->stored, sizeof st->seen);
    st->settled = 0u;
}

size_t ratfw_port_calib_poll(ratfw_port_calib_store_t *st, const ratfw_t *fw, uint8_t *rec,
                             size_t cap)
{
    uint32_t h[5];
    hashes(fw, h);
    if (memcmp(h, st->seen, sizeof h) != 0 ||
        ratfw_state(fw) != (uint8_t)RATFW_STATE_DISARMED) {
        memcpy(st->seen, h, sizeof h); /* changing, or armed: start the settle period again */
        st->settled = 0u;
        return 0u;
    }
    if (memcmp(h, st->stored, sizeof h) == 0) {
        return 0u;
    }
    if (++st->settled < RATFW_PORT_CALIB_SETTLE_FRAMES) {
        return 0u;
    }
    st->settled = 0u; /* a failed write is retried after another settle period */
    return ratfw_port_calib_pack(fw, rec, cap);
}

void ratfw_port_calib_stored(ratfw_port_calib_store_t *st)
{
    memcpy(st->stored, st->seen, sizeof st->stored);
}
