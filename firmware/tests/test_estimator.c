/* test_estimator.c - properties of the state estimator that need no twin (the parity with the
 * Python reference on twin traces is tests/test_estimator_parity.py). */
#include <math.h>
#include <stdlib.h>

#include "ratfw/ratfw_estimator.h"
#include "ratfw_test.h"

#define G 9.81f

static const float zero8[RATFW_N_SERVOS] = {0};

static float up_z_error(const float q[4], const float acc[3])
{
    /* angle between the estimated up direction (R^T e_z) and the accelerometer's */
    const float w = q[0], x = q[1], y = q[2], z = q[3];
    float up[3], n = sqrtf(acc[0] * acc[0] + acc[1] * acc[1] + acc[2] * acc[2]), c;
    up[0] = 2.0f * (x * z - w * y);
    up[1] = 2.0f * (y * z + w * x);
    up[2] = w * w - x * x - y * y + z * z;
    c = (up[0] * acc[0] + up[1] * acc[1] + up[2] * acc[2]) / n;
    c = c > 1.0f ? 1.0f : c;
    return acosf(c);
}

/* Standing still: velocity stays 0, the attitude level, the gyro passes through. */
static void test_standing_still(void)
{
    ratfw_est_t e;
    ratfw_est_out_t o;
    const float acc[3] = {0.0f, 0.0f, G};
    const float gyro[3] = {0.0f, 0.0f, 0.0f};
    int t;
    ratfw_est_init(&e, 60.0f);
    for (t = 0; t < 600; ++t) {
        ratfw_est_step(&e, acc, gyro, 0x0Fu, zero8, &o);
    }
    CHECK_NEAR(o.vel[0], 0.0f, 1e-4f);
    CHECK_NEAR(o.vel[1], 0.0f, 1e-4f);
    CHECK_NEAR(o.vel[2], 0.0f, 1e-4f);
    CHECK_NEAR(o.gyro[0], 0.0f, 1e-6f);
    CHECK_NEAR(o.gyro[2], 0.0f, 1e-6f);
    CHECK_NEAR(o.quat[0], 1.0f, 1e-5f);
    CHECK(up_z_error(o.quat, acc) < 1e-3f);
}

/* The attitude starts from the accelerometer: tilted by 20 deg about y, yaw 0. */
static void test_initial_tilt_from_gravity(void)
{
    ratfw_est_t e;
    ratfw_est_out_t o;
    const float th = 0.349065850f;
    const float acc[3] = {-G * sinf(th), 0.0f, G * cosf(th)};
    const float gyro[3] = {0.0f, 0.0f, 0.0f};
    unsigned t;
    ratfw_est_init(&e, 60.0f);
    for (t = 0u; t < RATFW_EST_INIT_TICKS; ++t) {
        ratfw_est_step(&e, acc, gyro, 0x0Fu, zero8, &o);
    }
    CHECK(up_z_error(o.quat, acc) < 1e-5f);
    CHECK_NEAR(o.quat[3], 0.0f, 1e-7f); /* no yaw component */
    CHECK_NEAR(2.0f * asinf(o.quat[2]), th, 1e-5f);
}

/* A gyro bias that appears after the calibration is learnt on the tilt axes (Mahony's
   integral); the attitude error it causes stays bounded. */
static void test_gyro_bias_is_learnt(void)
{
    ratfw_est_t e;
    ratfw_est_out_t o;
    const float acc[3] = {0.0f, 0.0f, G};
    const float still[3] = {0.0f, 0.0f, 0.0f};
    const float biased[3] = {0.02f, -0.03f, 0.0f};
    int t;
    ratfw_est_init(&e, 60.0f);
    for (t = 0; t < 5; ++t) {
        ratfw_est_step(&e, acc, still, 0x0Fu, zero8, &o);
    }
    for (t = 0; t < 60 * 120; ++t) {
        ratfw_est_step(&e, acc, biased, 0x0Fu, zero8, &o);
    }
    CHECK(fabsf(o.gyro[0]) < 0.002f);
    CHECK(fabsf(o.gyro[1]) < 0.002f);
    CHECK(up_z_error(o.quat, acc) < 0.02f);
}

/* No foot on the ground: the velocity integrates the rotated accelerometer minus gravity. */
static void test_flight_integrates_the_accelerometer(void)
{
    ratfw_est_t e;
    ratfw_est_out_t o;
    const float rest[3] = {0.0f, 0.0f, G};
    const float push[3] = {0.0f, 0.0f, G + 2.0f}; /* 2 m/s^2 up: along gravity, no tilt */
    const float gyro[3] = {0.0f, 0.0f, 0.0f};
    int t;
    ratfw_est_init(&e, 60.0f);
    for (t = 0; t < 5; ++t) {
        ratfw_est_step(&e, rest, gyro, 0x0Fu, zero8, &o);
    }
    for (t = 0; t < 30; ++t) { /* 0.5 s */
        ratfw_est_step(&e, push, gyro, 0x00u, zero8, &o);
    }
    CHECK_NEAR(o.vel[2], 1.0f, 1e-3f);
    CHECK_NEAR(o.vel[0], 0.0f, 1e-4f);
}

