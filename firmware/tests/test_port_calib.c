/* test_port_calib.c - the Cortex-M port's flash calibration record (ports/cortex-m/
   ratfw_port_calib.c), built for the host: a non-default calibration round-trips through an
   emulated flash page into a fresh ratfw_t (all five tables: servo, IMU, feet, the
   estimator's leg table and servo model); a version 1 record (no feet, no legs), a version 2
   record (no legs) and a version 3 record (no servo model) still load, the missing tables at
   their default; flipped bits, truncation, torn writes,
   unknown versions and values the core refuses are rejected and leave the default tables; the
   store trigger waits for the calibration to settle and never fires unless DISARMED. */
#include <math.h>

#include "ratfw/ratfw.h"
#include "ratfw_port_calib.h"
#include "ratfw_test.h"

#define PAGE_LEN 1024u /* the board's flash area: larger than the record, erased to 0xFF */

static ratfw_t src, dst; /* tests only: big structs off the stack */
static uint8_t page[PAGE_LEN];
static uint32_t default_hash[5];
/* non-default thresholds, one foot without (NaN: the port's bit) */
static const float k_feet[RATFW_N_FEET] = {12.5f, NAN, -3.25f, 40.0f};

static void erase(void)
{
    memset(page, 0xFF, sizeof page);
}

static void fresh(ratfw_t *fw)
{
    CHECK_EQ_INT(ratfw_init(fw, NULL), RATFW_RESULT_ACCEPTED);
}

static int is_default(const ratfw_t *fw)
{
    return ratfw_calibration_hash(fw) == default_hash[0] &&
           ratfw_imu_calibration_hash(fw) == default_hash[1] &&
           ratfw_foot_calibration_hash(fw) == default_hash[2] &&
           ratfw_est_legs_hash_of(fw) == default_hash[3] &&
           ratfw_est_servo_model_hash_of(fw) == default_hash[4];
}

/* A calibration unlike the default in every field, accepted by the core. */
static void calibrate(ratfw_t *fw)
{
    ratfw_imu_cal_values_t v;
    uint8_t s;
    int i;
    for (s = 0u; s < RATFW_N_SERVOS; ++s) {
        ratfw_servo_cal_t c;
        c.centre_us = 1480.0f + 7.25f * (float)s;
        c.us_per_rad = 480.0f + 3.5f * (float)s;
        c.min_rad = -1.1f + 0.03f * (float)s;
        c.max_rad = 1.3f - 0.02f * (float)s;
        c.min_us = (uint16_t)(760u + s);
        c.max_us = (uint16_t)(2240u - s);
        c.direction = (int8_t)((s & 1u) ? -1 : 1);
        CHECK_EQ_INT(ratfw_set_calibration(fw, s, &c), RATFW_RESULT_ACCEPTED);
    }
    for (i = 0; i < 3; ++i) {
        v.gyro_bias[i] = 0.011f * (float)(i + 1);
        v.acc_offset[i] = -0.07f * (float)(i + 1);
        v.acc_scale[i] = 1.0f + 0.013f * (float)(i + 1);
    }
    v.mounting[0] = cosf(0.05f);
    v.mounting[1] = sinf(0.05f);
    v.mounting[2] = 0.0f;
    v.mounting[3] = 0.0f;
    CHECK_EQ_INT(ratfw_set_imu_calibration(fw, &v), RATFW_RESULT_ACCEPTED);
    CHECK_EQ_INT(ratfw_set_foot_calibration(fw, k_feet), RATFW_RESULT_ACCEPTED);
    {
        ratfw_est_legs_t t;
        float *c = &t.poly[0][0][0];
        ratfw_est_legs_default(&t);
        for (i = 0; i < (int)(RATFW_PORT_CALIB_LEGS_LEN / 4u); ++i) {
            c[i] = c[i] * 1.07f + 0.0005f * (float)(i % 7);
        }
        CHECK_EQ_INT(ratfw_set_est_legs(fw, &t), RATFW_RESULT_ACCEPTED);
    }
    {
        ratfw_est_servo_model_t m;
        m.speed_rad_s = 8.7f;
        m.joint_tau_s = 0.0125f;
        m.latency_ticks = 2u;
        CHECK_EQ_INT(ratfw_set_est_servo_model(fw, &m), RATFW_RESULT_ACCEPTED);
    }
}

