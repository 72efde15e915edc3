/* test_foot_calib.c - the foot calibration: none by default (the port's contact bits, bitwise),
   thresholds make the contact bits of the readings, bounds and hash, refused while armed and
   from a host without a session, read back with RAT_CALIB_GET 253. */
#include "host_side.h"
#include "ratfw_test.h"

static ratfw_t fw; /* tests only: big struct off the stack */
static host_t host;

static const float k_none[4] = {NAN, NAN, NAN, NAN};

static ratfw_sensor_sample_t feet_sample(const float force[4], uint8_t port_contacts)
{
    ratfw_sensor_sample_t s;
    memset(&s, 0, sizeof s);
    s.quat[0] = 1.0f;
    s.acc[2] = 9.81f;
    memcpy(s.foot_force, force, sizeof s.foot_force);
    s.contacts = port_contacts;
    return s;
}

/* Initialise (observation "last": the cluster's contacts are its last tick's), set the
   thresholds (NULL: none), arm and run one cluster of this sample; its contact bits. */
static uint8_t cluster_contacts(const float *threshold, const ratfw_sensor_sample_t *s)
{
    ratfw_config_t c;
    ratfw_servo_out_t out;
    float a[8] = {0};
    uint32_t t;
    ratfw_config_default(&c);
    c.watchdog_ticks = 0u;
    c.obs_mode = (uint8_t)RATFW_OBS_LAST;
    CHECK_EQ_INT(ratfw_init(&fw, &c), RATFW_RESULT_ACCEPTED);
    if (threshold != NULL) {
        CHECK_EQ_INT(ratfw_set_foot_calibration(&fw, threshold), RATFW_RESULT_ACCEPTED);
    }
    CHECK_EQ_INT(ratfw_hello(&fw, RATFW_PROTOCOL_VERSION), RATFW_RESULT_ACCEPTED);
    CHECK_EQ_INT(ratfw_command(&fw, RATFW_CMD_ARM), RATFW_RESULT_ACCEPTED);
    if (threshold != NULL) { /* armed: refused, unchanged */
        CHECK_EQ_INT(ratfw_set_foot_calibration(&fw, k_none), RATFW_RESULT_DENIED);
        CHECK_EQ_INT(ratfw_foot_calibration_hash(&fw), ratfw_foot_cal_hash(threshold));
    }
    CHECK_EQ_INT(ratfw_set_action(&fw, 1u, a), RATFW_RESULT_ACCEPTED);
    for (t = 0u; t < 5u; ++t) {
        ratfw_step(&fw, s, &out);
    }
    CHECK_EQ_INT(ratfw_counters(&fw)->clusters, 1);
    return ratfw_last_cluster(&fw)->contacts;
}

static void test_default_is_the_port(void)
{
    const float force[4] = {10.0f, 0.0f, 10.0f, 0.0f};
    int port;
    /* every pattern of port bits passes, whatever the readings (and the bits above the feet
       are dropped, as before) */
    for (port = 0; port < 16; ++port) {
        ratfw_sensor_sample_t s = feet_sample(force, (uint8_t)(port | 0xF0));
        CHECK_EQ_INT(cluster_contacts(NULL, &s), port);
        CHECK_EQ_INT(cluster_contacts(k_none, &s), port); /* explicitly none: the same */
    }
    ratfw_init(&fw, NULL);
    CHECK_EQ_INT(ratfw_foot_calibration_hash(&fw), ratfw_foot_cal_hash(k_none));
    CHECK(isnan(ratfw_foot_calibration(&fw)[2]));
    CHECK(ratfw_capabilities(&fw) & RATFW_CAP_FOOT_CALIBRATION);
}

static void test_thresholds_make_the_contacts(void)
{
    const float th[4] = {5.0f, 5.0f, -0.2f, 0.3f};
    const float part[4] = {NAN, 5.0f, NAN, 5.0f};
    const float force[4] = {10.0f, 0.0f, -0.1f, 0.3f}; /* above, below, above, equal */
    ratfw_sensor_sample_t s = feet_sample(force, 0x0Au); /* the port says the opposite */
    CHECK_EQ_INT(cluster_contacts(th, &s), 0x05);
    /* feet without a threshold keep the port's bit: FL and RL from the port (0, 0), FR and
       RR from the readings (0 <= 5, 0.3 <= 5) */
    CHECK_EQ_INT(cluster_contacts(part, &s), 0x00);
    s.contacts = 0x05u;
    CHECK_EQ_INT(cluster_contacts(part, &s), 0x05);
}

