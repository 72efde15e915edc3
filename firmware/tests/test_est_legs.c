/* test_est_legs.c - the estimator's leg table (issue 30 item 4): the generated default, its
   bounds and hash, a new table used without a velocity jump and kept across resets; uploaded
   row by row only while DISARMED and by the session's host, read back with its hash
   (RAT_CALIB_GET 252) over MAVLink and CAN; and the estimator running from power-up: on a
   robot its attitude filter has converged when it is armed (the gyro bias learnt while
   disarmed, the heading zeroed at the episode's start), on a simulator port it starts over
   at every episode (the twin's start pose is a jump). */
#include "host_side.h"
#include "ratfw_test.h"

static ratfw_t fw; /* tests only: big struct off the stack */
static host_t host;

static const float k_zero8[RATFW_N_SERVOS] = {0};

/* A table unlike the default: the default's coefficients scaled by `scale`, offset. */
static ratfw_est_legs_t scaled_legs(float scale)
{
    ratfw_est_legs_t t;
    uint32_t l, a, i;
    ratfw_est_legs_default(&t);
    for (l = 0u; l < RATFW_N_FEET; ++l) {
        for (a = 0u; a < 3u; ++a) {
            for (i = 0u; i < RATFW_EST_LEG_TERMS; ++i) {
                t.poly[l][a][i] = t.poly[l][a][i] * scale + 0.001f * (float)(i + 1u);
            }
        }
    }
    return t;
}

static int legs_equal(const ratfw_est_legs_t *a, const ratfw_est_legs_t *b)
{
    return memcmp(a->poly, b->poly, sizeof a->poly) == 0;
}

/* ---- the estimator's own API ------------------------------------------------------------- */

static void test_default_bounds_and_hash(void)
{
    ratfw_est_t e;
    ratfw_est_legs_t d, t, bad;
    uint32_t h0;
    ratfw_est_init(&e, 60.0f);
    ratfw_est_legs_default(&d);
    CHECK(legs_equal(&e.legs, &d));
    CHECK(ratfw_est_legs_valid(&d));
    h0 = ratfw_est_legs_hash(&d);
    CHECK_EQ_INT(ratfw_est_legs_hash(&e.legs), h0);
    /* the hash is FNV-1a over the 120 float32 little-endian in leg, axis, term order */
    {
        uint8_t b[sizeof d.poly];
        uint32_t k;
        for (k = 0u; k < RATFW_N_FEET * 3u * RATFW_EST_LEG_TERMS; ++k) {
            uint32_t u;
            memcpy(&u, &(&d.poly[0][0][0])[k], sizeof u);
            b[4u * k] = (uint8_t)u;
            b[4u * k + 1u] = (uint8_t)(u >> 8);
            b[4u * k + 2u] = (uint8_t)(u >> 16);
            b[4u * k + 3u] = (uint8_t)(u >> 24);
        }
        CHECK_EQ_INT(ratfw_fnv1a(RATFW_FNV1A_BASIS, b, (uint32_t)sizeof b), h0);
    }
    t = scaled_legs(1.1f);
    CHECK(ratfw_est_legs_hash(&t) != h0);
    /* out of bounds: NaN, inf, |c| > RATFW_EST_LEG_COEF_MAX; each refused, table unchanged */
    bad = t;
    bad.poly[2][1][4] = NAN;
    CHECK(!ratfw_est_legs_valid(&bad));
    CHECK_EQ_INT(ratfw_est_set_legs(&e, &bad), -1);
    bad.poly[2][1][4] = INFINITY;
    CHECK_EQ_INT(ratfw_est_set_legs(&e, &bad), -1);
    bad.poly[2][1][4] = -1.001f * RATFW_EST_LEG_COEF_MAX;
    CHECK_EQ_INT(ratfw_est_set_legs(&e, &bad), -1);
    CHECK_EQ_INT(ratfw_est_set_legs(&e, NULL), -1);
    CHECK_EQ_INT(ratfw_est_legs_hash(&e.legs), h0);
    bad.poly[2][1][4] = RATFW_EST_LEG_COEF_MAX; /* the bound itself is taken */
    CHECK_EQ_INT(ratfw_est_set_legs(&e, &bad), 0);
    /* a row: past the last refused, one row changes only its coefficients */
    ratfw_est_init(&e, 60.0f);
    CHECK_EQ_INT(ratfw_est_set_leg_row(&e, RATFW_EST_LEG_ROWS, t.poly[0][0]), -1);
    {
        float bad_row[RATFW_EST_LEG_TERMS];
        memcpy(bad_row, t.poly[1][2], sizeof bad_row);
        bad_row[9] = -2.0f; /* past RATFW_EST_LEG_COEF_MAX: the row refused, nothing changed */
        CHECK_EQ_INT(ratfw_est_set_leg_row(&e, 5u, bad_row), -1);
        bad_row[9] = NAN;
        CHECK_EQ_INT(ratfw_est_set_leg_row(&e, 5u, bad_row), -1);
        CHECK(legs_equal(&e.legs, &d));
    }
    CHECK_EQ_INT(ratfw_est_set_leg_row(&e, 7u, t.poly[2][1]), 0);
    memcpy(d.poly[2][1], t.poly[2][1], sizeof d.poly[2][1]);
    CHECK(legs_equal(&e.legs, &d));
    /* kept by reset and rearm (like the servo model) */
    ratfw_est_reset(&e);
    ratfw_est_rearm(&e);
    CHECK(legs_equal(&e.legs, &d));
}