static size_t record(uint8_t *rec)
{
    size_t n;
    fresh(&src);
    calibrate(&src);
    n = ratfw_port_calib_pack(&src, rec, RATFW_PORT_CALIB_MAX_LEN);
    CHECK_EQ_INT(n, RATFW_PORT_CALIB_MAX_LEN);
    return n;
}

/* Set a record's version and payload length (little-endian u16 each). */
static void relabel(uint8_t *rec, uint16_t version, uint16_t length)
{
    rec[4] = (uint8_t)version;
    rec[5] = (uint8_t)(version >> 8);
    rec[6] = (uint8_t)length;
    rec[7] = (uint8_t)(length >> 8);
}

/* Rewrite the CRC after an edit, so that only the check under test can reject the record. */
static void reseal(uint8_t *rec)
{
    size_t body = RATFW_PORT_CALIB_HEADER_LEN + (size_t)(rec[6] | (rec[7] << 8));
    uint32_t crc = ratfw_port_crc32(rec, body);
    rec[body] = (uint8_t)crc;
    rec[body + 1] = (uint8_t)(crc >> 8);
    rec[body + 2] = (uint8_t)(crc >> 16);
    rec[body + 3] = (uint8_t)(crc >> 24);
}

/* Load page[0..n) into a fresh firmware: the result, and the table must be the default
   unless it loaded. */
static int load(size_t n)
{
    int r;
    fresh(&dst);
    r = ratfw_port_calib_unpack(&dst, page, n);
    if (r != RATFW_PORT_CALIB_LOADED) {
        CHECK(is_default(&dst));
    }
    return r;
}

static void test_crc32(void)
{
    CHECK_EQ_INT(ratfw_port_crc32((const uint8_t *)"123456789", 9u), 0xCBF43926u);
    CHECK_EQ_INT(ratfw_port_crc32(NULL, 0u), 0u);
}

static void test_round_trip(void)
{
    uint8_t rec[RATFW_PORT_CALIB_MAX_LEN];
    size_t n = record(rec);
    uint8_t s;
    int i;
    CHECK(!is_default(&src)); /* else equal hashes would prove nothing */
    CHECK_EQ_INT(ratfw_port_calib_pack(&src, rec, RATFW_PORT_CALIB_MAX_LEN - 1u), 0);
    n = ratfw_port_calib_pack(&src, rec, sizeof rec);
    erase();
    memcpy(page, rec, n);
    CHECK_EQ_INT(load(PAGE_LEN), RATFW_PORT_CALIB_LOADED); /* the erased rest is ignored */
    CHECK_EQ_INT(ratfw_calibration_hash(&dst), ratfw_calibration_hash(&src));
    CHECK_EQ_INT(ratfw_imu_calibration_hash(&dst), ratfw_imu_calibration_hash(&src));
    CHECK_EQ_INT(ratfw_foot_calibration_hash(&dst), ratfw_foot_calibration_hash(&src));
    CHECK_EQ_INT(ratfw_est_legs_hash_of(&dst), ratfw_est_legs_hash_of(&src));
    CHECK(memcmp(ratfw_est_legs(&dst), ratfw_est_legs(&src), sizeof(ratfw_est_legs_t)) == 0);
    CHECK_EQ_INT(ratfw_est_servo_model_hash_of(&dst), ratfw_est_servo_model_hash_of(&src));
    CHECK_FEQ(ratfw_est_servo_model(&dst)->speed_rad_s, 8.7f);
    CHECK_FEQ(ratfw_est_servo_model(&dst)->joint_tau_s, 0.0125f);
    CHECK_EQ_INT(ratfw_est_servo_model(&dst)->latency_ticks, 2);
    for (i = 0; i < (int)RATFW_N_FEET; ++i) { /* the NaN foot stays "none", the rest exact */
        CHECK_EQ_INT(isnan(ratfw_foot_calibration(&dst)[i]), isnan(k_feet[i]));
        if (!isnan(k_feet[i])) {
            CHECK_FEQ(ratfw_foot_calibration(&dst)[i], k_feet[i]);
        }
    }
    for (s = 0u; s < RATFW_N_SERVOS; ++s) {
        const ratfw_servo_cal_t *a = ratfw_calibration(&src, s), *b = ratfw_calibration(&dst, s);
        CHECK_FEQ(a->centre_us, b->centre_us);
        CHECK_FEQ(a->max_rad, b->max_rad);
        CHECK_EQ_INT(a->max_us, b->max_us);
        CHECK_EQ_INT(a->direction, b->direction);
    }
    for (i = 0; i < 4; ++i) {
        CHECK_FEQ(ratfw_imu_calibration(&src)->mounting[i], ratfw_imu_calibration(&dst)->mounting[i]);
    }
    /* the layout of the header comment: little-endian magic and version, and the sections
       are exactly the bytes the core's hashes cover */
    CHECK(rec[0] == 'R' && rec[1] == 'A' && rec[2] == 'T' && rec[3] == 'C');
    CHECK_EQ_INT(rec[4] | (rec[5] << 8), 4);
    CHECK_EQ_INT(rec[6] | (rec[7] << 8), 725);
    CHECK_EQ_INT(n, 737);
    CHECK_EQ_INT(ratfw_fnv1a(RATFW_FNV1A_BASIS, rec + 8, 168u), ratfw_calibration_hash(&src));
    CHECK_EQ_INT(ratfw_fnv1a(RATFW_FNV1A_BASIS, rec + 176, 52u),
                 ratfw_imu_calibration_hash(&src));
    CHECK_EQ_INT(ratfw_fnv1a(RATFW_FNV1A_BASIS, rec + 228, 16u),
                 ratfw_foot_calibration_hash(&src));
    CHECK(rec[232] == 0x00u && rec[233] == 0x00u && rec[234] == 0xC0u && rec[235] == 0x7Fu);
    CHECK_EQ_INT(ratfw_fnv1a(RATFW_FNV1A_BASIS, rec + 244, 480u), ratfw_est_legs_hash_of(&src));
    CHECK_EQ_INT(ratfw_fnv1a(RATFW_FNV1A_BASIS, rec + 724, 9u),
                 ratfw_est_servo_model_hash_of(&src));
}

