/* test_auto_mode.c - autonomous mode in the firmware (RATFW_WITH_POLICY): RAT_CAP_POLICY and
 * the policy id in RAT_INFO, the refusals of RAT_CMD_AUTO_ENTER, the on-board loop over the
 * link (reset cluster, RAT_AUTO_ACTION after every cluster state equal to a shadow
 * ratfw_auto_step() on the same cluster states, the next cluster's pulses from that action),
 * host actions denied, AUTO_LEAVE, and the disarm on a fall. */
#include "host_side.h"
#include "policy.h"
#include "ratfw_autonomous.h"
#include "ratfw_test.h"

static ratfw_t fw;
static host_t host;

static ratfw_sensor_sample_t sample(unsigned k, int fallen)
{
    ratfw_sensor_sample_t s;
    memset(&s, 0, sizeof s);
    s.vel[0] = 0.05f + 0.01f * (float)(k % 7u);
    s.vel[1] = -0.01f * (float)(k % 3u);
    s.gyro[2] = 0.02f * (float)(k % 5u) - 0.04f;
    s.quat[0] = fallen ? 0.0f : 0.999f;
    s.quat[1] = fallen ? 1.0f : 0.01f * (float)(k % 4u);
    s.quat[3] = fallen ? 0.0f : 0.02f;
    s.contacts = (uint8_t)(k % 4u == 0u ? 0x5u : 0xFu);
    return s;
}

static uint8_t command(uint8_t cmd)
{
    const mavlink_message_t *m;
    mavlink_rat_command_ack_t ack;
    host_clear(&host);
    host_command(&host, &fw, cmd);
    host_drain(&host, &fw);
    m = host_last(&host, MAVLINK_MSG_ID_RAT_COMMAND_ACK);
    if (m == NULL) {
        return 0xFFu;
    }
    mavlink_msg_rat_command_ack_decode(m, &ack);
    return ack.result;
}

static int last_text_starts(const char *prefix)
{
    const mavlink_message_t *m = host_last(&host, MAVLINK_MSG_ID_RAT_STATUSTEXT);
    mavlink_rat_statustext_t t;
    if (m == NULL) {
        return 0;
    }
    mavlink_msg_rat_statustext_decode(m, &t);
    return strncmp(t.text, prefix, strlen(prefix)) == 0;
}

/* A new session (a disarm ended the last one) with this configuration. */
static void configure(uint8_t n_step, uint8_t lockstep)
{
    host_hello(&host, &fw, RAT_PROTOCOL_VERSION, 10u);
    host_config(&host, &fw, 15u, n_step, RAT_OBS_MODE_MEAN, lockstep, 0u, 0u);
    host_drain(&host, &fw);
}

static void test_info_and_refusals(void)
{
    const mavlink_message_t *m;
    mavlink_rat_info_t info;
    ratfw_init(&fw, NULL);
    host_init(&host);
    host_hello(&host, &fw, RAT_PROTOCOL_VERSION, 9u);
    host_drain(&host, &fw);
    m = host_last(&host, MAVLINK_MSG_ID_RAT_INFO);
    CHECK(m != NULL);
    if (m != NULL) {
        mavlink_msg_rat_info_decode(m, &info);
        CHECK(info.capabilities & RAT_CAP_POLICY);
        CHECK(memcmp(info.policy_id, RATFW_POLICY_ID, 16u) == 0);
    }
    CHECK_EQ_INT(command(RAT_CMD_AUTO_ENTER), RAT_RESULT_DENIED); /* disarmed */
    configure(5u, 1u);
    CHECK_EQ_INT(command(RAT_CMD_ARM), RAT_RESULT_ACCEPTED);
    CHECK_EQ_INT(command(RAT_CMD_AUTO_ENTER), RAT_RESULT_INVALID);
    CHECK(last_text_starts("auto: refused, needs free running"));
    CHECK_EQ_INT(command(RAT_CMD_DISARM), RAT_RESULT_ACCEPTED);
    configure(3u, 0u);
    CHECK_EQ_INT(command(RAT_CMD_ARM), RAT_RESULT_ACCEPTED);
    CHECK_EQ_INT(command(RAT_CMD_AUTO_ENTER), RAT_RESULT_INVALID);
    CHECK(last_text_starts("auto: refused, n_step 3, policy 5"));
    CHECK_EQ_INT(ratfw_flags(&fw) & RATFW_FLAG_AUTONOMOUS, 0);
    CHECK_EQ_INT(command(RAT_CMD_DISARM), RAT_RESULT_ACCEPTED);
}