/* Standing still with the legs moving: the foot velocities follow the table, and a table
   changed mid-run is no velocity of its own (the last tips are recomputed). */
static void test_the_table_is_used_without_a_jump(void)
{
    ratfw_est_t a, b;
    ratfw_est_out_t oa, ob;
    ratfw_est_legs_t t = scaled_legs(1.5f);
    const float acc[3] = {0.0f, 0.0f, 9.81f}, gyro[3] = {0.0f, 0.0f, 0.0f};
    float angle[RATFW_N_SERVOS];
    int k;
    uint32_t i;
    ratfw_est_init(&a, 60.0f);
    ratfw_est_init(&b, 60.0f);
    for (k = 0; k < 60; ++k) { /* still: both at rest */
        ratfw_est_step(&a, acc, gyro, 0x0Fu, k_zero8, &oa);
        ratfw_est_step(&b, acc, gyro, 0x0Fu, k_zero8, &ob);
    }
    CHECK_EQ_INT(ratfw_est_set_legs(&b, &t), 0);
    ratfw_est_step(&a, acc, gyro, 0x0Fu, k_zero8, &oa);
    ratfw_est_step(&b, acc, gyro, 0x0Fu, k_zero8, &ob);
    for (i = 0u; i < 3u; ++i) { /* no jump: the change of table moved no foot */
        CHECK(fabsf(ob.vel[i]) < 1e-4f);
        CHECK_NEAR(ob.vel[i], oa.vel[i], 1e-6);
    }
    /* the legs move while all four stand: the odometry differs with the table */
    for (k = 0; k < 20; ++k) {
        for (i = 0u; i < RATFW_N_SERVOS; ++i) {
            angle[i] = 0.3f * sinf(0.3f * (float)k + (float)i);
        }
        ratfw_est_step(&a, acc, gyro, 0x0Fu, angle, &oa);
        ratfw_est_step(&b, acc, gyro, 0x0Fu, angle, &ob);
    }
    CHECK(fabsf(oa.vel[0] - ob.vel[0]) + fabsf(oa.vel[1] - ob.vel[1]) +
              fabsf(oa.vel[2] - ob.vel[2]) > 1e-3f);
}

