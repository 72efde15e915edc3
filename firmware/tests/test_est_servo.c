/* test_est_servo.c - the estimator's servo model (issue 30 item 4): the generated default, its
   range checks (which value is out of range, for the NACK's reason) and hash, a new model
   taken without a reset (the attitude converged since power-up is kept) and kept across
   resets; uploaded only while DISARMED and by the session's host, read back with its hash
   (RAT_CALIB_GET 251) over MAVLink and CAN. */
#include "host_side.h"
#include "ratfw_test.h"

static ratfw_t fw; /* tests only: big struct off the stack */
static host_t host;

static const float k_zero8[RATFW_N_SERVOS] = {0};

/* A model unlike the default (an MG90S behind a 50 Hz frame, a slower joint). */
static ratfw_est_servo_model_t other_model(void)
{
    ratfw_est_servo_model_t m;
    m.speed_rad_s = 8.7f;
    m.joint_tau_s = 0.025f;
    m.latency_ticks = 1u;
    return m;
}

static int models_equal(const ratfw_est_servo_model_t *a, const ratfw_est_servo_model_t *b)
{
    return a->speed_rad_s == b->speed_rad_s && a->joint_tau_s == b->joint_tau_s &&
           a->latency_ticks == b->latency_ticks;
}

/* ---- the estimator's own API ------------------------------------------------------------- */

static void test_default_checks_and_hash(void)
{
    ratfw_est_t e;
    ratfw_est_servo_model_t d, m, bad;
    uint32_t h0;
    ratfw_est_init(&e, 60.0f);
    ratfw_est_servo_model_default(&d);
    CHECK(models_equal(&e.servo_model, &d));
    CHECK(d.speed_rad_s == RATFW_EST_SERVO_SPEED && d.joint_tau_s == RATFW_EST_JOINT_TAU);
    CHECK_EQ_INT(d.latency_ticks, RATFW_EST_SERVO_LATENCY_TICKS);
    CHECK_EQ_INT(ratfw_est_servo_model_check(&d), 0);
    h0 = ratfw_est_servo_model_hash(&d);
    /* FNV-1a over speed and tau as float32 little-endian, then the latency byte */
    {
        uint8_t b[9];
        uint32_t u;
        memcpy(&u, &d.speed_rad_s, 4u);
        b[0] = (uint8_t)u, b[1] = (uint8_t)(u >> 8), b[2] = (uint8_t)(u >> 16);
        b[3] = (uint8_t)(u >> 24);
        memcpy(&u, &d.joint_tau_s, 4u);
        b[4] = (uint8_t)u, b[5] = (uint8_t)(u >> 8), b[6] = (uint8_t)(u >> 16);
        b[7] = (uint8_t)(u >> 24);
        b[8] = d.latency_ticks;
        CHECK_EQ_INT(ratfw_fnv1a(RATFW_FNV1A_BASIS, b, 9u), h0);
    }
    m = other_model();
    CHECK(ratfw_est_servo_model_hash(&m) != h0);
    bad = d; /* each field changes the hash */
    bad.latency_ticks = 2u;
    CHECK(ratfw_est_servo_model_hash(&bad) != h0);
    /* each value out of range has its own bit; several at once all of theirs */
    bad = d;
    bad.speed_rad_s = 0.0f;
    CHECK_EQ_INT(ratfw_est_servo_model_check(&bad), RATFW_EST_SERVO_BAD_SPEED);
    bad.speed_rad_s = NAN;
    CHECK_EQ_INT(ratfw_est_servo_model_check(&bad), RATFW_EST_SERVO_BAD_SPEED);
    bad.speed_rad_s = INFINITY;
    CHECK_EQ_INT(ratfw_est_servo_model_check(&bad), RATFW_EST_SERVO_BAD_SPEED);
    bad.speed_rad_s = RATFW_EST_SERVO_SPEED_MAX * 1.001f;
    CHECK_EQ_INT(ratfw_est_servo_model_check(&bad), RATFW_EST_SERVO_BAD_SPEED);
    bad.speed_rad_s = RATFW_EST_SERVO_SPEED_MAX; /* the bound itself is taken */
    CHECK_EQ_INT(ratfw_est_servo_model_check(&bad), 0);
    bad.joint_tau_s = -1e-4f;
    CHECK_EQ_INT(ratfw_est_servo_model_check(&bad), RATFW_EST_SERVO_BAD_TAU);
    bad.joint_tau_s = NAN;
    CHECK_EQ_INT(ratfw_est_servo_model_check(&bad), RATFW_EST_SERVO_BAD_TAU);
    bad.joint_tau_s = RATFW_EST_JOINT_TAU_MAX * 1.001f;
    CHECK_EQ_INT(ratfw_est_servo_model_check(&bad), RATFW_EST_SERVO_BAD_TAU);
    bad.joint_tau_s = 0.0f; /* no lag is a model */
    CHECK_EQ_INT(ratfw_est_servo_model_check(&bad), 0);
    bad.latency_ticks = (uint8_t)(RATFW_EST_LATENCY_MAX + 1u);
    CHECK_EQ_INT(ratfw_est_servo_model_check(&bad), RATFW_EST_SERVO_BAD_LATENCY);
    bad.speed_rad_s = -1.0f;
    bad.joint_tau_s = INFINITY;
    CHECK_EQ_INT(ratfw_est_servo_model_check(&bad),
                 RATFW_EST_SERVO_BAD_SPEED | RATFW_EST_SERVO_BAD_TAU | RATFW_EST_SERVO_BAD_LATENCY);
    CHECK_EQ_INT(ratfw_est_servo_model_check(NULL),
                 RATFW_EST_SERVO_BAD_SPEED | RATFW_EST_SERVO_BAD_TAU | RATFW_EST_SERVO_BAD_LATENCY);
    /* refused: the model unchanged */
    CHECK_EQ_INT(ratfw_est_set_servo_model(&e, &bad), -1);
    CHECK_EQ_INT(ratfw_est_set_servo_model(&e, NULL), -1);
    CHECK(models_equal(&e.servo_model, &d));
    /* taken, and kept by reset and rearm */
    CHECK_EQ_INT(ratfw_est_set_servo_model(&e, &m), 0);
    ratfw_est_reset(&e);
    ratfw_est_rearm(&e);
    CHECK(models_equal(&e.servo_model, &m));
}