/* Run one frame with a sample; heartbeats keep the watchdog fed. */
static int frame(unsigned k, int fallen, ratfw_servo_out_t *out)
{
    ratfw_sensor_sample_t s = sample(k, fallen);
    if (k % 5u == 0u) {
        host_heartbeat(&host, &fw);
    }
    return ratfw_step(&fw, &s, out);
}

static void test_onboard_loop(void)
{
    const float host_a[8] = {0.3f, 0.3f, 0.3f, 0.3f, 0.3f, 0.3f, 0.3f, 0.3f};
    ratfw_auto_t shadow;
    float expect_next[RATFW_N_SERVOS];
    int have_expect = 0, clusters = 0;
    uint32_t expect_id = 0u;
    unsigned k;
    ratfw_servo_out_t out;
    configure(5u, 0u);
    CHECK_EQ_INT(command(RAT_CMD_ARM), RAT_RESULT_ACCEPTED);
    CHECK_EQ_INT(command(RAT_CMD_AUTO_ENTER), RAT_RESULT_ACCEPTED);
    CHECK(last_text_starts("auto: on-board policy " RATFW_POLICY_ID));
    CHECK(ratfw_flags(&fw) & RATFW_FLAG_AUTONOMOUS);
    host_action(&host, &fw, 1u, host_a); /* the host's actions do not count now */
    CHECK_EQ_INT(ratfw_counters(&fw)->actions_denied, 1);
    ratfw_auto_reset(&shadow);
    host_clear(&host);
    for (k = 0u; k < 60u; ++k) {
        int r = frame(k, 0, &out);
        CHECK(r == RATFW_STEP_TICK || r == RATFW_STEP_CLUSTER_DONE);
        CHECK_EQ_INT(ratfw_state(&fw), RATFW_STATE_RUNNING);
        if (out.tick_in_cluster == 1u) { /* first tick: the pulses of the on-board action */
            unsigned i;
            CHECK_EQ_INT(out.cluster_id, expect_id);
            for (i = 0u; i < RATFW_N_SERVOS; ++i) {
                float q;
                uint16_t us;
                (void)ratfw_servo_map(ratfw_calibration(&fw, (uint8_t)i),
                                      have_expect ? expect_next[i] : 0.0f, &q, &us);
                CHECK_EQ_INT(out.pulse_us[i], us);
            }
        }
        host_drain(&host, &fw);
        if (r == RATFW_STEP_CLUSTER_DONE) {
            const mavlink_message_t *mc = host_last(&host, MAVLINK_MSG_ID_RAT_CLUSTER_STATE);
            const mavlink_message_t *ma = host_last(&host, MAVLINK_MSG_ID_RAT_AUTO_ACTION);
            mavlink_rat_cluster_state_t c;
            mavlink_rat_auto_action_t a;
            ratfw_cluster_state_t cs;
            unsigned i, f;
            CHECK(mc != NULL && ma != NULL);
            if (mc == NULL || ma == NULL) {
                return;
            }
            CHECK(mc < ma); /* the on-board step follows its cluster state */
            mavlink_msg_rat_cluster_state_decode(mc, &c);
            mavlink_msg_rat_auto_action_decode(ma, &a);
            memset(&cs, 0, sizeof cs);
            cs.cluster_id = c.cluster_id;
            cs.tick = c.tick;
            memcpy(cs.vel, c.vel, sizeof cs.vel);
            memcpy(cs.gyro, c.gyro, sizeof cs.gyro);
            memcpy(cs.quat, c.quat, sizeof cs.quat);
            cs.n_air = c.n_air;
            cs.contacts = c.contacts;
            cs.n_ticks = c.n_ticks;
            f = ratfw_auto_step(&shadow, &cs, expect_next);
            have_expect = 1;
            CHECK_EQ_INT(c.cluster_id, expect_id);
            CHECK_EQ_INT(a.cluster_id, c.cluster_id);
            CHECK_EQ_INT(a.tick, c.tick);
            CHECK_EQ_INT(a.steps, (uint32_t)clusters + 1u);
            CHECK_EQ_INT(a.flags, f);
            for (i = 0u; i < RATFW_N_SERVOS; ++i) {
                CHECK_FEQ(a.action[i], expect_next[i]);
            }
            for (i = 0u; i < RATFW_AUTO_N_STATE; ++i) {
                CHECK_FEQ(a.state[i], shadow.state[i]);
            }
#if RATFW_AUTO_HISTORY_LEN > 0
            /* the firmware's ring is the one ratfw_auto_step keeps on the same states */
            for (i = 0u; i < RATFW_AUTO_HISTORY_LEN * RATFW_AUTO_N_STATE; ++i) {
                CHECK_FEQ(fw.autonomous.history[i], shadow.history[i]);
            }
#endif
            if (clusters == 0) { /* the reset cluster: a = 0, r = 0 */
                for (i = 0u; i < 9u; ++i) {
                    CHECK_FEQ(a.state[i], 0.0f);
                }
            }
            expect_id = c.cluster_id + 1u;
            clusters++;
            host_clear(&host);
        }
    }
    CHECK_EQ_INT(clusters, 12);
    CHECK_EQ_INT(ratfw_counters(&fw)->auto_steps, 12);
    CHECK_EQ_INT(ratfw_counters(&fw)->late_clusters, 0);
    /* leave: the pending on-board action is dropped; free running holds the last action */
    CHECK_EQ_INT(command(RAT_CMD_AUTO_LEAVE), RAT_RESULT_ACCEPTED);
    CHECK_EQ_INT(ratfw_flags(&fw) & RATFW_FLAG_AUTONOMOUS, 0);
    for (k = 60u; k < 65u; ++k) {
        (void)frame(k, 0, &out);
    }
    CHECK_EQ_INT(ratfw_counters(&fw)->late_clusters, 1);
    CHECK_EQ_INT(ratfw_counters(&fw)->auto_steps, 12);
}

