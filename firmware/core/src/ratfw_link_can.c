/*
 * ratfw_link_can.c - CAN transport of the core's logical messages (docs/can.md).
 *
 * Frames are 13-byte records (ratfw_link_can.h) in ratfw_rx() and the TX ring. Each logical
 * message is the segments RAT_<NAME>_<k> of firmware/protocol/rat_hil.dbc; their packing and
 * unpacking is the code cantools generates from the DBC at build time (build/.../can/
 * rat_hil_can.[ch]). Here: segment assembly, RAT_AUTH (the MAVLink signing's SHA-256, a
 * counter newer than the stored one), and the mapping to the core's ratfw_core_on_*(); the
 * session and watchdog rules are the core's (ratfw_core_admit).
 */
#include <string.h>

#include "ratfw_link_api.h"

#include "rat_hil_can.h"
/* The SHA-256 of the MAVLink library (the serial link's signing check), as static helpers. */
#define MAVLINK_HELPER static inline
#include "mavlink_sha256.h"

#define ID(name) RAT_HIL_CAN_##name##_FRAME_ID
#define RATFW_CAN_SAME(name, a, b) typedef char ratfw_can_same_##name[((long)(a) == (long)(b)) ? 1 : -1]

/* ---- the host messages: identifier of segment 0, segments ------------------------------- */
/* The DBC puts each message's segments on consecutive identifiers, the messages one after the
   other: these checks fail to compile when the DBC gains or loses a segment. */
RATFW_CAN_SAME(c_action, ID(RAT_ACTION_0), ID(RAT_COMMAND_0) + 1u);
RATFW_CAN_SAME(c_hb, ID(RAT_HOST_HEARTBEAT_0), ID(RAT_ACTION_4) + 1u);
RATFW_CAN_SAME(c_hello, ID(RAT_HELLO_0), ID(RAT_HOST_HEARTBEAT_0) + 1u);
RATFW_CAN_SAME(c_cfg, ID(RAT_CONFIG_SET_0), ID(RAT_HELLO_0) + 1u);
RATFW_CAN_SAME(c_cget, ID(RAT_CALIB_GET_0), ID(RAT_CONFIG_SET_1) + 1u);
RATFW_CAN_SAME(c_cset, ID(RAT_CALIB_SET_0), ID(RAT_CALIB_GET_0) + 1u);
RATFW_CAN_SAME(c_iset, ID(RAT_CALIB_IMU_SET_0), ID(RAT_CALIB_SET_2) + 1u);
RATFW_CAN_SAME(c_fset, ID(RAT_CALIB_FEET_SET_0), ID(RAT_CALIB_IMU_SET_6) + 1u);
RATFW_CAN_SAME(c_sign, ID(RAT_SETUP_SIGNING_0), ID(RAT_CALIB_FEET_SET_1) + 1u);
RATFW_CAN_SAME(c_legs, ID(RAT_EST_LEGS_SET_0), ID(RAT_SETUP_SIGNING_4) + 1u);
RATFW_CAN_SAME(c_servo, ID(RAT_EST_SERVO_SET_0), ID(RAT_EST_LEGS_SET_5) + 1u);
RATFW_CAN_SAME(c_segs, RATFW_CAN_RX_SEGMENTS, ID(RAT_CALIB_IMU_SET_6) - ID(RAT_CALIB_IMU_SET_0) + 1u);
RATFW_CAN_SAME(c_tx, RATFW_CAN_TX_SEGMENTS, ID(RAT_AUTO_ACTION_17) - ID(RAT_AUTO_ACTION_0) + 1u);

#define HOST_FIRST 0x100u
#define HOST_LAST 0x17Fu

typedef struct {
    uint16_t first;
    uint8_t n;
    uint8_t msg; /* enum ratfw_msg */
} host_msg_t;

static const host_msg_t k_host[] = {
    {ID(RAT_COMMAND_0), 1u, (uint8_t)RATFW_MSG_COMMAND},
    {ID(RAT_ACTION_0), 5u, (uint8_t)RATFW_MSG_ACTION},
    {ID(RAT_HOST_HEARTBEAT_0), 1u, (uint8_t)RATFW_MSG_HEARTBEAT},
    {ID(RAT_HELLO_0), 1u, (uint8_t)RATFW_MSG_HELLO},
    {ID(RAT_CONFIG_SET_0), 2u, (uint8_t)RATFW_MSG_CONFIG_SET},
    {ID(RAT_CALIB_GET_0), 1u, (uint8_t)RATFW_MSG_CALIB_GET},
    {ID(RAT_CALIB_SET_0), 3u, (uint8_t)RATFW_MSG_CALIB_SET},
    {ID(RAT_CALIB_IMU_SET_0), 7u, (uint8_t)RATFW_MSG_CALIB_IMU_SET},
    {ID(RAT_CALIB_FEET_SET_0), 2u, (uint8_t)RATFW_MSG_CALIB_FEET_SET},
    {ID(RAT_SETUP_SIGNING_0), 5u, (uint8_t)RATFW_MSG_SETUP_SIGNING},
    {ID(RAT_EST_LEGS_SET_0), 6u, (uint8_t)RATFW_MSG_EST_LEGS_SET},
    {ID(RAT_EST_SERVO_SET_0), 2u, (uint8_t)RATFW_MSG_EST_SERVO_SET},
};
RATFW_CAN_SAME(c_last, ID(RAT_EST_SERVO_SET_1), ID(RAT_EST_SERVO_SET_0) + 1u);

static const host_msg_t *host_msg(uint32_t id)
{
    size_t i;
    for (i = 0u; i < sizeof k_host / sizeof k_host[0]; ++i) {
        if (id >= k_host[i].first && id < (uint32_t)k_host[i].first + k_host[i].n) {
            return &k_host[i];
        }
    }
    return NULL;
}

static uint32_t get_u32(const uint8_t *p)
{
    return (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) | ((uint32_t)p[3] << 24);
}

static void put_u32(uint8_t *p, uint32_t v)
{
    p[0] = (uint8_t)v;
    p[1] = (uint8_t)(v >> 8);
    p[2] = (uint8_t)(v >> 16);
    p[3] = (uint8_t)(v >> 24);
}