/* rearm: tilt and biases kept, heading zeroed, velocity restarted; a reset starts over. */
static void test_rearm_keeps_the_attitude(void)
{
    ratfw_est_t e;
    ratfw_est_out_t o;
    const float tilt = 0.2f; /* rad about x */
    const float acc[3] = {0.0f, 9.81f * sinf(tilt), 9.81f * cosf(tilt)};
    const float yawing[3] = {0.0f, 0.3f * sinf(tilt), 0.3f * cosf(tilt)}; /* about world z */
    const float biased[3] = {0.01f, -0.02f, 0.015f};
    float gb[3], ab[3], yaw;
    int k;
    ratfw_est_init(&e, 60.0f);
    for (k = 0; k < 60 * 60; ++k) { /* a minute standing: the gyro bias is learnt */
        ratfw_est_step(&e, acc, biased, 0x0Fu, k_zero8, &o);
    }
    for (k = 0; k < 60; ++k) { /* turned about the vertical for a second: a heading */
        const float g[3] = {yawing[0] + biased[0], yawing[1] + biased[1], yawing[2] + biased[2]};
        ratfw_est_step(&e, acc, g, 0x00u, k_zero8, &o);
    }
    ratfw_est_biases(&e, ab, gb);
    CHECK_NEAR(gb[0], biased[0], 2e-3); /* (about the gravity axis it is not observable) */
    yaw = 2.0f * atan2f(o.quat[3], o.quat[0]);
    CHECK(fabsf(yaw) > 0.2f);
    ratfw_est_rearm(&e);
    ratfw_est_step(&e, acc, biased, 0x0Fu, k_zero8, &o);
    CHECK(fabsf(o.quat[3]) < 2e-3f);                          /* the heading is gone */
    CHECK_NEAR(2.0f * asinf(o.quat[1]), tilt, 5e-3);          /* the tilt is kept */
    CHECK_NEAR(o.gyro[0], 0.0f, 2e-3);                        /* and the gyro bias */
    CHECK(fabsf(o.vel[0]) + fabsf(o.vel[1]) + fabsf(o.vel[2]) < 0.05f); /* restarted */
    /* a reset forgets the bias: the next ticks see it whole */
    ratfw_est_reset(&e);
    ratfw_est_step(&e, acc, biased, 0x0Fu, k_zero8, &o);
    CHECK_NEAR(o.gyro[1], biased[1], 1e-6);
}

/* ---- the firmware: from power-up, and the upload ------------------------------------------ */

static ratfw_sensor_sample_t still_sample(const float gyro[3])
{
    ratfw_sensor_sample_t s;
    memset(&s, 0, sizeof s);
    s.quat[0] = 1.0f;
    s.acc[2] = 9.81f;
    memcpy(s.gyro, gyro, sizeof s.gyro);
    s.contacts = 0x0Fu;
    return s;
}

/* Power up, stand disarmed for `disarmed` ticks with a biased gyro, arm and run one cluster
   in the estimated mode: its (bias-corrected) gyro. */
static float first_cluster_gyro_y(uint32_t port_caps, uint32_t disarmed)
{
    const float biased[3] = {0.0f, 0.03f, 0.0f};
    ratfw_sensor_sample_t s = still_sample(biased);
    ratfw_config_t c;
    ratfw_servo_out_t out;
    uint32_t t;
    ratfw_config_default(&c);
    c.watchdog_ticks = 0u;
    c.obs_mode = (uint8_t)RATFW_OBS_ESTIMATED;
    c.port_caps = port_caps;
    CHECK_EQ_INT(ratfw_init(&fw, &c), RATFW_RESULT_ACCEPTED);
    for (t = 0u; t < disarmed; ++t) {
        CHECK_EQ_INT(ratfw_step(&fw, &s, &out), RATFW_STEP_IDLE);
    }
    CHECK_EQ_INT(ratfw_hello(&fw, RATFW_PROTOCOL_VERSION), RATFW_RESULT_ACCEPTED);
    CHECK_EQ_INT(ratfw_command(&fw, RATFW_CMD_ARM), RATFW_RESULT_ACCEPTED);
    CHECK_EQ_INT(ratfw_set_action(&fw, 1u, k_zero8), RATFW_RESULT_ACCEPTED);
    for (t = 0u; t < 5u; ++t) {
        ratfw_step(&fw, &s, &out);
    }
    CHECK_EQ_INT(ratfw_counters(&fw)->clusters, 1);
    return ratfw_last_cluster(&fw)->gyro[1];
}

