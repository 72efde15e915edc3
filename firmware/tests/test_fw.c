/* test_fw.c - state machine, cluster timing, late actions, lockstep, faults (direct API). */
#include "ratfw/ratfw.h"
#include "ratfw_test.h"

static ratfw_t fw; /* tests only: big struct off the stack */

static ratfw_sensor_sample_t sample(float v, uint8_t contacts)
{
    ratfw_sensor_sample_t s;
    int i;
    memset(&s, 0, sizeof s);
    for (i = 0; i < 3; ++i) {
        s.acc[i] = 0.1f * v;
        s.gyro[i] = v + (float)i;
        s.vel[i] = 2.0f * v - (float)i;
    }
    s.quat[0] = 1.0f;
    s.quat[1] = 0.01f * v;
    s.foot_force[0] = v;
    s.contacts = contacts;
    return s;
}

static void fill(float a[8], float v)
{
    int i;
    for (i = 0; i < 8; ++i) {
        a[i] = v;
    }
}

static void init_armed(uint8_t lockstep, uint8_t n_step)
{
    ratfw_config_t c;
    ratfw_config_default(&c);
    c.watchdog_ticks = 0u; /* direct calls do not feed the watchdog */
    c.lockstep = lockstep;
    c.n_step = n_step;
    CHECK_EQ_INT(ratfw_init(&fw, &c), RATFW_RESULT_ACCEPTED);
    CHECK_EQ_INT(ratfw_hello(&fw, RATFW_PROTOCOL_VERSION), RATFW_RESULT_ACCEPTED);
    CHECK_EQ_INT(ratfw_command(&fw, RATFW_CMD_ARM), RATFW_RESULT_ACCEPTED);
    CHECK_EQ_INT(ratfw_state(&fw), RATFW_STATE_ARMED);
}

static void test_defaults(void)
{
    ratfw_config_t c;
    ratfw_servo_out_t out;
    ratfw_sensor_sample_t s = sample(1.0f, 1u);
    ratfw_config_default(&c);
    CHECK_EQ_INT(c.n_step, 5);
    CHECK_EQ_INT(c.watchdog_ticks, 15); /* 0.25 s at 60 Hz */
    CHECK_NEAR(c.tick_hz, 60.0, 0.0);
    CHECK_EQ_INT(ratfw_init(&fw, NULL), RATFW_RESULT_ACCEPTED);
    CHECK_EQ_INT(ratfw_state(&fw), RATFW_STATE_DISARMED);
    CHECK_EQ_INT(ratfw_step(&fw, &s, &out), RATFW_STEP_IDLE);
    CHECK_EQ_INT(out.enabled, 0);
    CHECK_EQ_INT(out.pulse_us[0], 0);
    CHECK_EQ_INT(out.tick, 1);
    CHECK_EQ_INT(ratfw_tick_count(&fw), 1);
    CHECK(ratfw_sizeof() == sizeof(ratfw_t));
    /* arming needs the handshake */
    CHECK_EQ_INT(ratfw_command(&fw, RATFW_CMD_ARM), RATFW_RESULT_NO_HANDSHAKE);
    CHECK_EQ_INT(ratfw_hello(&fw, 99u), RATFW_RESULT_INVALID);
    CHECK_EQ_INT(ratfw_command(&fw, RATFW_CMD_ARM), RATFW_RESULT_NO_HANDSHAKE);
    CHECK_EQ_INT(ratfw_command(&fw, 200u), RATFW_RESULT_UNSUPPORTED);
    /* actions are refused while disarmed */
    {
        float a[8];
        fill(a, 0.1f);
        CHECK_EQ_INT(ratfw_set_action(&fw, 1u, a), RATFW_RESULT_DENIED);
        CHECK_EQ_INT(ratfw_counters(&fw)->actions_denied, 1);
    }
    /* invalid init configuration falls back to the defaults */
    c.n_step = 0u;
    CHECK_EQ_INT(ratfw_init(&fw, &c), RATFW_RESULT_INVALID);
    CHECK_EQ_INT(ratfw_config(&fw)->n_step, 5);
}