/* A record the version 1 firmware wrote (its layout: no foot section, the CRC at 228). */
static size_t v1_record(uint8_t *rec)
{
    size_t n = record(rec);
    CHECK_EQ_INT(n, 737);
    relabel(rec, 1u, (uint16_t)RATFW_PORT_CALIB_PAYLOAD_V1);
    reseal(rec);
    return 232u;
}

/* A record the version 2 firmware wrote (no leg table, the CRC at 244). */
static size_t v2_record(uint8_t *rec)
{
    size_t n = record(rec);
    CHECK_EQ_INT(n, 737);
    relabel(rec, 2u, (uint16_t)RATFW_PORT_CALIB_PAYLOAD_V2);
    reseal(rec);
    return 248u;
}

/* A record the version 3 firmware wrote (no servo model, the CRC at 724). */
static size_t v3_record(uint8_t *rec)
{
    size_t n = record(rec);
    CHECK_EQ_INT(n, 737);
    relabel(rec, 3u, (uint16_t)RATFW_PORT_CALIB_PAYLOAD_V3);
    reseal(rec);
    return 728u;
}

static void test_version_3_record(void)
{
    uint8_t rec[RATFW_PORT_CALIB_MAX_LEN];
    size_t n = v3_record(rec), k;
    int short_ok = 0;
    erase();
    memcpy(page, rec, n);
    CHECK_EQ_INT(load(PAGE_LEN), RATFW_PORT_CALIB_LOADED);
    CHECK_EQ_INT(ratfw_calibration_hash(&dst), ratfw_calibration_hash(&src));
    CHECK_EQ_INT(ratfw_imu_calibration_hash(&dst), ratfw_imu_calibration_hash(&src));
    CHECK_EQ_INT(ratfw_foot_calibration_hash(&dst), ratfw_foot_calibration_hash(&src));
    CHECK_EQ_INT(ratfw_est_legs_hash_of(&dst), ratfw_est_legs_hash_of(&src));
    CHECK_EQ_INT(ratfw_est_servo_model_hash_of(&dst), default_hash[4]); /* the default */
    CHECK(ratfw_est_servo_model_hash_of(&src) != default_hash[4]);
    CHECK_EQ_INT(load(n), RATFW_PORT_CALIB_LOADED); /* exactly its 728 bytes */
    /* over a firmware with a servo model: the record applies whole, the model to default */
    fresh(&dst);
    calibrate(&dst);
    CHECK_EQ_INT(ratfw_port_calib_unpack(&dst, page, PAGE_LEN), RATFW_PORT_CALIB_LOADED);
    CHECK_EQ_INT(ratfw_est_servo_model_hash_of(&dst), default_hash[4]);
    CHECK_EQ_INT(ratfw_est_legs_hash_of(&dst), ratfw_est_legs_hash_of(&src));
    for (k = 0u; k < n; ++k) {
        short_ok += load(k) == RATFW_PORT_CALIB_LOADED;
    }
    CHECK_EQ_INT(short_ok, 0);
    /* the store trigger sees a loaded version 3 record as stored: no rewrite until a change */
    {
        ratfw_port_calib_store_t st;
        uint8_t out[RATFW_PORT_CALIB_MAX_LEN];
        uint32_t i;
        size_t m = 0u;
        CHECK_EQ_INT(load(PAGE_LEN), RATFW_PORT_CALIB_LOADED);
        ratfw_port_calib_store_init(&st, &dst);
        for (i = 0u; i < 5u * RATFW_PORT_CALIB_SETTLE_FRAMES && m == 0u; ++i) {
            m = ratfw_port_calib_poll(&st, &dst, out, sizeof out);
        }
        CHECK_EQ_INT(m, 0);
    }
}