static void test_runs_from_power_up(void)
{
    /* a robot that stood a minute disarmed: the bias is learnt, the cluster's gyro ~0 */
    CHECK(fabsf(first_cluster_gyro_y(0u, 3600u)) < 2e-3f);
    /* armed right after power-up: the bias not yet (the whole 0.03 in the first ticks) */
    CHECK(first_cluster_gyro_y(0u, 0u) > 0.025f);
    /* a simulator port (RAT_CAP_SITL): the estimator starts over at the episode, as
       SimRobot's at its reset, whatever ran before */
    CHECK_NEAR(first_cluster_gyro_y((uint32_t)RATFW_CAP_SITL, 3600u),
               first_cluster_gyro_y((uint32_t)RATFW_CAP_SITL, 0u), 0.0);
    CHECK(first_cluster_gyro_y((uint32_t)RATFW_CAP_SITL, 3600u) > 0.025f);
}

static void test_upload_rules(void)
{
    ratfw_est_legs_t t = scaled_legs(0.9f), d;
    ratfw_config_t c;
    uint32_t h0, r;
    float nan_row[RATFW_EST_LEG_TERMS];
    ratfw_config_default(&c);
    c.watchdog_ticks = 0u;
    CHECK_EQ_INT(ratfw_init(&fw, &c), RATFW_RESULT_ACCEPTED);
    CHECK(ratfw_capabilities(&fw) & RATFW_CAP_EST_LEGS);
    ratfw_est_legs_default(&d);
    CHECK(legs_equal(ratfw_est_legs(&fw), &d));
    h0 = ratfw_est_legs_hash_of(&fw);
    CHECK_EQ_INT(h0, ratfw_est_legs_hash(&d));
    memcpy(nan_row, t.poly[0][0], sizeof nan_row);
    nan_row[3] = NAN;
    CHECK_EQ_INT(ratfw_set_est_leg_row(&fw, 0u, nan_row), RATFW_RESULT_INVALID);
    CHECK_EQ_INT(ratfw_set_est_leg_row(&fw, RATFW_EST_LEG_ROWS, t.poly[0][0]),
                 RATFW_RESULT_INVALID);
    CHECK_EQ_INT(ratfw_set_est_leg_row(&fw, 0u, NULL), RATFW_RESULT_INVALID);
    CHECK_EQ_INT(ratfw_est_legs_hash_of(&fw), h0);
    for (r = 0u; r < RATFW_EST_LEG_ROWS; ++r) {
        CHECK_EQ_INT(ratfw_set_est_leg_row(&fw, (uint8_t)r, t.poly[r / 3u][r % 3u]),
                     RATFW_RESULT_ACCEPTED);
    }
    CHECK_EQ_INT(ratfw_est_legs_hash_of(&fw), ratfw_est_legs_hash(&t));
    /* kept by a session's end and a new one */
    CHECK_EQ_INT(ratfw_hello(&fw, RATFW_PROTOCOL_VERSION), RATFW_RESULT_ACCEPTED);
    ratfw_session_end(&fw);
    CHECK_EQ_INT(ratfw_hello(&fw, RATFW_PROTOCOL_VERSION), RATFW_RESULT_ACCEPTED);
    CHECK_EQ_INT(ratfw_est_legs_hash_of(&fw), ratfw_est_legs_hash(&t));
    /* armed: denied, unchanged (row and whole table) */
    CHECK_EQ_INT(ratfw_command(&fw, RATFW_CMD_ARM), RATFW_RESULT_ACCEPTED);
    CHECK_EQ_INT(ratfw_set_est_leg_row(&fw, 0u, d.poly[0][0]), RATFW_RESULT_DENIED);
    CHECK_EQ_INT(ratfw_set_est_legs(&fw, &d), RATFW_RESULT_DENIED);
    CHECK_EQ_INT(ratfw_set_est_legs_default(&fw), RATFW_RESULT_DENIED);
    CHECK_EQ_INT(ratfw_est_legs_hash_of(&fw), ratfw_est_legs_hash(&t));
    CHECK_EQ_INT(ratfw_command(&fw, RATFW_CMD_DISARM), RATFW_RESULT_ACCEPTED);
    CHECK_EQ_INT(ratfw_set_est_legs_default(&fw), RATFW_RESULT_ACCEPTED);
    CHECK_EQ_INT(ratfw_est_legs_hash_of(&fw), h0);
    CHECK_EQ_INT(ratfw_set_est_legs(&fw, &t), RATFW_RESULT_ACCEPTED);
    CHECK_EQ_INT(ratfw_set_est_legs(&fw, &d), RATFW_RESULT_ACCEPTED);
    CHECK_EQ_INT(ratfw_est_legs_hash_of(&fw), h0);
}