static void test_run_clusters(void)
{
    ratfw_servo_out_t out;
    ratfw_sensor_sample_t s;
    float a[8];
    int k;
    init_armed(0u, 5u);
    /* armed, no action: neutral, idle */
    s = sample(0.0f, 0u);
    CHECK_EQ_INT(ratfw_step(&fw, &s, &out), RATFW_STEP_IDLE);
    CHECK_EQ_INT(out.enabled, 1);
    CHECK_EQ_INT(out.pulse_us[3], 1500);
    fill(a, 0.5f);
    a[1] = -0.25f;
    CHECK_EQ_INT(ratfw_set_action(&fw, 7u, a), RATFW_RESULT_ACCEPTED);
    for (k = 1; k <= 5; ++k) {
        int r;
        s = sample((float)k, k == 3 ? 0x2u : 0u);
        r = ratfw_step(&fw, &s, &out);
        CHECK_EQ_INT(r, k < 5 ? RATFW_STEP_TICK : RATFW_STEP_CLUSTER_DONE);
        CHECK_EQ_INT(out.state, RATFW_STATE_RUNNING);
        CHECK_EQ_INT(out.pulse_us[0], 1900);
        CHECK_EQ_INT(out.pulse_us[1], 1300);
        CHECK_EQ_INT(out.cluster_id, 7);
        CHECK_EQ_INT(out.tick_in_cluster, k);
    }
    {
        const ratfw_cluster_state_t *cs = ratfw_last_cluster(&fw);
        CHECK_EQ_INT(cs->cluster_id, 7);
        CHECK_EQ_INT(cs->n_ticks, 5);
        CHECK_EQ_INT(cs->contacts, 0x2);
        CHECK_EQ_INT(cs->n_air, 0);
        CHECK_EQ_INT(cs->tick, 6);
        CHECK_NEAR(cs->vel[0], 6.0, 1e-5);  /* mean of 2k, k = 1..5 */
        CHECK_NEAR(cs->gyro[2], 5.0, 1e-5); /* mean of k + 2 */
        CHECK_EQ_INT(cs->flags & RATFW_FLAG_LATE, 0);
    }
    /* next action arrives in time (a change within the firmware's limit, 1.0 per cluster) */
    fill(a, -0.5f);
    ratfw_set_action(&fw, 8u, a);
    for (k = 1; k <= 5; ++k) {
        s = sample(0.0f, 0u);
        ratfw_step(&fw, &s, &out);
        CHECK_EQ_INT(out.pulse_us[5], 1100);
    }
    CHECK_EQ_INT(ratfw_last_cluster(&fw)->cluster_id, 8);
    CHECK_EQ_INT(ratfw_last_cluster(&fw)->n_air, 1);
    /* late: no action, hold and flag */
    for (k = 1; k <= 5; ++k) {
        s = sample(0.0f, 0u);
        CHECK(ratfw_step(&fw, &s, &out) >= RATFW_STEP_TICK);
        CHECK_EQ_INT(out.pulse_us[5], 1100);
    }
    CHECK_EQ_INT(ratfw_last_cluster(&fw)->cluster_id, 8);
    CHECK(ratfw_last_cluster(&fw)->flags & RATFW_FLAG_LATE);
    CHECK_EQ_INT(ratfw_last_cluster(&fw)->n_air, 2);
    CHECK_EQ_INT(ratfw_counters(&fw)->late_clusters, 1);
    /* an action arriving mid-cluster waits for the boundary */
    fill(a, 0.0f);
    s = sample(0.0f, 0u);
    ratfw_step(&fw, &s, &out); /* tick 1 of a held cluster */
    ratfw_set_action(&fw, 9u, a);
    ratfw_step(&fw, &s, &out);
    CHECK_EQ_INT(out.pulse_us[0], 1100);
    CHECK_EQ_INT(out.cluster_id, 8);
    for (k = 3; k <= 5; ++k) {
        ratfw_step(&fw, &s, &out);
    }
    ratfw_step(&fw, &s, &out);
    CHECK_EQ_INT(out.pulse_us[0], 1500);
    CHECK_EQ_INT(out.cluster_id, 9);
    CHECK_EQ_INT(out.tick_in_cluster, 1);
    /* two actions before one boundary: the newest wins, flagged */
    ratfw_set_action(&fw, 10u, a);
    fill(a, 0.25f);
    ratfw_set_action(&fw, 11u, a);
    for (k = 2; k <= 5; ++k) {
        ratfw_step(&fw, &s, &out);
    }
    CHECK(ratfw_last_cluster(&fw)->flags & RATFW_FLAG_ACTION_OVERWRITTEN);
    ratfw_step(&fw, &s, &out);
    CHECK_EQ_INT(out.cluster_id, 11);
    CHECK_EQ_INT(out.pulse_us[0], 1700);
    CHECK_EQ_INT(ratfw_counters(&fw)->overwritten_actions, 1);
    /* disarm: outputs off, open cluster dropped */
    CHECK_EQ_INT(ratfw_command(&fw, RATFW_CMD_DISARM), RATFW_RESULT_ACCEPTED);
    CHECK_EQ_INT(ratfw_step(&fw, &s, &out), RATFW_STEP_IDLE);
    CHECK_EQ_INT(out.enabled, 0);
    CHECK_EQ_INT(out.pulse_us[0], 0);
    /* the disarm ended the session: arming needs a new hello; re-arm resets n_air */
    CHECK_EQ_INT(ratfw_session_open(&fw), 0);
    CHECK_EQ_INT(ratfw_command(&fw, RATFW_CMD_ARM), RATFW_RESULT_NO_HANDSHAKE);
    CHECK_EQ_INT(ratfw_hello(&fw, RATFW_PROTOCOL_VERSION), RATFW_RESULT_ACCEPTED);
    CHECK_EQ_INT(ratfw_command(&fw, RATFW_CMD_ARM), RATFW_RESULT_ACCEPTED);
    CHECK_EQ_INT(fw.cluster.n_air, 0);
}