static void test_version_2_record(void)
{
    uint8_t rec[RATFW_PORT_CALIB_MAX_LEN];
    size_t n = v2_record(rec), k;
    int short_ok = 0;
    erase();
    memcpy(page, rec, n);
    CHECK_EQ_INT(load(PAGE_LEN), RATFW_PORT_CALIB_LOADED);
    CHECK_EQ_INT(ratfw_calibration_hash(&dst), ratfw_calibration_hash(&src));
    CHECK_EQ_INT(ratfw_imu_calibration_hash(&dst), ratfw_imu_calibration_hash(&src));
    CHECK_EQ_INT(ratfw_foot_calibration_hash(&dst), ratfw_foot_calibration_hash(&src));
    CHECK_EQ_INT(ratfw_est_legs_hash_of(&dst), default_hash[3]); /* legs: the default */
    CHECK_EQ_INT(ratfw_est_servo_model_hash_of(&dst), default_hash[4]);
    CHECK(ratfw_est_legs_hash_of(&src) != default_hash[3]);
    CHECK_EQ_INT(load(n), RATFW_PORT_CALIB_LOADED); /* exactly its 248 bytes */
    /* over a firmware with a leg table: the record applies whole, the legs to the default */
    fresh(&dst);
    calibrate(&dst);
    CHECK_EQ_INT(ratfw_port_calib_unpack(&dst, page, PAGE_LEN), RATFW_PORT_CALIB_LOADED);
    CHECK_EQ_INT(ratfw_est_legs_hash_of(&dst), default_hash[3]);
    for (k = 0u; k < n; ++k) {
        short_ok += load(k) == RATFW_PORT_CALIB_LOADED;
    }
    CHECK_EQ_INT(short_ok, 0);
}