/* A model set after the estimator has converged keeps its attitude and biases (no reset):
   the estimator runs from power-up and an upload comes while the robot stands disarmed. */
static void test_set_keeps_the_attitude(void)
{
    ratfw_est_t e;
    ratfw_est_out_t o;
    ratfw_est_servo_model_t m = other_model();
    const float tilt = 0.2f;
    const float acc[3] = {-9.81f * sinf(tilt), 0.0f, 9.81f * cosf(tilt)};
    const float gyro[3] = {0.01f, -0.02f, 0.0f}; /* a bias the filter learns */
    float q[4], bias[3];
    uint32_t k;
    int i;
    ratfw_est_init(&e, 60.0f);
    for (i = 0; i < 600; ++i) {
        ratfw_est_step(&e, acc, gyro, 0x0Fu, k_zero8, &o);
    }
    memcpy(q, e.q, sizeof q);
    memcpy(bias, e.gyro_bias, sizeof bias);
    k = e.k;
    CHECK(k >= RATFW_EST_INIT_TICKS);
    CHECK(fabsf(bias[0]) > 1e-3f);
    CHECK_EQ_INT(ratfw_est_set_servo_model(&e, &m), 0);
    CHECK(memcmp(q, e.q, sizeof q) == 0);
    CHECK(memcmp(bias, e.gyro_bias, sizeof bias) == 0);
    CHECK_EQ_INT(e.k, k);
    CHECK_EQ_INT(e.n_hist, 0); /* the command history restarts with the new latency */
    /* and the next step is no velocity of its own (standing, the legs still) */
    ratfw_est_step(&e, acc, gyro, 0x0Fu, k_zero8, &o);
    CHECK(fabsf(o.vel[0]) < 0.05f && fabsf(o.vel[1]) < 0.05f);
}