/* ---- over MAVLink ----------------------------------------------------------------------- */

/* The RAT_EST_LEGS frames since the last clear, by row (n: how many). */
static int legs_replies(mavlink_rat_est_legs_t out[RATFW_EST_LEG_ROWS + 1u])
{
    int i, n = 0;
    host_drain(&host, &fw);
    for (i = 0; i < host.n_msgs; ++i) {
        if (host.msgs[i].msgid == MAVLINK_MSG_ID_RAT_EST_LEGS && n <= (int)RATFW_EST_LEG_ROWS) {
            mavlink_msg_rat_est_legs_decode(&host.msgs[i], &out[n++]);
        }
    }
    host_clear(&host);
    return n;
}

static void test_over_mavlink(void)
{
    ratfw_est_legs_t t = scaled_legs(1.2f);
    mavlink_rat_est_legs_t m[RATFW_EST_LEG_ROWS + 1u];
    const uint32_t h0 = (ratfw_init(&fw, NULL), ratfw_est_legs_hash_of(&fw));
    uint32_t r;
    int i;
    host_init(&host);
    /* no session: NO_HANDSHAKE, unchanged */
    mavlink_msg_rat_est_legs_set_pack_status(HOST_IDS(&host), t.poly[0][0], 0u);
    host_finish(&host, &fw);
    CHECK_EQ_INT(legs_replies(m), 1);
    CHECK_EQ_INT(m[0].result, RAT_RESULT_NO_HANDSHAKE);
    CHECK_EQ_INT(m[0].leg_table_hash, h0);
    CHECK_EQ_INT(ratfw_counters(&fw)->no_session, 1);
    /* another host while ours has the session: ignored */
    host_hello(&host, &fw, RAT_PROTOCOL_VERSION, 9u);
    mavlink_msg_rat_est_legs_set_pack_status(HOST_SYSID - 1u, HOST_COMPID, &host.tx_status,
                                             &host.tx_msg, t.poly[0][0], 0u);
    host_finish(&host, &fw);
    host_drain(&host, &fw);
    CHECK_EQ_INT(host_count(&host, MAVLINK_MSG_ID_RAT_EST_LEGS), 0);
    CHECK(ratfw_counters(&fw)->rx_foreign >= 1u);
    host_clear(&host);
    CHECK_EQ_INT(ratfw_est_legs_hash_of(&fw), h0);
    /* the session's host, row by row: each answer carries the row and the table's hash */
    for (r = 0u; r < RATFW_EST_LEG_ROWS; ++r) {
        mavlink_msg_rat_est_legs_set_pack_status(HOST_IDS(&host), t.poly[r / 3u][r % 3u],
                                                 (uint8_t)r);
        host_finish(&host, &fw);
        CHECK_EQ_INT(legs_replies(m), 1);
        CHECK_EQ_INT(m[0].result, RAT_RESULT_ACCEPTED);
        CHECK_EQ_INT(m[0].row, r);
        CHECK_EQ_INT(m[0].leg_table_hash, ratfw_est_legs_hash_of(&fw));
        CHECK(memcmp(m[0].coef, t.poly[r / 3u][r % 3u], sizeof m[0].coef) == 0);
    }
    CHECK_EQ_INT(ratfw_est_legs_hash_of(&fw), ratfw_est_legs_hash(&t));
    /* a bad row: INVALID, its (all zero) coefficients, the table unchanged */
    mavlink_msg_rat_est_legs_set_pack_status(HOST_IDS(&host), t.poly[0][0], 12u);
    host_finish(&host, &fw);
    host_drain(&host, &fw);
    CHECK(host_last(&host, MAVLINK_MSG_ID_RAT_EST_LEGS) != NULL);
    if (host_last(&host, MAVLINK_MSG_ID_RAT_EST_LEGS) != NULL) {
        mavlink_msg_rat_est_legs_decode(host_last(&host, MAVLINK_MSG_ID_RAT_EST_LEGS), &m[0]);
    }
    host_clear(&host);
    CHECK_EQ_INT(m[0].result, RAT_RESULT_INVALID);
    CHECK_EQ_INT(m[0].row, 12);
    CHECK_EQ_INT(m[0].coef[0], 0);
    CHECK_EQ_INT(m[0].leg_table_hash, ratfw_est_legs_hash(&t));
    /* read back whole: RAT_CALIB_GET 252, twelve rows in order, one hash */
    mavlink_msg_rat_calib_get_pack_status(HOST_IDS(&host), 252u);
    host_finish(&host, &fw);
    CHECK_EQ_INT(legs_replies(m), (int)RATFW_EST_LEG_ROWS);
    for (i = 0; i < (int)RATFW_EST_LEG_ROWS; ++i) {
        CHECK_EQ_INT(m[i].row, i);
        CHECK_EQ_INT(m[i].result, RAT_RESULT_ACCEPTED);
        CHECK_EQ_INT(m[i].leg_table_hash, ratfw_est_legs_hash(&t));
        CHECK(memcmp(m[i].coef, t.poly[i / 3][i % 3], sizeof m[i].coef) == 0);
    }
    /* armed: DENIED, unchanged */
    host_config(&host, &fw, 30u, 5u, RAT_OBS_MODE_ESTIMATED, 0u, 0u, 0u);
    host_command(&host, &fw, RAT_CMD_ARM);
    host_heartbeat(&host, &fw);
    host_action(&host, &fw, 1u, k_zero8);
    host_clear(&host);
    mavlink_msg_rat_est_legs_set_pack_status(HOST_IDS(&host), t.poly[1][1], 0u);
    host_finish(&host, &fw);
    CHECK_EQ_INT(ratfw_state(&fw), RATFW_STATE_ARMED);
    CHECK_EQ_INT(legs_replies(m), 1);
    CHECK_EQ_INT(m[0].result, RAT_RESULT_DENIED);
    CHECK_EQ_INT(m[0].leg_table_hash, ratfw_est_legs_hash(&t));
}