static void test_version_1_record(void)
{
    uint8_t rec[RATFW_PORT_CALIB_MAX_LEN];
    size_t n = v1_record(rec), k;
    int short_ok = 0;
    erase();
    memcpy(page, rec, n);
    CHECK_EQ_INT(load(PAGE_LEN), RATFW_PORT_CALIB_LOADED);
    CHECK_EQ_INT(ratfw_calibration_hash(&dst), ratfw_calibration_hash(&src));
    CHECK_EQ_INT(ratfw_imu_calibration_hash(&dst), ratfw_imu_calibration_hash(&src));
    CHECK_EQ_INT(ratfw_foot_calibration_hash(&dst), default_hash[2]); /* feet: the default */
    CHECK(ratfw_foot_calibration_hash(&src) != default_hash[2]);
    CHECK_EQ_INT(ratfw_est_legs_hash_of(&dst), default_hash[3]); /* and the legs */
    CHECK_EQ_INT(ratfw_est_servo_model_hash_of(&dst), default_hash[4]); /* and the servos */
    CHECK_EQ_INT(load(n), RATFW_PORT_CALIB_LOADED); /* exactly its 232 bytes */
    /* over a firmware with thresholds: the record applies whole, the feet to the default */
    fresh(&dst);
    calibrate(&dst);
    CHECK_EQ_INT(ratfw_port_calib_unpack(&dst, page, PAGE_LEN), RATFW_PORT_CALIB_LOADED);
    CHECK_EQ_INT(ratfw_foot_calibration_hash(&dst), default_hash[2]);
    CHECK_EQ_INT(ratfw_imu_calibration_hash(&dst), ratfw_imu_calibration_hash(&src));
    /* a short version 1 record is still refused */
    for (k = 0u; k < n; ++k) {
        short_ok += load(k) == RATFW_PORT_CALIB_LOADED;
    }
    CHECK_EQ_INT(short_ok, 0);
    /* the store trigger sees a loaded version 1 record as stored: no rewrite until a change */
    {
        ratfw_port_calib_store_t st;
        uint8_t out[RATFW_PORT_CALIB_MAX_LEN];
        uint32_t i;
        size_t m = 0u;
        CHECK_EQ_INT(load(PAGE_LEN), RATFW_PORT_CALIB_LOADED);
        ratfw_port_calib_store_init(&st, &dst);
        for (i = 0u; i < 5u * RATFW_PORT_CALIB_SETTLE_FRAMES && m == 0u; ++i) {
            m = ratfw_port_calib_poll(&st, &dst, out, sizeof out);
        }
        CHECK_EQ_INT(m, 0);
    }
}

static void test_flipped_bits(void)
{
    uint8_t rec[RATFW_PORT_CALIB_MAX_LEN];
    size_t n = record(rec), i;
    int bit, rejected = 0, cases = 0;
    for (i = 0u; i < n; ++i) {
        for (bit = 0; bit < 8; ++bit) {
            erase();
            memcpy(page, rec, n);
            page[i] ^= (uint8_t)(1u << bit);
            rejected += load(PAGE_LEN) != RATFW_PORT_CALIB_LOADED;
            ++cases;
        }
    }
    CHECK_EQ_INT(rejected, cases);
    CHECK_EQ_INT(cases, 8 * (int)RATFW_PORT_CALIB_MAX_LEN);
    erase();
    memcpy(page, rec, n);
    page[100] ^= 0x10u;
    CHECK_EQ_INT(load(PAGE_LEN), RATFW_PORT_CALIB_BAD_CRC);
}

static void test_truncated_and_torn(void)
{
    uint8_t rec[RATFW_PORT_CALIB_MAX_LEN];
    size_t n = record(rec), k;
    int short_ok = 0, torn_ok = 0;
    for (k = 0u; k < n; ++k) {
        erase();
        memcpy(page, rec, n);
        short_ok += load(k) == RATFW_PORT_CALIB_LOADED; /* the board returned k bytes */
        erase();
        memcpy(page, rec, k); /* reset during the write: the rest still erased */
        torn_ok += load(PAGE_LEN) == RATFW_PORT_CALIB_LOADED;
    }
    CHECK_EQ_INT(short_ok, 0);
    CHECK_EQ_INT(torn_ok, 0);
    erase();
    memcpy(page, rec, n);
    CHECK_EQ_INT(load(0u), RATFW_PORT_CALIB_NONE);
    CHECK_EQ_INT(load(n - 1u), RATFW_PORT_CALIB_BAD_LENGTH);
    erase();
    memcpy(page, rec, n / 2u);
    CHECK_EQ_INT(load(PAGE_LEN), RATFW_PORT_CALIB_BAD_CRC);
    erase();
    CHECK_EQ_INT(load(PAGE_LEN), RATFW_PORT_CALIB_BAD_MAGIC); /* never written */
    memset(page, 0, sizeof page);
    CHECK_EQ_INT(load(PAGE_LEN), RATFW_PORT_CALIB_BAD_MAGIC);
}