/* lin_acc_comp: refused out of range, kept across resets; a level trunk accelerating forwards
   (no stance: the velocity filter integrates it) tilts the Mahony attitude without it, and
   not with it (the filter's own acceleration is taken out of the specific force). */
static void test_lin_acc_comp(void)
{
    ratfw_est_t e;
    ratfw_est_out_t o;
    const float rest[3] = {0.0f, 0.0f, G};
    const float push[3] = {2.0f, 0.0f, G}; /* level, 2 m/s^2 forwards */
    const float gyro[3] = {0.0f, 0.0f, 0.0f};
    float tilt[2];
    int t, k;
    for (k = 0; k < 2; ++k) {
        ratfw_est_init(&e, 60.0f);
        CHECK(e.lin_acc_comp == RATFW_EST_LIN_ACC_COMP);
        CHECK(ratfw_est_set_lin_acc_comp(&e, -0.1f) == -1);
        CHECK(ratfw_est_set_lin_acc_comp(&e, 1.5f) == -1);
        CHECK(ratfw_est_set_lin_acc_comp(&e, NAN) == -1);
        CHECK(ratfw_est_set_lin_acc_comp(&e, k == 0 ? 0.0f : 1.0f) == 0);
        ratfw_est_reset(&e);
        CHECK(e.lin_acc_comp == (k == 0 ? 0.0f : 1.0f));
        for (t = 0; t < 5; ++t) {
            ratfw_est_step(&e, rest, gyro, 0x0Fu, zero8, &o);
        }
        for (t = 0; t < 60; ++t) { /* 1 s */
            ratfw_est_step(&e, push, gyro, 0x00u, zero8, &o);
        }
        tilt[k] = up_z_error(o.quat, rest);
    }
    /* measured 0.109 and 0.0030 rad: with it only the first push tick (before the velocity
       filter has seen the acceleration) and its gyro-bias integral tilt it */
    CHECK(tilt[0] > 0.05f);
    CHECK(tilt[1] < 0.01f);
}

/* Stance feet at rest relative to the ground pull a drifting velocity back to 0. */
static void test_stance_corrects_drift(void)
{
    ratfw_est_t e;
    ratfw_est_out_t o;
    const float rest[3] = {0.0f, 0.0f, G};
    const float push[3] = {1.0f, 0.0f, G};
    const float gyro[3] = {0.0f, 0.0f, 0.0f};
    int t;
    ratfw_est_init(&e, 60.0f);
    for (t = 0; t < 5; ++t) {
        ratfw_est_step(&e, rest, gyro, 0x0Fu, zero8, &o);
    }
    for (t = 0; t < 30; ++t) {
        ratfw_est_step(&e, push, gyro, 0x00u, zero8, &o);
    }
    for (t = 0; t < 60; ++t) {
        ratfw_est_step(&e, rest, gyro, 0x0Fu, zero8, &o);
    }
    CHECK(fabsf(o.vel[0]) < 0.02f);
}

/* Feet that sweep backwards in stance at a known rate mean the trunk moves forwards. */
static void test_leg_sweep_gives_forward_velocity(void)
{
    ratfw_est_t e, probe;
    ratfw_est_out_t o;
    const float acc[3] = {0.0f, 0.0f, G};
    const float gyro[3] = {0.0f, 0.0f, 0.0f};
    float angle[RATFW_N_SERVOS] = {0};
    float x0 = 0.0f, x1 = 0.0f;
    int t, leg;
    ratfw_est_init(&e, 60.0f);
    for (t = 0; t < 5; ++t) {
        ratfw_est_step(&e, acc, gyro, 0x0Fu, angle, &o);
    }
    /* hips from +0.2 towards -0.2 rad at 0.3 rad/s (below the servo speed) */
    for (leg = 0; leg < 4; ++leg) {
        angle[2 * leg] = 0.2f;
    }
    for (t = 0; t < 30; ++t) { /* set points reach +0.2 */
        ratfw_est_step(&e, acc, gyro, 0x0Fu, angle, &o);
    }
    probe = e;
    x0 = probe.feet[0][0];
    for (t = 0; t < 60; ++t) {
        for (leg = 0; leg < 4; ++leg) {
            angle[2 * leg] = 0.2f - 0.3f * (float)(t + 1) / 60.0f;
        }
        ratfw_est_step(&e, acc, gyro, 0x0Fu, angle, &o);
    }
    x1 = e.feet[0][0];
    /* the foot moved backwards in the trunk frame; the trunk forwards at about that rate */
    CHECK(x1 < x0);
    CHECK(o.vel[0] > 0.0f);
    CHECK_NEAR(o.vel[0], (x0 - x1) / 1.0f, 0.5f * (x0 - x1));
}