static void test_nan_and_clamp(void)
{
    ratfw_servo_out_t out;
    ratfw_sensor_sample_t s = sample(0.0f, 1u);
    float a[8];
    int k;
    init_armed(0u, 2u);
    fill(a, 0.4f); /* the firmware's limit at n_step 2: 0.4 per cluster */
    ratfw_set_action(&fw, 1u, a);
    ratfw_step(&fw, &s, &out);
    ratfw_step(&fw, &s, &out);
    a[4] = NAN;
    CHECK_EQ_INT(ratfw_set_action(&fw, 2u, a), RATFW_RESULT_INVALID);
    for (k = 0; k < 2; ++k) {
        ratfw_step(&fw, &s, &out);
        CHECK_EQ_INT(out.pulse_us[4], 1820); /* last valid held */
        CHECK_EQ_INT(out.pulse_us[0], 1820);
        CHECK_EQ_INT(out.cluster_id, 2);
    }
    CHECK(ratfw_last_cluster(&fw)->flags & RATFW_FLAG_ACTION_REJECTED);
    CHECK_EQ_INT(ratfw_counters(&fw)->rejected_actions, 1);
    fill(a, 1.5f);
    a[0] = -INFINITY;
    ratfw_set_action(&fw, 3u, a);
    ratfw_step(&fw, &s, &out);
    CHECK_EQ_INT(out.pulse_us[1], 1820); /* inf is rejected as well */
    fill(a, 1.5f);
    ratfw_step(&fw, &s, &out);
    ratfw_set_action(&fw, 4u, a);
    ratfw_step(&fw, &s, &out);
    CHECK_EQ_INT(out.pulse_us[1], 2140); /* clamped to 1, then limited to 0.4 + 0.4 */
    ratfw_step(&fw, &s, &out);
    CHECK(ratfw_last_cluster(&fw)->flags & RATFW_FLAG_ACTION_CLAMPED);
    CHECK(ratfw_last_cluster(&fw)->flags & RATFW_FLAG_RATE_LIMITED);
    CHECK_EQ_INT(ratfw_last_cluster(&fw)->flags & RATFW_FLAG_ACTION_REJECTED, 0);
    CHECK_EQ_INT(ratfw_counters(&fw)->rate_limited, 1);
    ratfw_set_action(&fw, 5u, a);
    ratfw_step(&fw, &s, &out);
    CHECK_EQ_INT(out.pulse_us[1], 2300); /* the next cluster reaches the clamp */
    ratfw_step(&fw, &s, &out);
    CHECK(ratfw_last_cluster(&fw)->flags & RATFW_FLAG_ACTION_CLAMPED);
    CHECK_EQ_INT(ratfw_last_cluster(&fw)->flags & RATFW_FLAG_RATE_LIMITED, 0);
    /* a jump from +1 to -1 is spread over 5 clusters at 0.4 each */
    fill(a, -1.0f);
    for (k = 0; k < 5; ++k) {
        ratfw_set_action(&fw, 6u + (uint32_t)k, a);
        ratfw_step(&fw, &s, &out);
        CHECK_EQ_INT(out.pulse_us[3], k < 4 ? 2300 - 320 * (k + 1) : 700);
        ratfw_step(&fw, &s, &out);
    }
    CHECK_EQ_INT(ratfw_counters(&fw)->rate_limited, 5);
}