static void test_upload_rules(void)
{
    ratfw_est_servo_model_t m = other_model(), d, bad;
    ratfw_config_t c;
    uint32_t h0;
    ratfw_config_default(&c);
    c.watchdog_ticks = 0u;
    CHECK_EQ_INT(ratfw_init(&fw, &c), RATFW_RESULT_ACCEPTED);
    CHECK(ratfw_capabilities(&fw) & RATFW_CAP_EST_SERVO);
    ratfw_est_servo_model_default(&d);
    CHECK(models_equal(ratfw_est_servo_model(&fw), &d));
    h0 = ratfw_est_servo_model_hash_of(&fw);
    CHECK_EQ_INT(h0, ratfw_est_servo_model_hash(&d));
    bad = m;
    bad.joint_tau_s = NAN;
    CHECK_EQ_INT(ratfw_set_est_servo_model(&fw, &bad), RATFW_RESULT_INVALID);
    CHECK_EQ_INT(ratfw_set_est_servo_model(&fw, NULL), RATFW_RESULT_INVALID);
    CHECK_EQ_INT(ratfw_est_servo_model_hash_of(&fw), h0);
    CHECK_EQ_INT(ratfw_set_est_servo_model(&fw, &m), RATFW_RESULT_ACCEPTED);
    CHECK_EQ_INT(ratfw_est_servo_model_hash_of(&fw), ratfw_est_servo_model_hash(&m));
    /* kept by a session's end and a new one */
    CHECK_EQ_INT(ratfw_hello(&fw, RATFW_PROTOCOL_VERSION), RATFW_RESULT_ACCEPTED);
    ratfw_session_end(&fw);
    CHECK_EQ_INT(ratfw_hello(&fw, RATFW_PROTOCOL_VERSION), RATFW_RESULT_ACCEPTED);
    CHECK(models_equal(ratfw_est_servo_model(&fw), &m));
    /* armed: denied, unchanged (a valid model too) */
    CHECK_EQ_INT(ratfw_command(&fw, RATFW_CMD_ARM), RATFW_RESULT_ACCEPTED);
    CHECK_EQ_INT(ratfw_set_est_servo_model(&fw, &d), RATFW_RESULT_DENIED);
    CHECK(models_equal(ratfw_est_servo_model(&fw), &m));
    CHECK_EQ_INT(ratfw_command(&fw, RATFW_CMD_DISARM), RATFW_RESULT_ACCEPTED);
    CHECK_EQ_INT(ratfw_set_est_servo_model(&fw, &d), RATFW_RESULT_ACCEPTED);
    CHECK_EQ_INT(ratfw_est_servo_model_hash_of(&fw), h0);
}

/* ---- over MAVLink ----------------------------------------------------------------------- */

/* The RAT_EST_SERVO frames since the last clear (n: how many; out: the last). */
static int servo_replies(mavlink_rat_est_servo_t *out)
{
    int i, n = 0;
    host_drain(&host, &fw);
    for (i = 0; i < host.n_msgs; ++i) {
        if (host.msgs[i].msgid == MAVLINK_MSG_ID_RAT_EST_SERVO) {
            mavlink_msg_rat_est_servo_decode(&host.msgs[i], out);
            ++n;
        }
    }
    host_clear(&host);
    return n;
}

static void send_model(const ratfw_est_servo_model_t *m)
{
    mavlink_msg_rat_est_servo_set_pack_status(HOST_IDS(&host), m->speed_rad_s, m->joint_tau_s,
                                              m->latency_ticks);
    host_finish(&host, &fw);
}

