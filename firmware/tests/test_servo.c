/* test_servo.c - servo mapping, limits, inverse, calibration hash. */
#include "ratfw/ratfw_servo.h"
#include "ratfw_test.h"

static void test_defaults(void)
{
    ratfw_servo_cal_t cal;
    float q;
    uint16_t us;
    uint32_t bits;
    ratfw_servo_cal_default(&cal);
    CHECK(ratfw_servo_cal_valid(&cal));
    CHECK_EQ_INT(ratfw_servo_neutral_us(&cal), 1500);
    bits = ratfw_servo_map(&cal, 0.0f, &q, &us);
    CHECK_EQ_INT(bits, 0);
    CHECK_EQ_INT(us, 1500);
    CHECK_FEQ(q, 0.0f);
    bits = ratfw_servo_map(&cal, 1.0f, &q, &us);
    CHECK_EQ_INT(bits, 0);
    CHECK_EQ_INT(us, 2300);
    CHECK_NEAR(q, 1.5707963, 1e-6);
    bits = ratfw_servo_map(&cal, -1.0f, &q, &us);
    CHECK_EQ_INT(bits, 0);
    CHECK_EQ_INT(us, 700);
    ratfw_servo_map(&cal, 0.5f, &q, &us);
    CHECK_EQ_INT(us, 1900);
    ratfw_servo_map(&cal, -0.25f, &q, &us);
    CHECK_EQ_INT(us, 1300);
    ratfw_servo_map(&cal, 0.00031f, &q, &us); /* 0.248 us rounds to 1500 */
    CHECK_EQ_INT(us, 1500);
    ratfw_servo_map(&cal, 0.0007f, &q, &us); /* 0.56 us rounds to 1501 */
    CHECK_EQ_INT(us, 1501);
}

static void test_clamp_and_limits(void)
{
    ratfw_servo_cal_t cal;
    float q;
    uint16_t us;
    uint32_t bits;
    ratfw_servo_cal_default(&cal);
    bits = ratfw_servo_map(&cal, 1.7f, &q, &us);
    CHECK_EQ_INT(bits, RATFW_MAP_ACTION_CLAMPED);
    CHECK_EQ_INT(us, 2300);
    bits = ratfw_servo_map(&cal, -3.0f, &q, &us);
    CHECK_EQ_INT(bits, RATFW_MAP_ACTION_CLAMPED);
    CHECK_EQ_INT(us, 700);
    /* angle limit */
    cal.min_rad = -0.5f;
    bits = ratfw_servo_map(&cal, -1.0f, &q, &us);
    CHECK_EQ_INT(bits, RATFW_MAP_LIMITED);
    CHECK_FEQ(q, -0.5f);
    CHECK_EQ_INT(us, 1245); /* 1500 - 509.2958 * 0.5 = 1245.35 */
    /* pulse limit */
    ratfw_servo_cal_default(&cal);
    cal.max_us = 2000u;
    bits = ratfw_servo_map(&cal, 1.0f, &q, &us);
    CHECK_EQ_INT(bits, RATFW_MAP_LIMITED);
    CHECK_EQ_INT(us, 2000);
    /* direction */
    ratfw_servo_cal_default(&cal);
    cal.direction = -1;
    ratfw_servo_map(&cal, 1.0f, &q, &us);
    CHECK_EQ_INT(us, 700);
    ratfw_servo_map(&cal, 0.5f, &q, &us);
    CHECK_EQ_INT(us, 1100);
    /* centre offset */
    ratfw_servo_cal_default(&cal);
    cal.centre_us = 1520.0f;
    ratfw_servo_map(&cal, 0.0f, &q, &us);
    CHECK_EQ_INT(us, 1520);
    bits = ratfw_servo_map(&cal, 1.0f, &q, &us);
    CHECK_EQ_INT(us, 2300);
    CHECK_EQ_INT(bits, RATFW_MAP_LIMITED);
    /* NaN and inf */
    ratfw_servo_cal_default(&cal);
    bits = ratfw_servo_map(&cal, NAN, &q, &us);
    CHECK_EQ_INT(us, 1500);
    CHECK(bits & RATFW_MAP_LIMITED);
    bits = ratfw_servo_angle_to_us(&cal, INFINITY, &q, &us);
    CHECK_EQ_INT(us, 1500);
    CHECK(bits & RATFW_MAP_LIMITED);
}

static void test_inverse(void)
{
    ratfw_servo_cal_t cal;
    float q;
    uint16_t us;
    int i;
    ratfw_servo_cal_default(&cal);
    CHECK_NEAR(ratfw_servo_us_to_angle(&cal, 1900.0f), 0.78539816, 1e-6);
    CHECK_NEAR(ratfw_servo_us_to_angle(&cal, 700.0f), -1.5707963, 1e-6);
    cal.direction = -1;
    cal.centre_us = 1480.0f;
    CHECK_NEAR(ratfw_servo_us_to_angle(&cal, 1480.0f), 0.0, 1e-9);
    /* round trip is within half a microsecond */
    for (i = -100; i <= 100; ++i) {
        float a = (float)i / 100.0f;
        ratfw_servo_map(&cal, a, &q, &us);
        if (us > cal.min_us && us < cal.max_us) {
            CHECK_NEAR(ratfw_servo_us_to_angle(&cal, (float)us), q, 0.5 / cal.us_per_rad + 1e-6);
        }
    }
}

static void test_valid(void)
{
    ratfw_servo_cal_t cal;
    ratfw_servo_cal_default(&cal);
    cal.direction = 0;
    CHECK(!ratfw_servo_cal_valid(&cal));
    ratfw_servo_cal_default(&cal);
    cal.us_per_rad = -1.0f;
    CHECK(!ratfw_servo_cal_valid(&cal));
    ratfw_servo_cal_default(&cal);
    cal.min_rad = 1.0f;
    cal.max_rad = -1.0f;
    CHECK(!ratfw_servo_cal_valid(&cal));
    ratfw_servo_cal_default(&cal);
    cal.min_us = 2400u;
    CHECK(!ratfw_servo_cal_valid(&cal));
    ratfw_servo_cal_default(&cal);
    cal.max_us = 3000u;
    CHECK(!ratfw_servo_cal_valid(&cal));
    ratfw_servo_cal_default(&cal);
    cal.centre_us = NAN;
    CHECK(!ratfw_servo_cal_valid(&cal));
    ratfw_servo_cal_default(&cal);
    cal.centre_us = 2350.0f;
    CHECK(!ratfw_servo_cal_valid(&cal));
}

static void test_hash(void)
{
    ratfw_servo_cal_t cal[RATFW_N_SERVOS];
    uint32_t h0, h1;
    unsigned i;
    for (i = 0u; i < RATFW_N_SERVOS; ++i) {
        ratfw_servo_cal_default(&cal[i]);
    }
    h0 = ratfw_servo_cal_hash(cal, RATFW_N_SERVOS);
    CHECK(h0 == ratfw_servo_cal_hash(cal, RATFW_N_SERVOS));
    cal[7].direction = -1;
    h1 = ratfw_servo_cal_hash(cal, RATFW_N_SERVOS);
    CHECK(h0 != h1);
    CHECK_EQ_INT(ratfw_servo_cal_hash(cal, 0u), 2166136261u); /* FNV offset basis */
    printf("default calibration hash 0x%08lx\n", (unsigned long)h0);
}

int main(void)
{
    RUN(test_defaults);
    RUN(test_clamp_and_limits);
    RUN(test_inverse);
    RUN(test_valid);
    RUN(test_hash);
    TEST_MAIN_END();
}