static void test_lockstep(void)
{
    ratfw_servo_out_t out;
    ratfw_sensor_sample_t s = sample(1.0f, 1u);
    float a[8];
    int k;
    init_armed(1u, 3u);
    CHECK_EQ_INT(ratfw_step(&fw, &s, &out), RATFW_STEP_WAITING);
    CHECK_EQ_INT(ratfw_tick_count(&fw), 0);
    CHECK_EQ_INT(out.pulse_us[0], 1500);
    CHECK(ratfw_flags(&fw) & RATFW_FLAG_LOCKSTEP);
    fill(a, 0.5f);
    ratfw_set_action(&fw, 1u, a);
    for (k = 1; k <= 3; ++k) {
        CHECK_EQ_INT(ratfw_step(&fw, &s, &out), k < 3 ? RATFW_STEP_TICK : RATFW_STEP_CLUSTER_DONE);
    }
    CHECK_EQ_INT(ratfw_tick_count(&fw), 3);
    for (k = 0; k < 10; ++k) {
        CHECK_EQ_INT(ratfw_step(&fw, &s, &out), RATFW_STEP_WAITING);
        CHECK_EQ_INT(out.pulse_us[0], 1900); /* held while waiting */
    }
    CHECK_EQ_INT(ratfw_tick_count(&fw), 3);
    CHECK_EQ_INT(ratfw_counters(&fw)->late_clusters, 0);
    fill(a, 0.0f);
    ratfw_set_action(&fw, 2u, a);
    CHECK_EQ_INT(ratfw_step(&fw, &s, &out), RATFW_STEP_TICK);
    CHECK_EQ_INT(out.pulse_us[0], 1500);
    CHECK_EQ_INT(ratfw_last_cluster(&fw)->cluster_id, 1);
    CHECK_EQ_INT(ratfw_last_cluster(&fw)->flags, 0); /* nothing happened in that cluster */
}

static void test_split_tick(void)
{
    ratfw_servo_out_t out;
    ratfw_sensor_sample_t s = sample(2.0f, 0u);
    float a[8];
    init_armed(0u, 1u);
    CHECK_EQ_INT(ratfw_tick_end(&fw, &s), RATFW_STEP_ERROR);
    CHECK_EQ_INT(ratfw_tick_begin(&fw, &out), RATFW_STEP_OPEN);
    CHECK_EQ_INT(ratfw_tick_begin(&fw, &out), RATFW_STEP_ERROR);
    CHECK_EQ_INT(ratfw_tick_end(&fw, &s), RATFW_STEP_IDLE);
    fill(a, 0.1f);
    ratfw_set_action(&fw, 5u, a);
    CHECK_EQ_INT(ratfw_tick_begin(&fw, &out), RATFW_STEP_OPEN);
    CHECK_EQ_INT(out.cluster_id, 5);
    CHECK_EQ_INT(ratfw_tick_end(&fw, &s), RATFW_STEP_CLUSTER_DONE);
    CHECK_NEAR(ratfw_last_cluster(&fw)->vel[0], 4.0, 0.0);
    CHECK_EQ_INT(ratfw_last_cluster(&fw)->n_air, 1);
    CHECK_EQ_INT(ratfw_step(&fw, NULL, NULL), RATFW_STEP_ERROR);
    CHECK_EQ_INT(ratfw_step(NULL, &s, &out), RATFW_STEP_ERROR);
}