static void test_over_mavlink(void)
{
    ratfw_est_servo_model_t m = other_model(), bad;
    mavlink_rat_est_servo_t r;
    const uint32_t h0 = (ratfw_init(&fw, NULL), ratfw_est_servo_model_hash_of(&fw));
    host_init(&host);
    /* no session: NO_HANDSHAKE, unchanged */
    send_model(&m);
    CHECK_EQ_INT(servo_replies(&r), 1);
    CHECK_EQ_INT(r.result, RAT_RESULT_NO_HANDSHAKE);
    CHECK_EQ_INT(r.refused, 0);
    CHECK_EQ_INT(r.servo_model_hash, h0);
    CHECK_EQ_INT(ratfw_counters(&fw)->no_session, 1);
    /* another host while ours has the session: ignored */
    host_hello(&host, &fw, RAT_PROTOCOL_VERSION, 9u);
    mavlink_msg_rat_est_servo_set_pack_status(HOST_SYSID - 1u, HOST_COMPID, &host.tx_status,
                                              &host.tx_msg, m.speed_rad_s, m.joint_tau_s,
                                              m.latency_ticks);
    host_finish(&host, &fw);
    host_drain(&host, &fw);
    CHECK_EQ_INT(host_count(&host, MAVLINK_MSG_ID_RAT_EST_SERVO), 0);
    CHECK(host_last(&host, MAVLINK_MSG_ID_RAT_EST_SERVO) == NULL);
    CHECK(ratfw_counters(&fw)->rx_foreign >= 1u);
    host_clear(&host);
    CHECK_EQ_INT(ratfw_est_servo_model_hash_of(&fw), h0);
    /* the session's host: accepted, the model and its hash in the answer */
    send_model(&m);
    CHECK_EQ_INT(servo_replies(&r), 1);
    CHECK_EQ_INT(r.result, RAT_RESULT_ACCEPTED);
    CHECK_EQ_INT(r.refused, 0);
    CHECK(r.speed_rad_s == m.speed_rad_s && r.joint_tau_s == m.joint_tau_s);
    CHECK_EQ_INT(r.latency_ticks, m.latency_ticks);
    CHECK_EQ_INT(r.servo_model_hash, ratfw_est_servo_model_hash(&m));
    CHECK(models_equal(ratfw_est_servo_model(&fw), &m));
    /* out of range: INVALID, the values named, the model unchanged (answered with it) */
    bad = m;
    bad.joint_tau_s = 2.0f;
    bad.latency_ticks = 9u;
    send_model(&bad);
    CHECK_EQ_INT(servo_replies(&r), 1);
    CHECK_EQ_INT(r.result, RAT_RESULT_INVALID);
    CHECK_EQ_INT(r.refused, RATFW_EST_SERVO_BAD_TAU | RATFW_EST_SERVO_BAD_LATENCY);
    CHECK(r.joint_tau_s == m.joint_tau_s);
    CHECK_EQ_INT(r.servo_model_hash, ratfw_est_servo_model_hash(&m));
    /* read back: RAT_CALIB_GET 251, one answer */
    mavlink_msg_rat_calib_get_pack_status(HOST_IDS(&host), 251u);
    host_finish(&host, &fw);
    CHECK_EQ_INT(servo_replies(&r), 1);
    CHECK_EQ_INT(r.result, RAT_RESULT_ACCEPTED);
    CHECK_EQ_INT(r.servo_model_hash, ratfw_est_servo_model_hash(&m));
    CHECK(r.speed_rad_s == m.speed_rad_s);
    /* armed: DENIED (reason 0: not a value's fault), unchanged */
    host_config(&host, &fw, 30u, 5u, RAT_OBS_MODE_ESTIMATED, 0u, 0u, 0u);
    host_command(&host, &fw, RAT_CMD_ARM);
    host_heartbeat(&host, &fw);
    host_action(&host, &fw, 1u, k_zero8);
    host_clear(&host);
    ratfw_est_servo_model_default(&bad);
    send_model(&bad);
    CHECK_EQ_INT(ratfw_state(&fw), RATFW_STATE_ARMED);
    CHECK_EQ_INT(servo_replies(&r), 1);
    CHECK_EQ_INT(r.result, RAT_RESULT_DENIED);
    CHECK_EQ_INT(r.refused, 0);
    CHECK_EQ_INT(r.servo_model_hash, ratfw_est_servo_model_hash(&m));
}

/* ---- over CAN (frame records of firmware/protocol/rat_hil.dbc) ---------------------------- */

#define CAN_CALIB_GET_0 266u /* RAT_CALIB_GET_0 */
#define CAN_SERVO_SET_0 290u /* RAT_EST_SERVO_SET_0 .. _1 */
#define CAN_SERVO_0 602u     /* RAT_EST_SERVO_0 .. _1 */

static void can_rec(uint8_t *r, uint32_t id, uint8_t dlc, const uint8_t *data)
{
    memset(r, 0, RATFW_CAN_RECORD_LEN);
    r[0] = (uint8_t)id;
    r[1] = (uint8_t)(id >> 8);
    r[4] = dlc;
    memcpy(&r[5], data, dlc);
}