static void test_unknown_version(void)
{
    uint8_t rec[RATFW_PORT_CALIB_MAX_LEN];
    size_t n = record(rec);
    uint16_t versions[3] = {0u, 5u, 0xFFFFu};
    int i;
    for (i = 0; i < 3; ++i) {
        erase();
        memcpy(page, rec, n);
        page[4] = (uint8_t)versions[i];
        page[5] = (uint8_t)(versions[i] >> 8);
        reseal(page);
        CHECK_EQ_INT(load(PAGE_LEN), RATFW_PORT_CALIB_BAD_VERSION);
    }
    /* each known version with another's length (a table appended without bumping the
       version, or a version missing a table), and a version with a longer payload */
    {
        static const uint16_t bad[][2] = {
            {1u, RATFW_PORT_CALIB_PAYLOAD_V2}, {1u, RATFW_PORT_CALIB_PAYLOAD_V3},
            {2u, RATFW_PORT_CALIB_PAYLOAD_V1}, {2u, RATFW_PORT_CALIB_PAYLOAD_V3},
            {2u, RATFW_PORT_CALIB_PAYLOAD_V2 + 4u}, {3u, RATFW_PORT_CALIB_PAYLOAD_V2},
            {3u, RATFW_PORT_CALIB_PAYLOAD_V3 - 4u}, {3u, RATFW_PORT_CALIB_PAYLOAD_V4},
            {4u, RATFW_PORT_CALIB_PAYLOAD_V3}, {4u, RATFW_PORT_CALIB_PAYLOAD_V4 - 1u},
        };
        size_t k;
        for (k = 0u; k < sizeof bad / sizeof bad[0]; ++k) {
            erase();
            memcpy(page, rec, n);
            relabel(page, bad[k][0], bad[k][1]);
            reseal(page);
            CHECK_EQ_INT(load(PAGE_LEN), RATFW_PORT_CALIB_BAD_VERSION);
        }
    }
}

static void put_f32(uint8_t *p, float f)
{
    uint32_t v;
    memcpy(&v, &f, sizeof v);
    p[0] = (uint8_t)v;
    p[1] = (uint8_t)(v >> 8);
    p[2] = (uint8_t)(v >> 16);
    p[3] = (uint8_t)(v >> 24);
}