static void test_valid_and_hash(void)
{
    float t[4] = {0.1f, 0.2f, 0.3f, 0.4f};
    float nan2[4];
    uint8_t b[16];
    uint32_t u = 0x7FC00000u, other_nan = 0x7FC00123u;
    int k;
    CHECK(ratfw_foot_cal_valid(t));
    CHECK(ratfw_foot_cal_valid(k_none));
    t[1] = RATFW_FOOT_THRESHOLD_MAX;
    CHECK(ratfw_foot_cal_valid(t));
    t[1] = -1001.0f;
    CHECK(!ratfw_foot_cal_valid(t));
    t[1] = INFINITY;
    CHECK(!ratfw_foot_cal_valid(t));
    /* the hash of none: FNV-1a of 4 x 0x7FC00000 LE, whatever the NaN's payload */
    for (k = 0; k < 4; ++k) {
        b[4 * k] = (uint8_t)u;
        b[4 * k + 1] = (uint8_t)(u >> 8);
        b[4 * k + 2] = (uint8_t)(u >> 16);
        b[4 * k + 3] = (uint8_t)(u >> 24);
        memcpy(&nan2[k], &other_nan, sizeof other_nan);
    }
    CHECK_EQ_INT(ratfw_foot_cal_hash(k_none), ratfw_fnv1a(RATFW_FNV1A_BASIS, b, 16u));
    CHECK_EQ_INT(ratfw_foot_cal_hash(nan2), ratfw_foot_cal_hash(k_none));
    t[1] = 0.2f;
    CHECK(ratfw_foot_cal_hash(t) != ratfw_foot_cal_hash(k_none));
    /* an invalid set changes nothing */
    ratfw_init(&fw, NULL);
    CHECK_EQ_INT(ratfw_set_foot_calibration(&fw, t), RATFW_RESULT_ACCEPTED);
    t[3] = NAN;
    t[0] = 2000.0f;
    CHECK_EQ_INT(ratfw_set_foot_calibration(&fw, t), RATFW_RESULT_INVALID);
    CHECK_FEQ(ratfw_foot_calibration(&fw)[0], 0.1f);
    CHECK_FEQ(ratfw_foot_calibration(&fw)[3], 0.4f);
}

static mavlink_rat_calib_feet_t last_calib_feet(void)
{
    mavlink_rat_calib_feet_t m;
    const mavlink_message_t *msg;
    memset(&m, 0xFF, sizeof m);
    host_drain(&host, &fw);
    msg = host_last(&host, MAVLINK_MSG_ID_RAT_CALIB_FEET);
    CHECK(msg != NULL);
    if (msg != NULL) {
        mavlink_msg_rat_calib_feet_decode(msg, &m);
    }
    host_clear(&host);
    return m;
}

static void test_over_the_link(void)
{
    const float th[4] = {0.5f, 0.6f, 0.7f, 0.8f};
    mavlink_rat_calib_feet_t m;
    uint32_t none = ratfw_foot_cal_hash(k_none);
    ratfw_init(&fw, NULL);
    host_init(&host);
    /* no session: refused with NO_HANDSHAKE, unchanged */
    mavlink_msg_rat_calib_feet_set_pack_status(HOST_IDS(&host), th);
    host_finish(&host, &fw);
    m = last_calib_feet();
    CHECK_EQ_INT(m.result, RAT_RESULT_NO_HANDSHAKE);
    CHECK_EQ_INT(m.foot_calibration_hash, none);
    CHECK_EQ_INT(ratfw_counters(&fw)->no_session, 1);
    /* another host while ours has the session: ignored (foreign) */
    host_hello(&host, &fw, RAT_PROTOCOL_VERSION, 7u);
    mavlink_msg_rat_calib_feet_set_pack_status(HOST_SYSID - 1u, HOST_COMPID, &host.tx_status,
                                               &host.tx_msg, th);
    host_finish(&host, &fw);
    host_drain(&host, &fw);
    CHECK_EQ_INT(host_count(&host, MAVLINK_MSG_ID_RAT_CALIB_FEET), 0);
    CHECK_EQ_INT(ratfw_foot_calibration_hash(&fw), none);
    CHECK(ratfw_counters(&fw)->rx_foreign >= 1u);
    host_clear(&host);
    /* the session's host: accepted, the answer carries the values and their hash */
    mavlink_msg_rat_calib_feet_set_pack_status(HOST_IDS(&host), th);
    host_finish(&host, &fw);
    m = last_calib_feet();
    CHECK_EQ_INT(m.result, RAT_RESULT_ACCEPTED);
    CHECK_EQ_INT(m.foot_calibration_hash, ratfw_foot_cal_hash(th));
    CHECK_FEQ(m.threshold[3], 0.8f);
    /* read back with RAT_CALIB_GET 253 (anyone may read) */
    mavlink_msg_rat_calib_get_pack_status(HOST_IDS(&host), 253u);
    host_finish(&host, &fw);
    m = last_calib_feet();
    CHECK_EQ_INT(m.result, RAT_RESULT_ACCEPTED);
    CHECK_EQ_INT(m.foot_calibration_hash, ratfw_foot_cal_hash(th));
    /* armed (after a configuration and with an action, as a host arms): DENIED, unchanged */
    host_config(&host, &fw, 30u, 5u, RAT_OBS_MODE_LAST, 0u, 0u, 0u);
    host_command(&host, &fw, RAT_CMD_ARM);
    host_heartbeat(&host, &fw);
    {
        const float a[8] = {0};
        host_action(&host, &fw, 1u, a);
    }
    mavlink_msg_rat_calib_feet_set_pack_status(HOST_IDS(&host), k_none);
    host_finish(&host, &fw);
    m = last_calib_feet();
    CHECK_EQ_INT(ratfw_state(&fw), RATFW_STATE_ARMED);
    CHECK_EQ_INT(m.result, RAT_RESULT_DENIED);
    CHECK_EQ_INT(m.foot_calibration_hash, ratfw_foot_cal_hash(th));
}

int main(void)
{
    RUN(test_default_is_the_port);
    RUN(test_thresholds_make_the_contacts);
    RUN(test_valid_and_hash);
    RUN(test_over_the_link);
    TEST_MAIN_END();
}