/* ---- TX: a message's segments become records in L->tx, pushed together ------------------- */

/* Record k of the message being sent: its identifier and the packed segment (pack's result
   is the segment's length, the DLC). */
static uint8_t *tx_data(ratfw_t *fw, unsigned k)
{
    uint8_t *r = &fw->link.can.tx[k * RATFW_CAN_RECORD_LEN];
    memset(r, 0, RATFW_CAN_RECORD_LEN);
    return r + 5;
}

static void tx_head(ratfw_t *fw, unsigned k, uint32_t id, int len)
{
    uint8_t *r = &fw->link.can.tx[k * RATFW_CAN_RECORD_LEN];
    put_u32(r, id);
    r[4] = (uint8_t)(len > 0 ? len : 0);
}

/* The MAC of the n records in L->tx: the first 4 bytes of SHA-256(key || (id u16 LE ||
   data[8]) per record || counter u32 LE), as RAT_AUTH's (docs/can.md). */
static uint32_t mac_tx(const ratfw_t *fw, unsigned n, uint32_t counter)
{
    const uint8_t *r = fw->link.can.tx;
    mavlink_sha256_ctx ctx;
    uint8_t buf[10];
    uint8_t out[6];
    unsigned k;
    mavlink_sha256_init(&ctx);
    mavlink_sha256_update(&ctx, fw->key, RATFW_KEY_LEN);
    for (k = 0u; k < n; ++k, r += RATFW_CAN_RECORD_LEN) {
        buf[0] = r[0];
        buf[1] = (uint8_t)(r[1] & 0x07u); /* the 11-bit identifier */
        memcpy(&buf[2], &r[5], 8u);
        mavlink_sha256_update(&ctx, buf, sizeof buf);
    }
    put_u32(buf, counter);
    mavlink_sha256_update(&ctx, buf, 4u);
    mavlink_sha256_final_48(&ctx, out);
    return get_u32(out);
}

/* A message's records into the TX ring, together. Paired, RAT_FW_AUTH follows (issue 26: CAN
   frames carry no sender, so any node could send the firmware's): its counter is the newest
   host RAT_AUTH counter accepted, which the host compares with the counter of the hello that
   opened its session (an older message of the firmware is a replay), and its MAC covers the
   records as sent. */
static void tx_push(ratfw_t *fw, unsigned n)
{
    if (fw->paired) {
        struct rat_hil_can_rat_fw_auth_t a;
        a.counter = fw->link.can.newest;
        a.mac = mac_tx(fw, n, a.counter);
        tx_head(fw, n, ID(RAT_FW_AUTH), rat_hil_can_rat_fw_auth_pack(tx_data(fw, n), &a, 8u));
        ++n;
    }
    (void)ratfw_core_tx_push(fw, fw->link.can.tx, (size_t)n * RATFW_CAN_RECORD_LEN);
}

/* Segment k of a message: v_ is the generated struct of segment NAME, the statements after
   fill it. */