static void test_fall_disarms(void)
{
    ratfw_servo_out_t out;
    unsigned k;
    CHECK_EQ_INT(command(RAT_CMD_AUTO_ENTER), RAT_RESULT_ACCEPTED); /* from RUNNING */
    host_clear(&host);
    for (k = 0u; k < 30u && ratfw_state(&fw) == RATFW_STATE_RUNNING; ++k) {
        (void)frame(k, 1, &out);
        host_drain(&host, &fw);
    }
    /* the open cluster ends, then the reset cluster (r = 0, no fall check), then the fall */
    CHECK_EQ_INT(ratfw_state(&fw), RATFW_STATE_DISARMED);
    CHECK(k <= 15u);
    CHECK(last_text_starts("auto: fallen, disarmed"));
    CHECK_EQ_INT(host_count(&host, MAVLINK_MSG_ID_RAT_AUTO_ACTION), 2); /* reset, fall */
    CHECK_EQ_INT(ratfw_flags(&fw) & RATFW_FLAG_AUTONOMOUS, 0);
    {
        const mavlink_message_t *ma = host_last(&host, MAVLINK_MSG_ID_RAT_AUTO_ACTION);
        mavlink_rat_auto_action_t a;
        CHECK(ma != NULL);
        if (ma != NULL) {
            mavlink_msg_rat_auto_action_decode(ma, &a);
            CHECK(a.flags & RAT_AUTO_FALLEN);
        }
    }
}

int main(void)
{
    RUN(test_info_and_refusals);
    RUN(test_onboard_loop);
    RUN(test_fall_disarms);
    TEST_MAIN_END();
}