/* ---- over CAN (frame records of firmware/protocol/rat_hil.dbc) ---------------------------- */

#define CAN_CALIB_GET_0 266u    /* RAT_CALIB_GET_0 */
#define CAN_LEGS_SET_0 284u     /* RAT_EST_LEGS_SET_0 .. _5 */
#define CAN_LEGS_0 596u         /* RAT_EST_LEGS_0 .. _5 */

static void can_rec(uint8_t *r, uint32_t id, uint8_t dlc, const uint8_t *data)
{
    memset(r, 0, RATFW_CAN_RECORD_LEN);
    r[0] = (uint8_t)id;
    r[1] = (uint8_t)(id >> 8);
    r[4] = dlc;
    memcpy(&r[5], data, dlc);
}

static void can_send_row(uint8_t row, const float coef[RATFW_EST_LEG_TERMS])
{
    uint8_t recs[6u * RATFW_CAN_RECORD_LEN];
    uint32_t k;
    for (k = 0u; k < 5u; ++k) {
        uint8_t d[8];
        memcpy(d, &coef[2u * k], 8u); /* float32 little-endian (the host's byte order) */
        can_rec(&recs[k * RATFW_CAN_RECORD_LEN], CAN_LEGS_SET_0 + k, 8u, d);
    }
    can_rec(&recs[5u * RATFW_CAN_RECORD_LEN], CAN_LEGS_SET_0 + 5u, 1u, &row);
    CHECK_EQ_INT(ratfw_rx(&fw, recs, sizeof recs), 1);
}

typedef struct {
    uint32_t hash;
    float coef[RATFW_EST_LEG_TERMS];
    uint8_t row, result;
} can_legs_t;

