/* test_nolink.c - the core builds and runs without any transport (linked against
 * ratfw_core_nolink: no ratfw_link_*.c; ratfw_init.c, the core with the MAVLink table, is
 * not pulled in since the test never calls ratfw_init). A recording ops table
 * stands in for the link: it is what a port's own transport would be, and it shows which
 * logical messages the core emits and that received bytes and frame ages reach the link. */
#include "ratfw_link_api.h"
#include "ratfw_test.h"

typedef struct {
    int init, set_key, rx, on_frame;
    int heartbeat, info, ack, config, cluster, telemetry, hil, text, status, calib, calib_imu;
    int calib_feet;
    int auto_action;
    int est_legs;
    int est_servo;
    size_t rx_bytes;
    uint64_t key_freshness;
    ratfw_msg_ack_t last_ack;
    ratfw_msg_info_t last_info;
    ratfw_cluster_state_t last_cluster;
    ratfw_msg_status_t last_status;
    char last_text[64];
} rec_t;

static rec_t g_rec;

static void r_init(ratfw_t *fw)
{
    (void)fw;
    g_rec.init++;
}
static void r_set_key(ratfw_t *fw, uint64_t f)
{
    (void)fw;
    g_rec.set_key++;
    g_rec.key_freshness = f;
}
static uint64_t r_freshness(const ratfw_t *fw)
{
    (void)fw;
    return g_rec.key_freshness;
}
static size_t r_rx(ratfw_t *fw, const uint8_t *b, size_t n)
{
    (void)fw;
    (void)b;
    g_rec.rx++;
    g_rec.rx_bytes += n;
    return 0u;
}
static size_t r_on_frame(ratfw_t *fw)
{
    (void)fw;
    g_rec.on_frame++;
    return 0u;
}
static void r_heartbeat(ratfw_t *fw, const ratfw_msg_heartbeat_t *m)
{
    (void)fw;
    (void)m;
    g_rec.heartbeat++;
}
static void r_info(ratfw_t *fw, const ratfw_msg_info_t *m)
{
    (void)fw;
    g_rec.info++;
    g_rec.last_info = *m;
}
static void r_ack(ratfw_t *fw, const ratfw_msg_ack_t *m)
{
    (void)fw;
    g_rec.ack++;
    g_rec.last_ack = *m;
}
static void r_config(ratfw_t *fw, const ratfw_config_t *c)
{
    (void)fw;
    (void)c;
    g_rec.config++;
}
static void r_cluster(ratfw_t *fw, const ratfw_cluster_state_t *cs)
{
    (void)fw;
    g_rec.cluster++;
    g_rec.last_cluster = *cs;
}
static void r_telemetry(ratfw_t *fw, const ratfw_sensor_sample_t *s, const ratfw_servo_out_t *o)
{
    (void)fw;
    (void)s;
    (void)o;
    g_rec.telemetry++;
}
static void r_hil(ratfw_t *fw, const ratfw_servo_out_t *o, uint32_t t)
{
    (void)fw;
    (void)o;
    (void)t;
    g_rec.hil++;
}
static void r_text(ratfw_t *fw, uint32_t tick, uint8_t sev, const char *text)
{
    size_t i;
    (void)fw;
    (void)tick;
    (void)sev;
    g_rec.text++;
    for (i = 0u; i + 1u < sizeof g_rec.last_text && text[i] != '\0'; ++i) {
        g_rec.last_text[i] = text[i];
    }
    g_rec.last_text[i] = '\0';
}
static void r_status(ratfw_t *fw, const ratfw_msg_status_t *m)
{
    (void)fw;
    g_rec.status++;
    g_rec.last_status = *m;
}
static void r_calib(ratfw_t *fw, const ratfw_msg_calib_t *m)
{
    (void)fw;
    (void)m;
    g_rec.calib++;
}
static void r_calib_imu(ratfw_t *fw, const ratfw_msg_calib_imu_t *m)
{
    (void)fw;
    (void)m;
    g_rec.calib_imu++;
}
static void r_calib_feet(ratfw_t *fw, const ratfw_msg_calib_feet_t *m)
{
    (void)fw;
    (void)m;
    g_rec.calib_feet++;
}
static void r_auto(ratfw_t *fw, const ratfw_msg_auto_action_t *m)
{
    (void)fw;
    (void)m;
    g_rec.auto_action++;
}
static void r_est_legs(ratfw_t *fw, const ratfw_msg_est_legs_t *m)
{
    (void)fw;
    (void)m;
    g_rec.est_legs++;
}
static void r_est_servo(ratfw_t *fw, const ratfw_msg_est_servo_t *m)
{
    (void)fw;
    (void)m;
    g_rec.est_servo++;
}

static const ratfw_link_ops_t k_recording = {
    r_init,      r_set_key, r_freshness, r_rx,   r_on_frame, r_heartbeat,
    r_info,      r_ack,     r_config,    r_cluster, r_telemetry, r_hil,
    r_text,      r_status,  r_calib,     r_calib_imu, r_calib_feet, r_auto,
    r_est_legs,  r_est_servo,
};

static ratfw_sensor_sample_t standing(void)
{
    ratfw_sensor_sample_t s;
    memset(&s, 0, sizeof s);
    s.quat[0] = 1.0f;
    s.vel[0] = 0.25f;
    s.contacts = 0x0Fu;
    return s;
}