static void test_faults(void)
{
    ratfw_servo_out_t out;
    ratfw_sensor_sample_t s = sample(1.0f, 1u);
    ratfw_sensor_sample_t bad = s;
    float a[8];
    int k;
    init_armed(0u, 5u);
    fill(a, 0.2f);
    ratfw_set_action(&fw, 1u, a);
    ratfw_step(&fw, &s, &out);
    /* invalid samples are replaced by the last valid one, then fault */
    bad.vel[1] = NAN;
    for (k = 1; k < (int)RATFW_SENSOR_FAULT_TICKS; ++k) {
        ratfw_step(&fw, &bad, &out);
        CHECK_EQ_INT(ratfw_state(&fw), RATFW_STATE_RUNNING);
    }
    CHECK_EQ_INT(ratfw_last_cluster(&fw)->n_ticks, 5);
    CHECK(ratfw_last_cluster(&fw)->flags & RATFW_FLAG_SENSOR_INVALID);
    CHECK_NEAR(ratfw_last_cluster(&fw)->vel[1], 1.0, 1e-6);
    ratfw_step(&fw, &bad, &out);
    ratfw_step(&fw, NULL, &out); /* NULL counts as invalid */
    CHECK_EQ_INT(ratfw_state(&fw), RATFW_STATE_FAULT);
    CHECK_EQ_INT(ratfw_fault(&fw), RATFW_FAULT_SENSOR);
    CHECK(ratfw_flags(&fw) & RATFW_FLAG_FAULT);
    ratfw_step(&fw, &s, &out);
    CHECK_EQ_INT(out.enabled, 0);
    CHECK_EQ_INT(out.pulse_us[0], 0);
    CHECK_EQ_INT(ratfw_command(&fw, RATFW_CMD_ARM), RATFW_RESULT_DENIED);
    CHECK_EQ_INT(ratfw_command(&fw, RATFW_CMD_DISARM), RATFW_RESULT_DENIED);
    CHECK_EQ_INT(ratfw_command(&fw, RATFW_CMD_CLEAR_FAULT), RATFW_RESULT_ACCEPTED);
    CHECK_EQ_INT(ratfw_state(&fw), RATFW_STATE_DISARMED);
    /* the fault ended the session */
    CHECK_EQ_INT(ratfw_command(&fw, RATFW_CMD_ARM), RATFW_RESULT_NO_HANDSHAKE);
    CHECK_EQ_INT(ratfw_hello(&fw, RATFW_PROTOCOL_VERSION), RATFW_RESULT_ACCEPTED);
    CHECK_EQ_INT(ratfw_command(&fw, RATFW_CMD_ARM), RATFW_RESULT_ACCEPTED);
    CHECK_EQ_INT(ratfw_command(&fw, RATFW_CMD_FAULT), RATFW_RESULT_ACCEPTED);
    CHECK_EQ_INT(ratfw_fault(&fw), RATFW_FAULT_HOST);
}

static void test_config_and_calibration(void)
{
    ratfw_config_t c;
    ratfw_servo_cal_t cal;
    ratfw_servo_out_t out;
    ratfw_sensor_sample_t s = sample(0.0f, 1u);
    float a[8];
    uint32_t h0;
    CHECK_EQ_INT(ratfw_init(&fw, NULL), RATFW_RESULT_ACCEPTED);
    c = *ratfw_config(&fw);
    c.n_step = 17u;
    CHECK_EQ_INT(ratfw_set_config(&fw, &c), RATFW_RESULT_INVALID);
    c.n_step = 16u;
    c.obs_mode = RATFW_OBS_LAST;
    c.tick_hz = 1.0f; /* fixed at init, ignored here */
    CHECK_EQ_INT(ratfw_set_config(&fw, &c), RATFW_RESULT_ACCEPTED);
    CHECK_EQ_INT(ratfw_config(&fw)->n_step, 16);
    CHECK_NEAR(ratfw_config(&fw)->tick_hz, 60.0, 0.0);
    CHECK_EQ_INT(fw.cluster.obs_mode, RATFW_OBS_LAST);
    h0 = ratfw_calibration_hash(&fw);
    ratfw_servo_cal_default(&cal);
    cal.direction = -1;
    cal.centre_us = 1510.0f;
    CHECK_EQ_INT(ratfw_set_calibration(&fw, 8u, &cal), RATFW_RESULT_INVALID);
    CHECK_EQ_INT(ratfw_set_calibration(&fw, 2u, &cal), RATFW_RESULT_ACCEPTED);
    CHECK(ratfw_calibration_hash(&fw) != h0);
    cal.direction = 2;
    CHECK_EQ_INT(ratfw_set_calibration(&fw, 2u, &cal), RATFW_RESULT_INVALID);
    CHECK_EQ_INT(ratfw_calibration(&fw, 2u)->direction, -1);
    ratfw_hello(&fw, RATFW_PROTOCOL_VERSION);
    ratfw_command(&fw, RATFW_CMD_ARM);
    CHECK_EQ_INT(ratfw_set_config(&fw, &c), RATFW_RESULT_DENIED);
    CHECK_EQ_INT(ratfw_set_calibration(&fw, 2u, ratfw_calibration(&fw, 1u)), RATFW_RESULT_DENIED);
    ratfw_step(&fw, &s, &out);
    CHECK_EQ_INT(out.pulse_us[2], 1510);
    fill(a, 0.5f);
    ratfw_set_action(&fw, 1u, a);
    ratfw_step(&fw, &s, &out);
    CHECK_EQ_INT(out.pulse_us[2], 1110);
    CHECK_EQ_INT(out.pulse_us[3], 1900);
}