/* The servo model: a command moves the modelled servos latency_ticks later, the model
   survives resets, and a model out of range is refused (the old one kept). */
static void test_servo_model_latency(void)
{
    ratfw_est_t e;
    ratfw_est_out_t o;
    ratfw_est_servo_model_t m, bad;
    const float acc[3] = {0.0f, 0.0f, G};
    const float gyro[3] = {0.0f, 0.0f, 0.0f};
    float angle[RATFW_N_SERVOS] = {0};
    unsigned lat, t;
    for (lat = 0u; lat <= RATFW_EST_LATENCY_MAX; ++lat) {
        ratfw_est_init(&e, 60.0f);
        ratfw_est_servo_model_default(&m);
        m.latency_ticks = (uint8_t)lat;
        CHECK(ratfw_est_set_servo_model(&e, &m) == 0);
        ratfw_est_reset(&e);
        CHECK(e.servo_model.latency_ticks == lat);
        for (t = 0u; t < RATFW_EST_INIT_TICKS; ++t) {
            ratfw_est_step(&e, acc, gyro, 0x0Fu, zero8, &o);
        }
        angle[0] = 0.1f; /* one hip steps; it is commanded from now on */
        for (t = 0u; t < lat; ++t) {
            ratfw_est_step(&e, acc, gyro, 0x0Fu, angle, &o);
            CHECK(e.servo[0] == 0.0f); /* not acting on it yet */
        }
        ratfw_est_step(&e, acc, gyro, 0x0Fu, angle, &o);
        CHECK(e.servo[0] > 0.0f);
        angle[0] = 0.0f;
    }
    ratfw_est_init(&e, 60.0f);
    ratfw_est_servo_model_default(&m);
    bad = m;
    bad.latency_ticks = (uint8_t)(RATFW_EST_LATENCY_MAX + 1u);
    CHECK(ratfw_est_set_servo_model(&e, &bad) == -1);
    bad = m;
    bad.speed_rad_s = 0.0f;
    CHECK(ratfw_est_set_servo_model(&e, &bad) == -1);
    bad = m;
    bad.joint_tau_s = -1e-3f;
    CHECK(ratfw_est_set_servo_model(&e, &bad) == -1);
    bad.joint_tau_s = NAN;
    CHECK(ratfw_est_set_servo_model(&e, &bad) == -1);
    CHECK(ratfw_est_set_servo_model(&e, NULL) == -1);
    CHECK(e.servo_model.latency_ticks == m.latency_ticks);
    CHECK(e.servo_model.speed_rad_s == m.speed_rad_s);
}

/* Bounded random inputs never make the state non-finite. */
static void test_random_inputs_stay_finite(void)
{
    ratfw_est_t e;
    ratfw_est_out_t o;
    float acc[3], gyro[3], angle[RATFW_N_SERVOS];
    int t, i, bad = 0;
    srand(1);
    ratfw_est_init(&e, 60.0f);
    for (t = 0; t < 20000; ++t) {
        for (i = 0; i < 3; ++i) {
            acc[i] = ((float)rand() / (float)RAND_MAX - 0.5f) * 2.0f * 24.0f * G;
            gyro[i] = ((float)rand() / (float)RAND_MAX - 0.5f) * 70.0f;
        }
        for (i = 0; i < (int)RATFW_N_SERVOS; ++i) {
            angle[i] = ((float)rand() / (float)RAND_MAX - 0.5f) * 3.14159f;
        }
        ratfw_est_step(&e, acc, gyro, (uint8_t)(rand() & 0x0F), angle, &o);
        for (i = 0; i < 3; ++i) {
            bad += !isfinite(o.vel[i]) || !isfinite(o.gyro[i]);
        }
        for (i = 0; i < 4; ++i) {
            bad += !isfinite(o.quat[i]);
        }
    }
    CHECK_EQ_INT(bad, 0);
}

int main(void)
{
    RUN(test_standing_still);
    RUN(test_initial_tilt_from_gravity);
    RUN(test_gyro_bias_is_learnt);
    RUN(test_flight_integrates_the_accelerometer);
    RUN(test_lin_acc_comp);
    RUN(test_stance_corrects_drift);
    RUN(test_leg_sweep_gives_forward_velocity);
    RUN(test_servo_model_latency);
    RUN(test_random_inputs_stay_finite);
    TEST_MAIN_END();
}