/* The RAT_EST_LEGS messages the firmware sent (their six records each). */
static int can_replies(can_legs_t out[RATFW_EST_LEG_ROWS])
{
    static uint8_t buf[RATFW_TX_RING_SIZE];
    size_t n = ratfw_tx_pop(&fw, buf, sizeof buf), i;
    int count = 0;
    for (i = 0u; i + RATFW_CAN_RECORD_LEN <= n; i += RATFW_CAN_RECORD_LEN) {
        const uint8_t *r = &buf[i];
        uint32_t id = (uint32_t)r[0] | ((uint32_t)r[1] << 8);
        const uint8_t *d = &r[5];
        can_legs_t *m = &out[count < (int)RATFW_EST_LEG_ROWS ? count : 0];
        if (id < CAN_LEGS_0 || id > CAN_LEGS_0 + 5u) {
            continue;
        }
        if (id == CAN_LEGS_0) {
            memcpy(&m->hash, d, 4u);
            memcpy(&m->coef[0], d + 4, 4u);
        } else if (id < CAN_LEGS_0 + 5u) {
            memcpy(&m->coef[2u * (id - CAN_LEGS_0) - 1u], d, 8u);
        } else {
            memcpy(&m->coef[9], d, 4u);
            m->row = d[4];
            m->result = d[5];
            CHECK_EQ_INT(r[4], 6);
            ++count;
        }
    }
    return count;
}

static void test_over_can(void)
{
    ratfw_est_legs_t t = scaled_legs(0.8f);
    can_legs_t m[RATFW_EST_LEG_ROWS];
    uint8_t get[RATFW_CAN_RECORD_LEN], which = 252u;
    uint32_t r;
    int i;
    CHECK_EQ_INT(ratfw_init_link(&fw, NULL, &ratfw_link_can), RATFW_RESULT_ACCEPTED);
    (void)can_replies(m);
    /* no session: NO_HANDSHAKE */
    can_send_row(0u, t.poly[0][0]);
    CHECK_EQ_INT(can_replies(m), 1);
    CHECK_EQ_INT(m[0].result, RAT_RESULT_NO_HANDSHAKE);
    CHECK_EQ_INT(ratfw_est_legs_hash_of(&fw), m[0].hash);
    /* a session for the CAN host (its one pseudo sender): row by row */
    CHECK_EQ_INT(ratfw_hello(&fw, RATFW_PROTOCOL_VERSION), RATFW_RESULT_ACCEPTED);
    (void)can_replies(m);
    for (r = 0u; r < RATFW_EST_LEG_ROWS; ++r) {
        can_send_row((uint8_t)r, t.poly[r / 3u][r % 3u]);
        CHECK_EQ_INT(can_replies(m), 1);
        CHECK_EQ_INT(m[0].result, RAT_RESULT_ACCEPTED);
        CHECK_EQ_INT(m[0].row, r);
        CHECK(memcmp(m[0].coef, t.poly[r / 3u][r % 3u], sizeof m[0].coef) == 0);
    }
    CHECK_EQ_INT(ratfw_est_legs_hash_of(&fw), ratfw_est_legs_hash(&t));
    CHECK_EQ_INT(m[0].hash, ratfw_est_legs_hash(&t));
    /* read back: twelve messages, one hash */
    can_rec(get, CAN_CALIB_GET_0, 1u, &which);
    CHECK_EQ_INT(ratfw_rx(&fw, get, sizeof get), 1);
    CHECK_EQ_INT(can_replies(m), (int)RATFW_EST_LEG_ROWS);
    for (i = 0; i < (int)RATFW_EST_LEG_ROWS; ++i) {
        CHECK_EQ_INT(m[i].row, i);
        CHECK_EQ_INT(m[i].hash, ratfw_est_legs_hash(&t));
        CHECK(memcmp(m[i].coef, t.poly[i / 3][i % 3], sizeof m[i].coef) == 0);
    }
}

int main(void)
{
    RUN(test_default_bounds_and_hash);
    RUN(test_the_table_is_used_without_a_jump);
    RUN(test_rearm_keeps_the_attitude);
    RUN(test_runs_from_power_up);
    RUN(test_upload_rules);
    RUN(test_over_mavlink);
    RUN(test_over_can);
    TEST_MAIN_END();
}