static void test_refused_values(void)
{
    uint8_t rec[RATFW_PORT_CALIB_MAX_LEN];
    size_t n = record(rec);
    const size_t servo5 = RATFW_PORT_CALIB_HEADER_LEN + 5u * RATFW_PORT_CALIB_SERVO_LEN;
    const size_t imu = RATFW_PORT_CALIB_HEADER_LEN + RATFW_N_SERVOS * RATFW_PORT_CALIB_SERVO_LEN;
    const size_t feet = imu + RATFW_PORT_CALIB_IMU_LEN;
    const float bad_feet[3] = {2.0f * RATFW_FOOT_THRESHOLD_MAX, -INFINITY, INFINITY};
    int i;
    /* servo 5's direction 0: servos 0-4 (valid) must not stay applied either */
    erase();
    memcpy(page, rec, n);
    page[servo5 + 20u] = 0u;
    reseal(page);
    CHECK_EQ_INT(load(PAGE_LEN), RATFW_PORT_CALIB_REFUSED);
    /* a NaN centre */
    memcpy(page, rec, n);
    put_f32(page + servo5, NAN);
    reseal(page);
    CHECK_EQ_INT(load(PAGE_LEN), RATFW_PORT_CALIB_REFUSED);
    /* min_us below the absolute pulse range */
    memcpy(page, rec, n);
    page[servo5 + 16u] = 10u;
    page[servo5 + 17u] = 0u;
    reseal(page);
    CHECK_EQ_INT(load(PAGE_LEN), RATFW_PORT_CALIB_REFUSED);
    /* the IMU's acc_scale[0] = 10, outside the bounds */
    memcpy(page, rec, n);
    put_f32(page + imu + 24u, 10.0f);
    reseal(page);
    CHECK_EQ_INT(load(PAGE_LEN), RATFW_PORT_CALIB_REFUSED);
    /* a foot threshold the core refuses (out of range, infinite), at the last foot: the
       servo and IMU parts before it must not stay applied (load checks is_default) */
    for (i = 0; i < 3; ++i) {
        memcpy(page, rec, n);
        put_f32(page + feet + 12u, bad_feet[i]);
        reseal(page);
        CHECK_EQ_INT(load(PAGE_LEN), RATFW_PORT_CALIB_REFUSED);
    }
    /* a leg coefficient the core refuses (NaN, above 1), the last table: none applied */
    {
        const size_t legs = feet + RATFW_PORT_CALIB_FEET_LEN;
        const float bad_legs[2] = {NAN, 1.5f};
        for (i = 0; i < 2; ++i) {
            memcpy(page, rec, n);
            put_f32(page + legs + 4u * 117u, bad_legs[i]);
            reseal(page);
            CHECK_EQ_INT(load(PAGE_LEN), RATFW_PORT_CALIB_REFUSED);
        }
    }
    /* a servo model the core refuses (speed 0, NaN tau, latency 9), the last table: none
       applied */
    {
        const size_t model = feet + RATFW_PORT_CALIB_FEET_LEN + RATFW_PORT_CALIB_LEGS_LEN;
        memcpy(page, rec, n);
        put_f32(page + model, 0.0f);
        reseal(page);
        CHECK_EQ_INT(load(PAGE_LEN), RATFW_PORT_CALIB_REFUSED);
        memcpy(page, rec, n);
        put_f32(page + model + 4u, NAN);
        reseal(page);
        CHECK_EQ_INT(load(PAGE_LEN), RATFW_PORT_CALIB_REFUSED);
        memcpy(page, rec, n);
        page[model + 8u] = 9u;
        reseal(page);
        CHECK_EQ_INT(load(PAGE_LEN), RATFW_PORT_CALIB_REFUSED);
    }
    /* a refused record over a calibrated firmware: back to the default table, not half-way */
    fresh(&dst);
    calibrate(&dst);
    CHECK_EQ_INT(ratfw_port_calib_unpack(&dst, page, PAGE_LEN), RATFW_PORT_CALIB_REFUSED);
    CHECK(is_default(&dst));
    /* the intact record while armed: the core refuses it */
    memcpy(page, rec, n);
    fresh(&dst);
    CHECK_EQ_INT(ratfw_hello(&dst, RATFW_PROTOCOL_VERSION), RATFW_RESULT_ACCEPTED);
    CHECK_EQ_INT(ratfw_command(&dst, RATFW_CMD_ARM), RATFW_RESULT_ACCEPTED);
    CHECK_EQ_INT(ratfw_port_calib_unpack(&dst, page, PAGE_LEN), RATFW_PORT_CALIB_REFUSED);
    CHECK(is_default(&dst));
}

/* polls until the trigger fires (returns the poll count) or limit polls passed (0) */
static uint32_t polls_until_store(ratfw_port_calib_store_t *st, const ratfw_t *fw,
                                  uint32_t limit)
{
    uint8_t rec[RATFW_PORT_CALIB_MAX_LEN];
    uint32_t i;
    for (i = 1u; i <= limit; ++i) {
        size_t n = ratfw_port_calib_poll(st, fw, rec, sizeof rec);
        if (n != 0u) {
            CHECK_EQ_INT(n, RATFW_PORT_CALIB_MAX_LEN);
            return i;
        }
    }
    return 0u;
}