#define PACK(k, NAME, lname, ...)                                                            \
    do {                                                                                     \
        struct rat_hil_can_##lname##_t v_;                                                   \
        memset(&v_, 0, sizeof v_);                                                           \
        __VA_ARGS__;                                                                         \
        tx_head(fw, (k), ID(NAME), rat_hil_can_##lname##_pack(tx_data(fw, (k)), &v_, 8u));   \
    } while (0)

static void can_send_heartbeat(ratfw_t *fw, const ratfw_msg_heartbeat_t *m)
{
    PACK(0u, RAT_HEARTBEAT_0, rat_heartbeat_0, v_.tick = m->tick; v_.flags = m->flags;
         v_.node = (uint8_t)RATFW_NODE_FIRMWARE; v_.state = m->state);
    tx_push(fw, 1u);
}

#define C(i) ((uint8_t)m->policy_id[i])
static void can_send_info(ratfw_t *fw, const ratfw_msg_info_t *m)
{
    PACK(0u, RAT_INFO_0, rat_info_0, v_.nonce = m->nonce; v_.firmware_version = m->firmware_version);
    PACK(1u, RAT_INFO_1, rat_info_1, v_.robot_id = m->robot_id; v_.capabilities = m->capabilities);
    PACK(2u, RAT_INFO_2, rat_info_2, v_.calibration_hash = m->calibration_hash;
         v_.tick_hz = m->tick_hz);
    PACK(3u, RAT_INFO_3, rat_info_3, v_.protocol_version = m->protocol_version;
         v_.watchdog_ticks = m->watchdog_ticks; v_.servo_count = m->servo_count;
         v_.n_step = m->n_step; v_.obs_mode = m->obs_mode; v_.state = m->state);
    PACK(4u, RAT_INFO_4, rat_info_4, v_.policy_id_0 = C(0); v_.policy_id_1 = C(1);
         v_.policy_id_2 = C(2); v_.policy_id_3 = C(3); v_.policy_id_4 = C(4);
         v_.policy_id_5 = C(5); v_.policy_id_6 = C(6); v_.policy_id_7 = C(7));
    PACK(5u, RAT_INFO_5, rat_info_5, v_.policy_id_8 = C(8); v_.policy_id_9 = C(9);
         v_.policy_id_10 = C(10); v_.policy_id_11 = C(11); v_.policy_id_12 = C(12);
         v_.policy_id_13 = C(13); v_.policy_id_14 = C(14); v_.policy_id_15 = C(15));
    PACK(6u, RAT_INFO_6, rat_info_6, v_.flags = m->flags; v_.session_nonce = m->session_nonce);
    PACK(7u, RAT_INFO_7, rat_info_7, v_.challenge = m->challenge);
    tx_push(fw, 8u);
}
#undef C

static void can_send_ack(ratfw_t *fw, const ratfw_msg_ack_t *m)
{
    PACK(0u, RAT_COMMAND_ACK_0, rat_command_ack_0, v_.tick = m->tick; v_.flags = m->flags;
         v_.command = m->command; v_.result = m->result);
    PACK(1u, RAT_COMMAND_ACK_1, rat_command_ack_1, v_.state = m->state);
    tx_push(fw, 2u);
}

static void can_send_config(ratfw_t *fw, const ratfw_config_t *c)
{
    PACK(0u, RAT_CONFIG_0, rat_config_0, v_.tick_hz = c->tick_hz;
         v_.watchdog_ticks = c->watchdog_ticks; v_.n_step = c->n_step; v_.obs_mode = c->obs_mode);
    PACK(1u, RAT_CONFIG_1, rat_config_1, v_.lockstep = c->lockstep; v_.telemetry = c->telemetry;
         v_.hil = c->hil; v_.arm_slew_us = c->arm_slew_us);
    tx_push(fw, 2u);
}

static void can_send_cluster_state(ratfw_t *fw, const ratfw_cluster_state_t *cs)
{
    PACK(0u, RAT_CLUSTER_STATE_0, rat_cluster_state_0, v_.cluster_id = cs->cluster_id;
         v_.tick = cs->tick);
    PACK(1u, RAT_CLUSTER_STATE_1, rat_cluster_state_1, v_.vel_0 = cs->vel[0]; v_.vel_1 = cs->vel[1]);
    PACK(2u, RAT_CLUSTER_STATE_2, rat_cluster_state_2, v_.vel_2 = cs->vel[2];
         v_.gyro_0 = cs->gyro[0]);
    PACK(3u, RAT_CLUSTER_STATE_3, rat_cluster_state_3, v_.gyro_1 = cs->gyro[1];
         v_.gyro_2 = cs->gyro[2]);
    PACK(4u, RAT_CLUSTER_STATE_4, rat_cluster_state_4, v_.quat_0 = cs->quat[0];
         v_.quat_1 = cs->quat[1]);
    PACK(5u, RAT_CLUSTER_STATE_5, rat_cluster_state_5, v_.quat_2 = cs->quat[2];
         v_.quat_3 = cs->quat[3]);
    PACK(6u, RAT_CLUSTER_STATE_6, rat_cluster_state_6, v_.flags = cs->flags; v_.n_air = cs->n_air;
         v_.contacts = cs->contacts; v_.n_ticks = cs->n_ticks);
    tx_push(fw, 7u);
}

static void can_send_tick_telemetry(ratfw_t *fw, const ratfw_sensor_sample_t *s,
                                    const ratfw_servo_out_t *o)
{
    PACK(0u, RAT_TICK_TELEMETRY_0, rat_tick_telemetry_0, v_.tick = o->tick;
         v_.cluster_id = o->cluster_id);
    PACK(1u, RAT_TICK_TELEMETRY_1, rat_tick_telemetry_1, v_.acc_0 = s->acc[0]; v_.acc_1 = s->acc[1]);
    PACK(2u, RAT_TICK_TELEMETRY_2, rat_tick_telemetry_2, v_.acc_2 = s->acc[2];
         v_.gyro_0 = s->gyro[0]);
    PACK(3u, RAT_TICK_TELEMETRY_3, rat_tick_telemetry_3, v_.gyro_1 = s->gyro[1];
         v_.gyro_2 = s->gyro[2]);
    PACK(4u, RAT_TICK_TELEMETRY_4, rat_tick_telemetry_4, v_.vel_0 = s->vel[0]; v_.vel_1 = s->vel[1]);
    PACK(5u, RAT_TICK_TELEMETRY_5, rat_tick_telemetry_5, v_.vel_2 = s->vel[2];
         v_.quat_0 = s->quat[0]);
    PACK(6u, RAT_TICK_TELEMETRY_6, rat_tick_telemetry_6, v_.quat_1 = s->quat[1];
         v_.quat_2 = s->quat[2]);
    PACK(7u, RAT_TICK_TELEMETRY_7, rat_tick_telemetry_7, v_.quat_3 = s->quat[3];
         v_.foot_force_0 = s->foot_force[0]);
    PACK(8u, RAT_TICK_TELEMETRY_8, rat_tick_telemetry_8, v_.foot_force_1 = s->foot_force[1];
         v_.foot_force_2 = s->foot_force[2]);
    PACK(9u, RAT_TICK_TELEMETRY_9, rat_tick_telemetry_9, v_.foot_force_3 = s->foot_force[3];
         v_.servo_us_0 = o->pulse_us[0]; v_.servo_us_1 = o->pulse_us[1]);
    PACK(10u, RAT_TICK_TELEMETRY_10, rat_tick_telemetry_10, v_.servo_us_2 = o->pulse_us[2];
         v_.servo_us_3 = o->pulse_us[3]; v_.servo_us_4 = o->pulse_us[4];
         v_.servo_us_5 = o->pulse_us[5]);
    PACK(11u, RAT_TICK_TELEMETRY_11, rat_tick_telemetry_11, v_.servo_us_6 = o->pulse_us[6];
         v_.servo_us_7 = o->pulse_us[7]; v_.flags = o->flags; v_.contacts = s->contacts;
         v_.tick_in_cluster = o->tick_in_cluster);
    PACK(12u, RAT_TICK_TELEMETRY_12, rat_tick_telemetry_12, v_.state = o->state);
    tx_push(fw, 13u);
}

/* The HITL simulator bus is not on CAN (docs/can.md). */
static void can_send_hil_servo(ratfw_t *fw, const ratfw_servo_out_t *out, uint32_t hil_tick)
{
    (void)fw;
    (void)out;
    (void)hil_tick;
}

static void can_send_statustext(ratfw_t *fw, uint32_t tick, uint8_t severity, const char *text)
{
    uint8_t t[50];
    size_t i;
    memset(t, 0, sizeof t);
    for (i = 0u; i < sizeof t && text[i] != '\0'; ++i) {
        t[i] = (uint8_t)text[i];
    }
#define T8(a, b, c, d, e, f, g, h)                                                           \
    v_.text_##a = t[a]; v_.text_##b = t[b]; v_.text_##c = t[c]; v_.text_##d = t[d];          \
    v_.text_##e = t[e]; v_.text_##f = t[f]; v_.text_##g = t[g]; v_.text_##h = t[h]
    PACK(0u, RAT_STATUSTEXT_0, rat_statustext_0, v_.tick = tick; v_.severity = severity;
         v_.text_0 = t[0]; v_.text_1 = t[1]; v_.text_2 = t[2]);
    PACK(1u, RAT_STATUSTEXT_1, rat_statustext_1, T8(3, 4, 5, 6, 7, 8, 9, 10));
    PACK(2u, RAT_STATUSTEXT_2, rat_statustext_2, T8(11, 12, 13, 14, 15, 16, 17, 18));
    PACK(3u, RAT_STATUSTEXT_3, rat_statustext_3, T8(19, 20, 21, 22, 23, 24, 25, 26));
    PACK(4u, RAT_STATUSTEXT_4, rat_statustext_4, T8(27, 28, 29, 30, 31, 32, 33, 34));
    PACK(5u, RAT_STATUSTEXT_5, rat_statustext_5, T8(35, 36, 37, 38, 39, 40, 41, 42));
    PACK(6u, RAT_STATUSTEXT_6, rat_statustext_6, v_.text_43 = t[43]; v_.text_44 = t[44];
         v_.text_45 = t[45]; v_.text_46 = t[46]; v_.text_47 = t[47]; v_.text_48 = t[48];
         v_.text_49 = t[49]);
#undef T8
    tx_push(fw, 7u);
}

static void can_send_status(ratfw_t *fw, const ratfw_msg_status_t *m)
{
    const ratfw_counters_t *c = &m->cnt;
    PACK(0u, RAT_STATUS_0, rat_status_0, v_.tick = m->tick; v_.rx_frames = c->rx_frames);
    PACK(1u, RAT_STATUS_1, rat_status_1, v_.rx_errors = c->rx_errors;
         v_.seq_skipped = c->seq_skipped);
    PACK(2u, RAT_STATUS_2, rat_status_2, v_.seq_repeated = c->seq_repeated;
         v_.late_clusters = c->late_clusters);
    PACK(3u, RAT_STATUS_3, rat_status_3, v_.rejected_actions = c->rejected_actions;
         v_.tx_dropped = c->tx_dropped);
    PACK(4u, RAT_STATUS_4, rat_status_4, v_.flags = m->flags;
         v_.watchdog_trips = (uint16_t)(c->watchdog_trips > 0xFFFFu ? 0xFFFFu : c->watchdog_trips);
         v_.state = m->state; v_.fault = m->fault);
    PACK(5u, RAT_STATUS_5, rat_status_5, v_.rx_timeouts = c->rx_timeouts;
         v_.repeated_actions = c->repeated_actions);
    PACK(6u, RAT_STATUS_6, rat_status_6, v_.rx_unsigned = c->rx_unsigned;
         v_.rx_bad_signature = c->rx_bad_signature);
    PACK(7u, RAT_STATUS_7, rat_status_7, v_.rx_replayed = c->rx_replayed;
         v_.rx_foreign = c->rx_foreign);
    PACK(8u, RAT_STATUS_8, rat_status_8, v_.no_session = c->no_session;
         v_.rate_limited = c->rate_limited);
    PACK(9u, RAT_STATUS_9, rat_status_9, v_.sessions = c->sessions;
         v_.unsigned_stops = c->unsigned_stops);
    PACK(10u, RAT_STATUS_10, rat_status_10, v_.rx_future = c->rx_future);
    tx_push(fw, 11u);
}

static void can_send_calib(ratfw_t *fw, const ratfw_msg_calib_t *m)
{
    PACK(0u, RAT_CALIB_0, rat_calib_0, v_.calibration_hash = m->calibration_hash;
         v_.centre_us = m->cal.centre_us);
    PACK(1u, RAT_CALIB_1, rat_calib_1, v_.us_per_rad = m->cal.us_per_rad;
         v_.min_rad = m->cal.min_rad);
    PACK(2u, RAT_CALIB_2, rat_calib_2, v_.max_rad = m->cal.max_rad; v_.min_us = m->cal.min_us;
         v_.max_us = m->cal.max_us);
    PACK(3u, RAT_CALIB_3, rat_calib_3, v_.servo = m->servo; v_.direction = m->cal.direction;
         v_.result = m->result);
    tx_push(fw, 4u);
}

static void can_send_calib_imu(ratfw_t *fw, const ratfw_msg_calib_imu_t *m)
{
    const ratfw_imu_cal_values_t *v = &m->v;
    PACK(0u, RAT_CALIB_IMU_0, rat_calib_imu_0, v_.imu_calibration_hash = m->imu_calibration_hash;
         v_.gyro_bias_0 = v->gyro_bias[0]);
    PACK(1u, RAT_CALIB_IMU_1, rat_calib_imu_1, v_.gyro_bias_1 = v->gyro_bias[1];
         v_.gyro_bias_2 = v->gyro_bias[2]);
    PACK(2u, RAT_CALIB_IMU_2, rat_calib_imu_2, v_.acc_offset_0 = v->acc_offset[0];
         v_.acc_offset_1 = v->acc_offset[1]);
    PACK(3u, RAT_CALIB_IMU_3, rat_calib_imu_3, v_.acc_offset_2 = v->acc_offset[2];
         v_.acc_scale_0 = v->acc_scale[0]);
    PACK(4u, RAT_CALIB_IMU_4, rat_calib_imu_4, v_.acc_scale_1 = v->acc_scale[1];
         v_.acc_scale_2 = v->acc_scale[2]);
    PACK(5u, RAT_CALIB_IMU_5, rat_calib_imu_5, v_.mounting_0 = v->mounting[0];
         v_.mounting_1 = v->mounting[1]);
    PACK(6u, RAT_CALIB_IMU_6, rat_calib_imu_6, v_.mounting_2 = v->mounting[2];
         v_.mounting_3 = v->mounting[3]);
    PACK(7u, RAT_CALIB_IMU_7, rat_calib_imu_7, v_.result = m->result);
    tx_push(fw, 8u);
}

static void can_send_auto_action(ratfw_t *fw, const ratfw_msg_auto_action_t *m)
{
    const float *s = m->state, *a = m->action;
#define S2(k, i, j)                                                                          \
    PACK(k, RAT_AUTO_ACTION_##k, rat_auto_action_##k, v_.state_##i = s[i]; v_.state_##j = s[j])
#define A2(k, i, j)                                                                          \
    PACK(k, RAT_AUTO_ACTION_##k, rat_auto_action_##k, v_.action_##i = a[i]; v_.action_##j = a[j])
    PACK(0, RAT_AUTO_ACTION_0, rat_auto_action_0, v_.cluster_id = m->cluster_id; v_.tick = m->tick);
    PACK(1, RAT_AUTO_ACTION_1, rat_auto_action_1, v_.steps = m->steps; v_.state_0 = s[0]);
    S2(2, 1, 2);
    S2(3, 3, 4);
    S2(4, 5, 6);
    S2(5, 7, 8);
    S2(6, 9, 10);
    S2(7, 11, 12);
    S2(8, 13, 14);
    S2(9, 15, 16);
    S2(10, 17, 18);
    S2(11, 19, 20);
    S2(12, 21, 22);
    A2(13, 0, 1);
    A2(14, 2, 3);
    A2(15, 4, 5);
    A2(16, 6, 7);
    PACK(17, RAT_AUTO_ACTION_17, rat_auto_action_17, v_.flags = m->flags);
#undef S2
#undef A2
    tx_push(fw, 18u);
}

/* ---- RX ------------------------------------------------------------------------------------ */

static void can_init(ratfw_t *fw)
{
    memset(&fw->link.can, 0, sizeof fw->link.can);
}

static void can_set_key(ratfw_t *fw, uint64_t freshness)
{
    ratfw_link_can_t *L = &fw->link.can;
    L->newest = freshness > 0xFFFFFFFFu ? 0xFFFFFFFFu : (uint32_t)freshness;
    L->waiting = 0u;
    L->n_have = 0u;
}

static uint64_t can_freshness(const ratfw_t *fw)
{
    return fw->link.can.newest;
}

static void drop_partial(ratfw_link_can_t *L)
{
    L->n_have = 0u;
    L->waiting = 0u;
}

/* Segment k of the assembled message into the generated struct v_ of segment lname; a
   segment shorter than its layout (unpack refuses it) makes the message bad. */
#define UNPACK(k, lname, ...)                                                                \
    do {                                                                                     \
        struct rat_hil_can_##lname##_t v_;                                                   \
        if (rat_hil_can_##lname##_unpack(&v_, L->seg[k], L->dlc[k]) < 0) {                   \
            bad = 1;                                                                         \
        }                                                                                    \
        __VA_ARGS__;                                                                         \
    } while (0)

/* The assembled message acts (or is refused) with this authenticity. Returns 1 (a valid
   message), or 0 if a segment was too short. */
static size_t finish(ratfw_t *fw, enum ratfw_auth auth)
{
    ratfw_link_can_t *L = &fw->link.can;
    const host_msg_t *hm = host_msg(L->first_id);
    ratfw_sender_t from;
    int bad = 0;
    uint8_t arg = 0u;
    drop_partial(L); /* the segments stay in seg[] for the decoding below */
    if (hm == NULL) {
        return 0u;
    }
    /* CAN frames name no sender: every host identifier is the one pseudo host (sessions are
       bound to it), proven by RAT_AUTH when paired */
    memset(&from, 0, sizeof from);
    from.is_signed = (uint8_t)(auth != RATFW_AUTH_UNSIGNED && fw->paired);
    from.authentic = (uint8_t)(auth == RATFW_AUTH_OK);
    switch ((enum ratfw_msg)hm->msg) {
    case RATFW_MSG_COMMAND: {
        uint32_t param = 0u;
        UNPACK(0, rat_command_0, arg = v_.command; param = v_.param);
        if (bad) {
            break;
        }
        fw->cnt.rx_frames++;
        if (ratfw_core_admit(fw, RATFW_MSG_COMMAND, arg, auth, &from) >= 0) {
            ratfw_core_on_command(fw, arg, param);
        }
        return 1u;
    }
    case RATFW_MSG_ACTION: {
        float a[RATFW_N_SERVOS];
        uint32_t cluster_id = 0u;
        UNPACK(0, rat_action_0, cluster_id = v_.cluster_id; a[0] = v_.action_0);
        UNPACK(1, rat_action_1, a[1] = v_.action_1; a[2] = v_.action_2);
        UNPACK(2, rat_action_2, a[3] = v_.action_3; a[4] = v_.action_4);
        UNPACK(3, rat_action_3, a[5] = v_.action_5; a[6] = v_.action_6);
        UNPACK(4, rat_action_4, a[7] = v_.action_7);
        if (bad) {
            break;
        }
        fw->cnt.rx_frames++;
        if (ratfw_core_admit(fw, RATFW_MSG_ACTION, 0u, auth, &from) >= 0) {
            ratfw_core_on_action(fw, cluster_id, a, 0); /* repeats: by cluster id (no seq) */
        }
        return 1u;
    }
    case RATFW_MSG_HEARTBEAT:
        UNPACK(0, rat_host_heartbeat_0, (void)v_);
        if (bad) {
            break;
        }
        fw->cnt.rx_frames++;
        (void)ratfw_core_admit(fw, RATFW_MSG_HEARTBEAT, 0u, auth, &from);
        return 1u;
    case RATFW_MSG_HELLO: {
        uint32_t nonce = 0u;
        uint16_t version = 0u;
        UNPACK(0, rat_hello_0, nonce = v_.nonce; version = v_.protocol_version);
        if (bad) {
            break;
        }
        fw->cnt.rx_frames++;
        if (ratfw_core_admit(fw, RATFW_MSG_HELLO, 0u, auth, &from) >= 0) {
            ratfw_core_on_hello(fw, version, nonce, &from);
        }
        return 1u;
    }
    case RATFW_MSG_CONFIG_SET: {
        ratfw_config_t c = fw->cfg;
        UNPACK(0, rat_config_set_0, c.watchdog_ticks = v_.watchdog_ticks; c.n_step = v_.n_step;
               c.obs_mode = v_.obs_mode; c.lockstep = v_.lockstep; c.telemetry = v_.telemetry;
               c.hil = v_.hil);
        UNPACK(1, rat_config_set_1, c.arm_slew_us = v_.arm_slew_us);
        if (bad) {
            break;
        }
        fw->cnt.rx_frames++;
        if (ratfw_core_admit(fw, RATFW_MSG_CONFIG_SET, 0u, auth, &from) >= 0) {
            ratfw_core_on_config_set(fw, &c);
        }
        return 1u;
    }
    case RATFW_MSG_CALIB_GET: {
        uint8_t servo = 0u;
        UNPACK(0, rat_calib_get_0, servo = v_.servo);
        if (bad) {
            break;
        }
        fw->cnt.rx_frames++;
        if (ratfw_core_admit(fw, RATFW_MSG_CALIB_GET, 0u, auth, &from) >= 0) {
            ratfw_core_on_calib_get(fw, servo);
        }
        return 1u;
    }
    case RATFW_MSG_CALIB_SET: {
        ratfw_servo_cal_t cal;
        memset(&cal, 0, sizeof cal);
        UNPACK(0, rat_calib_set_0, cal.centre_us = v_.centre_us; cal.us_per_rad = v_.us_per_rad);
        UNPACK(1, rat_calib_set_1, cal.min_rad = v_.min_rad; cal.max_rad = v_.max_rad);
        UNPACK(2, rat_calib_set_2, cal.min_us = v_.min_us; cal.max_us = v_.max_us;
               arg = v_.servo; cal.direction = v_.direction);
        if (bad) {
            break;
        }
        fw->cnt.rx_frames++;
        if (ratfw_core_admit(fw, RATFW_MSG_CALIB_SET, arg, auth, &from) >= 0) {
            ratfw_core_on_calib_set(fw, arg, &cal);
        }
        return 1u;
    }
    case RATFW_MSG_CALIB_IMU_SET: {
        ratfw_imu_cal_values_t v;
        UNPACK(0, rat_calib_imu_set_0, v.gyro_bias[0] = v_.gyro_bias_0;
               v.gyro_bias[1] = v_.gyro_bias_1);
        UNPACK(1, rat_calib_imu_set_1, v.gyro_bias[2] = v_.gyro_bias_2;
               v.acc_offset[0] = v_.acc_offset_0);
        UNPACK(2, rat_calib_imu_set_2, v.acc_offset[1] = v_.acc_offset_1;
               v.acc_offset[2] = v_.acc_offset_2);
        UNPACK(3, rat_calib_imu_set_3, v.acc_scale[0] = v_.acc_scale_0;
               v.acc_scale[1] = v_.acc_scale_1);
        UNPACK(4, rat_calib_imu_set_4, v.acc_scale[2] = v_.acc_scale_2;
               v.mounting[0] = v_.mounting_0);
        UNPACK(5, rat_calib_imu_set_5, v.mounting[1] = v_.mounting_1; v.mounting[2] = v_.mounting_2);
        UNPACK(6, rat_calib_imu_set_6, v.mounting[3] = v_.mounting_3);
        if (bad) {
            break;
        }
        fw->cnt.rx_frames++;
        if (ratfw_core_admit(fw, RATFW_MSG_CALIB_IMU_SET, 0u, auth, &from) >= 0) {
            ratfw_core_on_calib_imu_set(fw, &v);
        }
        return 1u;
    }
    case RATFW_MSG_CALIB_FEET_SET: {
        float t[RATFW_N_FEET];
        UNPACK(0, rat_calib_feet_set_0, t[0] = v_.threshold_0; t[1] = v_.threshold_1);
        UNPACK(1, rat_calib_feet_set_1, t[2] = v_.threshold_2; t[3] = v_.threshold_3);
        if (bad) {
            break;
        }
        fw->cnt.rx_frames++;
        if (ratfw_core_admit(fw, RATFW_MSG_CALIB_FEET_SET, 0u, auth, &from) >= 0) {
            ratfw_core_on_calib_feet_set(fw, t);
        }
        return 1u;
    }
    case RATFW_MSG_SETUP_SIGNING: {
        uint8_t key[RATFW_KEY_LEN];
        uint64_t ts = 0u;
        UNPACK(0, rat_setup_signing_0, ts = v_.initial_timestamp);
        UNPACK(1, rat_setup_signing_1, key[0] = v_.secret_key_0; key[1] = v_.secret_key_1;
               key[2] = v_.secret_key_2; key[3] = v_.secret_key_3; key[4] = v_.secret_key_4;
               key[5] = v_.secret_key_5; key[6] = v_.secret_key_6; key[7] = v_.secret_key_7);
        UNPACK(2, rat_setup_signing_2, key[8] = v_.secret_key_8; key[9] = v_.secret_key_9;
               key[10] = v_.secret_key_10; key[11] = v_.secret_key_11;
               key[12] = v_.secret_key_12; key[13] = v_.secret_key_13;
               key[14] = v_.secret_key_14; key[15] = v_.secret_key_15);
        UNPACK(3, rat_setup_signing_3, key[16] = v_.secret_key_16; key[17] = v_.secret_key_17;
               key[18] = v_.secret_key_18; key[19] = v_.secret_key_19;
               key[20] = v_.secret_key_20; key[21] = v_.secret_key_21;
               key[22] = v_.secret_key_22; key[23] = v_.secret_key_23);
        UNPACK(4, rat_setup_signing_4, key[24] = v_.secret_key_24; key[25] = v_.secret_key_25;
               key[26] = v_.secret_key_26; key[27] = v_.secret_key_27;
               key[28] = v_.secret_key_28; key[29] = v_.secret_key_29;
               key[30] = v_.secret_key_30; key[31] = v_.secret_key_31);
        if (bad) {
            break;
        }
        fw->cnt.rx_frames++;
        if (ratfw_core_admit(fw, RATFW_MSG_SETUP_SIGNING, 0u, auth, &from) >= 0) {
            ratfw_core_on_setup_signing(fw, key, ts, &from);
        }
        return 1u;
    }
    case RATFW_MSG_EST_LEGS_SET: {
        float c[RATFW_EST_LEG_TERMS];
        UNPACK(0, rat_est_legs_set_0, c[0] = v_.coef_0; c[1] = v_.coef_1);
        UNPACK(1, rat_est_legs_set_1, c[2] = v_.coef_2; c[3] = v_.coef_3);
        UNPACK(2, rat_est_legs_set_2, c[4] = v_.coef_4; c[5] = v_.coef_5);
        UNPACK(3, rat_est_legs_set_3, c[6] = v_.coef_6; c[7] = v_.coef_7);
        UNPACK(4, rat_est_legs_set_4, c[8] = v_.coef_8; c[9] = v_.coef_9);
        UNPACK(5, rat_est_legs_set_5, arg = v_.row);
        if (bad) {
            break;
        }
        fw->cnt.rx_frames++;
        if (ratfw_core_admit(fw, RATFW_MSG_EST_LEGS_SET, arg, auth, &from) >= 0) {
            ratfw_core_on_est_legs_set(fw, arg, c);
        }
        return 1u;
    }
    case RATFW_MSG_EST_SERVO_SET: {
        ratfw_est_servo_model_t m;
        memset(&m, 0, sizeof m);
        UNPACK(0, rat_est_servo_set_0, m.speed_rad_s = v_.speed_rad_s;
               m.joint_tau_s = v_.joint_tau_s);
        UNPACK(1, rat_est_servo_set_1, m.latency_ticks = v_.latency_ticks);
        if (bad) {
            break;
        }
        fw->cnt.rx_frames++;
        if (ratfw_core_admit(fw, RATFW_MSG_EST_SERVO_SET, 0u, auth, &from) >= 0) {
            ratfw_core_on_est_servo_set(fw, &m);
        }
        return 1u;
    }
    default:
        break;
    }
    fw->cnt.rx_errors++; /* a segment shorter than its layout */
    return 0u;
}
#undef UNPACK

/* RAT_AUTH's MAC of the assembled message: the first 4 bytes of SHA-256(key || (id u16 LE
   || data[8]) per segment || counter u32 LE), little-endian (docs/can.md). */
static uint32_t mac_of(const ratfw_t *fw, uint32_t counter)
{
    const ratfw_link_can_t *L = &fw->link.can;
    mavlink_sha256_ctx ctx;
    uint8_t buf[10];
    uint8_t out[6];
    unsigned k;
    mavlink_sha256_init(&ctx);
    mavlink_sha256_update(&ctx, fw->key, RATFW_KEY_LEN);
    for (k = 0u; k < L->n_total; ++k) {
        uint16_t id = (uint16_t)(L->first_id + k);
        buf[0] = (uint8_t)id;
        buf[1] = (uint8_t)(id >> 8);
        memcpy(&buf[2], L->seg[k], 8u);
        mavlink_sha256_update(&ctx, buf, sizeof buf);
    }
    put_u32(buf, counter);
    mavlink_sha256_update(&ctx, buf, 4u);
    mavlink_sha256_final_48(&ctx, out);
    return get_u32(out);
}

/* The waiting message is a hello with the current challenge: fresh by the challenge, whatever
   its counter (a host whose counter file was lost starts far ahead). */
static int challenge_hello(const ratfw_t *fw)
{
    const ratfw_link_can_t *L = &fw->link.can;
    return L->first_id == ID(RAT_HELLO_0) && get_u32(L->seg[0]) == ratfw_core_challenge(fw);
}

/* A correctly MAC'd message refused for its counter; a hello also says where the robot's
   counter is, so that the key's holder can continue above it. */
static size_t stale(ratfw_t *fw, enum ratfw_auth auth)
{
    if (fw->link.can.first_id == ID(RAT_HELLO_0)) {
        ratfw_core_on_stale_hello(fw, auth, fw->link.can.newest, "");
    }
    return finish(fw, auth);
}

static size_t on_auth(ratfw_t *fw, const uint8_t *data, uint8_t dlc)
{
    ratfw_link_can_t *L = &fw->link.can;
    struct rat_hil_can_rat_auth_t a;
    if (!fw->paired) {
        fw->cnt.rx_ignored++;
        return 0u;
    }
    if (!L->waiting || rat_hil_can_rat_auth_unpack(&a, data, dlc) < 0) {
        fw->cnt.rx_errors++; /* no message before it (or cut short) */
        drop_partial(L);
        return 0u;
    }
    if (mac_of(fw, a.counter) != a.mac) {
        return finish(fw, RATFW_AUTH_BAD_SIGNATURE);
    }
    if (a.counter <= L->newest) {
        return stale(fw, RATFW_AUTH_REPLAY);
    }
    if (a.counter - L->newest > (uint32_t)RATFW_CAN_FUTURE_WINDOW && !challenge_hello(fw)) {
        return stale(fw, RATFW_AUTH_FUTURE); /* refused, not adopted (as on serial) */
    }
    L->newest = a.counter;
    return finish(fw, RATFW_AUTH_OK);
}

static size_t on_record(ratfw_t *fw, const uint8_t *rec)
{
    ratfw_link_can_t *L = &fw->link.can;
    uint32_t id = get_u32(rec);
    uint8_t dlc = rec[4];
    const host_msg_t *hm;
    size_t frames = 0u;
    unsigned k;
    if (id & (RATFW_CAN_ID_ERROR | RATFW_CAN_ID_REMOTE)) { /* bus events, requests: not ours */
        fw->cnt.rx_ignored++;
        return 0u;
    }
    if ((id & RATFW_CAN_ID_EXTENDED) || id < HOST_FIRST || id > HOST_LAST) {
        fw->cnt.rx_foreign++; /* another node's frame (the firmware's own, the SITL's, ...) */
        return 0u;
    }
    if (dlc > 8u) {
        fw->cnt.rx_errors++;
        return 0u;
    }
    if (id == ID(RAT_AUTH)) {
        return on_auth(fw, &rec[5], dlc);
    }
    if (L->waiting) { /* the message before did not get its RAT_AUTH: unsigned */
        frames += finish(fw, RATFW_AUTH_UNSIGNED);
    }
    hm = host_msg(id);
    if (hm == NULL) { /* a host identifier the DBC does not have */
        fw->cnt.rx_errors++;
        drop_partial(L);
        return frames;
    }
    k = (unsigned)(id - hm->first);
    if (k == 0u) {
        if (L->n_have > 0u) {
            fw->cnt.rx_errors++; /* a new message cut the partial one short */
        }
        L->first_id = hm->first;
        L->n_total = hm->n;
        L->n_have = 0u;
        L->age = 0u;
    } else if (L->n_have == 0u || L->first_id != hm->first || L->n_have != k) {
        fw->cnt.rx_errors++; /* out of order (lost, repeated or foreign segment): drop */
        drop_partial(L);
        return frames;
    }
    memset(L->seg[k], 0, 8u);
    memcpy(L->seg[k], &rec[5], dlc);
    L->dlc[k] = dlc;
    L->n_have = (uint8_t)(k + 1u);
    if (L->n_have == L->n_total) {
        if (fw->paired) {
            L->waiting = 1u; /* acts when its RAT_AUTH verifies */
        } else {
            frames += finish(fw, RATFW_AUTH_OK);
        }
    }
    return frames;
}

static size_t can_rx(ratfw_t *fw, const uint8_t *bytes, size_t n)
{
    ratfw_link_can_t *L = &fw->link.can;
    size_t frames = 0u;
    size_t i;
    for (i = 0u; i < n; ++i) {
        L->rec[L->rec_len++] = bytes[i];
        if (L->rec_len == RATFW_CAN_RECORD_LEN) {
            L->rec_len = 0u;
            frames += on_record(fw, L->rec);
        }
    }
    return frames;
}

/* A partial message not completed within RATFW_RX_PARTIAL_FRAMES frames is dropped, as the
   serial parser drops a partial frame; a complete one still waiting for its RAT_AUTH then
   counts as unsigned. */
static size_t can_on_frame(ratfw_t *fw)
{
    ratfw_link_can_t *L = &fw->link.can;
    if (L->n_have == 0u && !L->waiting) {
        return 0u;
    }
    if (L->age < 0xFFu) {
        L->age++;
    }
    if (L->age < (uint8_t)RATFW_RX_PARTIAL_FRAMES) {
        return 0u;
    }
    if (L->waiting) {
        return finish(fw, RATFW_AUTH_UNSIGNED);
    }
    fw->cnt.rx_errors++;
    fw->cnt.rx_timeouts++;
    drop_partial(L);
    return 0u;
}

static void can_send_calib_feet(ratfw_t *fw, const ratfw_msg_calib_feet_t *m)
{
    PACK(0u, RAT_CALIB_FEET_0, rat_calib_feet_0,
         v_.foot_calibration_hash = m->foot_calibration_hash; v_.threshold_0 = m->threshold[0]);
    PACK(1u, RAT_CALIB_FEET_1, rat_calib_feet_1, v_.threshold_1 = m->threshold[1];
         v_.threshold_2 = m->threshold[2]);
    PACK(2u, RAT_CALIB_FEET_2, rat_calib_feet_2, v_.threshold_3 = m->threshold[3];
         v_.result = m->result);
    tx_push(fw, 3u);
}

static void can_send_est_legs(ratfw_t *fw, const ratfw_msg_est_legs_t *m)
{
    const float *c = m->coef;
    PACK(0u, RAT_EST_LEGS_0, rat_est_legs_0, v_.leg_table_hash = m->leg_table_hash;
         v_.coef_0 = c[0]);
    PACK(1u, RAT_EST_LEGS_1, rat_est_legs_1, v_.coef_1 = c[1]; v_.coef_2 = c[2]);
    PACK(2u, RAT_EST_LEGS_2, rat_est_legs_2, v_.coef_3 = c[3]; v_.coef_4 = c[4]);
    PACK(3u, RAT_EST_LEGS_3, rat_est_legs_3, v_.coef_5 = c[5]; v_.coef_6 = c[6]);
    PACK(4u, RAT_EST_LEGS_4, rat_est_legs_4, v_.coef_7 = c[7]; v_.coef_8 = c[8]);
    PACK(5u, RAT_EST_LEGS_5, rat_est_legs_5, v_.coef_9 = c[9]; v_.row = m->row;
         v_.result = m->result);
    tx_push(fw, 6u);
}
RATFW_CAN_SAME(c_legs_tx, ID(RAT_EST_LEGS_5), ID(RAT_EST_LEGS_0) + 5u);

static void can_send_est_servo(ratfw_t *fw, const ratfw_msg_est_servo_t *m)
{
    PACK(0u, RAT_EST_SERVO_0, rat_est_servo_0, v_.servo_model_hash = m->servo_model_hash;
         v_.speed_rad_s = m->model.speed_rad_s);
    PACK(1u, RAT_EST_SERVO_1, rat_est_servo_1, v_.joint_tau_s = m->model.joint_tau_s;
         v_.latency_ticks = m->model.latency_ticks; v_.result = m->result;
         v_.refused = m->refused);
    tx_push(fw, 2u);
}
RATFW_CAN_SAME(c_servo_tx, ID(RAT_EST_SERVO_1), ID(RAT_EST_SERVO_0) + 1u);

/* ---- the ops table ------------------------------------------------------------------------- */

const ratfw_link_ops_t ratfw_link_can = {
    can_init,           can_set_key,          can_freshness,
    can_rx,             can_on_frame,         can_send_heartbeat,
    can_send_info,      can_send_ack,         can_send_config,
    can_send_cluster_state, can_send_tick_telemetry, can_send_hil_servo,
    can_send_statustext, can_send_status,     can_send_calib,
    can_send_calib_imu, can_send_calib_feet, can_send_auto_action,
    can_send_est_legs, can_send_est_servo,
};