static void test_tx_overflow(void)
{
    ratfw_config_t c;
    ratfw_servo_out_t out;
    ratfw_sensor_sample_t s = sample(0.5f, 1u);
    float a[8];
    uint8_t buf[64];
    int k;
    ratfw_config_default(&c);
    c.watchdog_ticks = 0u;
    c.telemetry = 1u;
    c.hil = 1u;
    ratfw_init(&fw, &c);
    ratfw_hello(&fw, RATFW_PROTOCOL_VERSION);
    ratfw_command(&fw, RATFW_CMD_ARM);
    fill(a, 0.0f);
    ratfw_set_action(&fw, 1u, a);
    for (k = 0; k < 100; ++k) {
        ratfw_step(&fw, &s, &out);
        CHECK(ratfw_tx_pending(&fw) <= RATFW_TX_RING_SIZE);
    }
    CHECK(ratfw_counters(&fw)->tx_dropped > 0u);
    CHECK(ratfw_last_cluster(&fw)->flags & RATFW_FLAG_TX_OVERFLOW);
    CHECK_EQ_INT(ratfw_tx_pop(&fw, buf, sizeof buf), sizeof buf);
    while (ratfw_tx_pop(&fw, buf, sizeof buf) > 0u) {
    }
    CHECK_EQ_INT(ratfw_tx_pending(&fw), 0);
}

/* The estimator's servo model is the port's: set while DISARMED (then kept through arming
   and a new session's reset of the estimator), refused while armed or out of range. */
static void test_est_servo_model(void)
{
    ratfw_config_t c;
    ratfw_est_servo_model_t m, bad;
    ratfw_servo_out_t out;
    ratfw_sensor_sample_t s = sample(0.0f, 0x0Fu);
    float a[8] = {0};
    ratfw_config_default(&c);
    c.watchdog_ticks = 0u;
    c.obs_mode = (uint8_t)RATFW_OBS_ESTIMATED;
    CHECK_EQ_INT(ratfw_init(&fw, &c), RATFW_RESULT_ACCEPTED);
    CHECK_EQ_INT(fw.est.servo_model.latency_ticks, RATFW_EST_SERVO_LATENCY_TICKS);
    ratfw_est_servo_model_default(&m);
    m.latency_ticks = 1u;
    m.joint_tau_s = 0.008f;
    CHECK_EQ_INT(ratfw_set_est_servo_model(&fw, &m), RATFW_RESULT_ACCEPTED);
    bad = m;
    bad.latency_ticks = (uint8_t)(RATFW_EST_LATENCY_MAX + 1u);
    CHECK_EQ_INT(ratfw_set_est_servo_model(&fw, &bad), RATFW_RESULT_INVALID);
    CHECK_EQ_INT(ratfw_set_est_servo_model(&fw, NULL), RATFW_RESULT_INVALID);
    CHECK_EQ_INT(ratfw_hello(&fw, RATFW_PROTOCOL_VERSION), RATFW_RESULT_ACCEPTED);
    CHECK_EQ_INT(ratfw_command(&fw, RATFW_CMD_ARM), RATFW_RESULT_ACCEPTED);
    CHECK_EQ_INT(ratfw_set_est_servo_model(&fw, &bad), RATFW_RESULT_DENIED);
    ratfw_set_action(&fw, 1u, a);
    ratfw_step(&fw, &s, &out);
    CHECK_EQ_INT(fw.est.servo_model.latency_ticks, 1);
    CHECK(fw.est.servo_model.joint_tau_s == 0.008f);
}

int main(void)
{
    RUN(test_defaults);
    RUN(test_run_clusters);
    RUN(test_nan_and_clamp);
    RUN(test_lockstep);
    RUN(test_split_tick);
    RUN(test_faults);
    RUN(test_config_and_calibration);
    RUN(test_tx_overflow);
    RUN(test_est_servo_model);
    TEST_MAIN_END();
}