static void can_send_model(const ratfw_est_servo_model_t *m)
{
    uint8_t recs[2u * RATFW_CAN_RECORD_LEN], d[8];
    memcpy(d, &m->speed_rad_s, 4u); /* float32 little-endian (the host's byte order) */
    memcpy(d + 4, &m->joint_tau_s, 4u);
    can_rec(&recs[0], CAN_SERVO_SET_0, 8u, d);
    can_rec(&recs[RATFW_CAN_RECORD_LEN], CAN_SERVO_SET_0 + 1u, 1u, &m->latency_ticks);
    CHECK_EQ_INT(ratfw_rx(&fw, recs, sizeof recs), 1);
}

typedef struct {
    uint32_t hash;
    ratfw_est_servo_model_t model;
    uint8_t result, refused;
} can_servo_t;

/* The RAT_EST_SERVO messages the firmware sent (their two records each); out: the last. */
static int can_replies(can_servo_t *out)
{
    static uint8_t buf[RATFW_TX_RING_SIZE];
    size_t n = ratfw_tx_pop(&fw, buf, sizeof buf), i;
    int count = 0;
    for (i = 0u; i + RATFW_CAN_RECORD_LEN <= n; i += RATFW_CAN_RECORD_LEN) {
        const uint8_t *r = &buf[i];
        uint32_t id = (uint32_t)r[0] | ((uint32_t)r[1] << 8);
        const uint8_t *d = &r[5];
        if (id == CAN_SERVO_0) {
            CHECK_EQ_INT(r[4], 8);
            memcpy(&out->hash, d, 4u);
            memcpy(&out->model.speed_rad_s, d + 4, 4u);
        } else if (id == CAN_SERVO_0 + 1u) {
            CHECK_EQ_INT(r[4], 7);
            memcpy(&out->model.joint_tau_s, d, 4u);
            out->model.latency_ticks = d[4];
            out->result = d[5];
            out->refused = d[6];
            ++count;
        }
    }
    return count;
}

static void test_over_can(void)
{
    ratfw_est_servo_model_t m = other_model(), bad;
    can_servo_t r;
    uint8_t get[RATFW_CAN_RECORD_LEN], which = 251u;
    CHECK_EQ_INT(ratfw_init_link(&fw, NULL, &ratfw_link_can), RATFW_RESULT_ACCEPTED);
    (void)can_replies(&r);
    /* no session: NO_HANDSHAKE */
    can_send_model(&m);
    CHECK_EQ_INT(can_replies(&r), 1);
    CHECK_EQ_INT(r.result, RAT_RESULT_NO_HANDSHAKE);
    CHECK_EQ_INT(ratfw_est_servo_model_hash_of(&fw), r.hash);
    /* a session for the CAN host (its one pseudo sender) */
    CHECK_EQ_INT(ratfw_hello(&fw, RATFW_PROTOCOL_VERSION), RATFW_RESULT_ACCEPTED);
    (void)can_replies(&r);
    can_send_model(&m);
    CHECK_EQ_INT(can_replies(&r), 1);
    CHECK_EQ_INT(r.result, RAT_RESULT_ACCEPTED);
    CHECK(models_equal(&r.model, &m));
    CHECK_EQ_INT(r.hash, ratfw_est_servo_model_hash(&m));
    CHECK_EQ_INT(ratfw_est_servo_model_hash_of(&fw), ratfw_est_servo_model_hash(&m));
    /* out of range: the reason bits */
    bad = m;
    bad.speed_rad_s = -3.0f;
    can_send_model(&bad);
    CHECK_EQ_INT(can_replies(&r), 1);
    CHECK_EQ_INT(r.result, RAT_RESULT_INVALID);
    CHECK_EQ_INT(r.refused, RATFW_EST_SERVO_BAD_SPEED);
    CHECK(models_equal(&r.model, &m));
    /* read back */
    can_rec(get, CAN_CALIB_GET_0, 1u, &which);
    CHECK_EQ_INT(ratfw_rx(&fw, get, sizeof get), 1);
    CHECK_EQ_INT(can_replies(&r), 1);
    CHECK_EQ_INT(r.result, RAT_RESULT_ACCEPTED);
    CHECK_EQ_INT(r.hash, ratfw_est_servo_model_hash(&m));
    CHECK(models_equal(&r.model, &m));
}

int main(void)
{
    RUN(test_default_checks_and_hash);
    RUN(test_set_keeps_the_attitude);
    RUN(test_upload_rules);
    RUN(test_over_mavlink);
    RUN(test_over_can);
    TEST_MAIN_END();
}