static void test_store_trigger(void)
{
    ratfw_port_calib_store_t st;
    ratfw_servo_cal_t c;
    const uint32_t settle = RATFW_PORT_CALIB_SETTLE_FRAMES;
    fresh(&src);
    ratfw_port_calib_store_init(&st, &src);
    CHECK_EQ_INT(polls_until_store(&st, &src, 10u * settle), 0); /* nothing changed */
    calibrate(&src);
    CHECK_EQ_INT(polls_until_store(&st, &src, 10u * settle), settle + 1u); /* 1: saw it */
    /* not marked stored (the board's write failed): tried again after another settle */
    CHECK_EQ_INT(polls_until_store(&st, &src, 10u * settle), settle);
    ratfw_port_calib_stored(&st);
    CHECK_EQ_INT(polls_until_store(&st, &src, 10u * settle), 0);
    /* a change in the middle of the settle period starts it again */
    c = *ratfw_calibration(&src, 2u);
    c.centre_us += 1.0f;
    CHECK_EQ_INT(ratfw_set_calibration(&src, 2u, &c), RATFW_RESULT_ACCEPTED);
    CHECK_EQ_INT(polls_until_store(&st, &src, settle / 2u), 0);
    c.centre_us += 1.0f;
    CHECK_EQ_INT(ratfw_set_calibration(&src, 2u, &c), RATFW_RESULT_ACCEPTED);
    CHECK_EQ_INT(polls_until_store(&st, &src, 10u * settle), settle + 1u);
    ratfw_port_calib_stored(&st);
    /* changed, then armed before it settled: never while armed; after the disarm it settles */
    c.centre_us += 1.0f;
    CHECK_EQ_INT(ratfw_set_calibration(&src, 2u, &c), RATFW_RESULT_ACCEPTED);
    CHECK_EQ_INT(ratfw_hello(&src, RATFW_PROTOCOL_VERSION), RATFW_RESULT_ACCEPTED);
    CHECK_EQ_INT(ratfw_command(&src, RATFW_CMD_ARM), RATFW_RESULT_ACCEPTED);
    CHECK_EQ_INT(polls_until_store(&st, &src, 10u * settle), 0);
    CHECK_EQ_INT(ratfw_state(&src), RATFW_STATE_ARMED);
    CHECK_EQ_INT(ratfw_command(&src, RATFW_CMD_DISARM), RATFW_RESULT_ACCEPTED);
    CHECK_EQ_INT(polls_until_store(&st, &src, 10u * settle), settle);
    ratfw_port_calib_stored(&st);
    /* the foot thresholds alone are a change too */
    {
        float th[RATFW_N_FEET];
        memcpy(th, k_feet, sizeof th);
        th[1] = 0.75f;
        CHECK_EQ_INT(ratfw_set_foot_calibration(&src, th), RATFW_RESULT_ACCEPTED);
        CHECK_EQ_INT(polls_until_store(&st, &src, 10u * settle), settle + 1u);
        ratfw_port_calib_stored(&st);
        CHECK_EQ_INT(polls_until_store(&st, &src, 10u * settle), 0);
    }
    /* the leg table alone is a change too */
    {
        float row[RATFW_EST_LEG_TERMS];
        memcpy(row, ratfw_est_legs(&src)->poly[3][2], sizeof row);
        row[4] += 0.001f;
        CHECK_EQ_INT(ratfw_set_est_leg_row(&src, 11u, row), RATFW_RESULT_ACCEPTED);
        CHECK_EQ_INT(polls_until_store(&st, &src, 10u * settle), settle + 1u);
        ratfw_port_calib_stored(&st);
        CHECK_EQ_INT(polls_until_store(&st, &src, 10u * settle), 0);
    }
    /* the servo model alone is a change too */
    {
        ratfw_est_servo_model_t m = *ratfw_est_servo_model(&src);
        m.joint_tau_s += 0.001f;
        CHECK_EQ_INT(ratfw_set_est_servo_model(&src, &m), RATFW_RESULT_ACCEPTED);
        CHECK_EQ_INT(polls_until_store(&st, &src, 10u * settle), settle + 1u);
        ratfw_port_calib_stored(&st);
        CHECK_EQ_INT(polls_until_store(&st, &src, 10u * settle), 0);
    }
    /* back to the default table is a change too (the flash must not keep the old one) */
    fresh(&dst);
    ratfw_port_calib_store_init(&st, &src);
    CHECK_EQ_INT(polls_until_store(&st, &dst, 10u * settle), settle + 1u);
}

int main(void)
{
    fresh(&dst);
    default_hash[0] = ratfw_calibration_hash(&dst);
    default_hash[1] = ratfw_imu_calibration_hash(&dst);
    default_hash[2] = ratfw_foot_calibration_hash(&dst);
    default_hash[3] = ratfw_est_legs_hash_of(&dst);
    default_hash[4] = ratfw_est_servo_model_hash_of(&dst);
    RUN(test_crc32);
    RUN(test_round_trip);
    RUN(test_version_1_record);
    RUN(test_version_2_record);
    RUN(test_version_3_record);
    RUN(test_flipped_bits);
    RUN(test_truncated_and_torn);
    RUN(test_unknown_version);
    RUN(test_refused_values);
    RUN(test_store_trigger);
    TEST_MAIN_END();
}