static void test_init_needs_a_link(void)
{
    static ratfw_t fw;
    CHECK_EQ_INT(ratfw_init_link(&fw, NULL, NULL), RATFW_RESULT_INVALID);
    memset(&g_rec, 0, sizeof g_rec);
    CHECK_EQ_INT(ratfw_init_link(&fw, NULL, &k_recording), RATFW_RESULT_ACCEPTED);
    CHECK_EQ_INT(g_rec.init, 1);
}

static void test_tick_with_a_recording_link(void)
{
    static ratfw_t fw;
    ratfw_servo_out_t out;
    ratfw_sensor_sample_t s = standing();
    const float action[RATFW_N_SERVOS] = {0.1f, 0.0f, 0.0f, 0.0f, 0.0f, 0.0f, 0.0f, 0.0f};
    const uint8_t bytes[5] = {1u, 2u, 3u, 4u, 5u};
    uint8_t key[RATFW_KEY_LEN];
    uint64_t ts = 0u;
    int i;
    memset(&g_rec, 0, sizeof g_rec);
    CHECK_EQ_INT(ratfw_init_link(&fw, NULL, &k_recording), RATFW_RESULT_ACCEPTED);
    /* the first frame: heartbeat and status; every wall-clock frame ages the link */
    CHECK_EQ_INT(ratfw_step(&fw, &s, &out), RATFW_STEP_IDLE);
    CHECK_EQ_INT(g_rec.heartbeat, 1);
    CHECK_EQ_INT(g_rec.status, 1);
    CHECK_EQ_INT(g_rec.on_frame, 1);
    CHECK_EQ_INT(g_rec.last_status.state, RATFW_STATE_DISARMED);
    /* received bytes go to the link */
    CHECK_EQ_INT(ratfw_rx(&fw, bytes, sizeof bytes), 0);
    CHECK_EQ_INT(g_rec.rx, 1);
    CHECK_EQ_INT(g_rec.rx_bytes, 5);
    /* a session and a cluster through the direct calls: the cluster state reaches the link */
    CHECK_EQ_INT(ratfw_hello(&fw, (uint16_t)RATFW_PROTOCOL_VERSION), RATFW_RESULT_ACCEPTED);
    CHECK_EQ_INT(ratfw_command(&fw, RATFW_CMD_ARM), RATFW_RESULT_ACCEPTED);
    CHECK(strcmp(g_rec.last_text, "armed") == 0);
    CHECK_EQ_INT(ratfw_set_action(&fw, 7u, action), RATFW_RESULT_ACCEPTED);
    for (i = 0; i < (int)RATFW_N_STEP_DEFAULT; ++i) {
        int r = ratfw_step(&fw, &s, &out);
        CHECK_EQ_INT(r, i + 1 == (int)RATFW_N_STEP_DEFAULT ? RATFW_STEP_CLUSTER_DONE
                                                          : RATFW_STEP_TICK);
    }
    CHECK_EQ_INT(g_rec.cluster, 1);
    CHECK_EQ_INT(g_rec.last_cluster.cluster_id, 7);
    CHECK_EQ_INT(g_rec.last_cluster.n_ticks, RATFW_N_STEP_DEFAULT);
    CHECK_FEQ(g_rec.last_cluster.vel[0], 0.25f);
    CHECK_EQ_INT(g_rec.telemetry, 0); /* telemetry off by default */
    /* the admission rules are the core's: a session message without a session is refused
       and answered with NO_HANDSHAKE through the link */
    {
        ratfw_sender_t from;
        memset(&from, 0, sizeof from);
        from.authentic = 1u;
        ratfw_session_end(&fw);
        CHECK_EQ_INT(ratfw_core_admit(&fw, RATFW_MSG_COMMAND, (uint8_t)RATFW_CMD_ARM,
                                      RATFW_AUTH_OK, &from),
                     RATFW_ADMIT_REFUSED);
        CHECK_EQ_INT(g_rec.last_ack.result, RATFW_RESULT_NO_HANDSHAKE);
        CHECK_EQ_INT(ratfw_counters(&fw)->no_session, 1);
        /* a stop from anyone acts */
        CHECK_EQ_INT(ratfw_core_admit(&fw, RATFW_MSG_COMMAND, (uint8_t)RATFW_CMD_DISARM,
                                      RATFW_AUTH_UNSIGNED, &from),
                     RATFW_ADMIT_OTHER);
        CHECK_EQ_INT(ratfw_counters(&fw)->unsigned_stops, 1);
    }
    /* the key is the core's; the freshness the link's */
    memset(key, 0x5A, sizeof key);
    ratfw_set_signing_key(&fw, key, 1234u);
    CHECK_EQ_INT(g_rec.set_key, 1);
    CHECK_EQ_INT(g_rec.key_freshness, 1234);
    CHECK(ratfw_paired(&fw));
    CHECK_EQ_INT(ratfw_signing_timestamp(&fw), 1234);
    CHECK(ratfw_flags(&fw) & RATFW_FLAG_PAIRED);
    CHECK_EQ_INT(ratfw_take_signing_key(&fw, key, &ts), 0); /* set by the port, not the link */
    /* switching the link hands the key on with the old link's freshness */
    CHECK_EQ_INT(ratfw_set_link(&fw, &k_recording), RATFW_RESULT_ACCEPTED);
    CHECK_EQ_INT(g_rec.init, 2);
    CHECK_EQ_INT(g_rec.set_key, 2);
    CHECK_EQ_INT(g_rec.key_freshness, 1234);
    CHECK_EQ_INT(ratfw_set_link(&fw, NULL), RATFW_RESULT_INVALID);
}

int main(void)
{
    RUN(test_init_needs_a_link);
    RUN(test_tick_with_a_recording_link);
    TEST_MAIN_END();
}
