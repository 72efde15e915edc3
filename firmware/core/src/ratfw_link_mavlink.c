/*
 * ratfw_link_mavlink.c - MAVLink 2 transport of the core's logical messages.
 *
 * All framing, CRC (with CRC_EXTRA), packing and unpacking is the code that pymavlink's
 * mavgen generates from firmware/protocol/rat_hil.xml (build/.../mavlink/rat_hil/).  The
 * generated parser is used through mavlink_frame_char_buffer(), the variant of
 * mavlink_parse_char() with caller-supplied buffers, so the parser state lives in the
 * caller's ratfw_t instead of the static per-channel arrays of mavlink_parse_char().
 * Packing uses the *_encode_status() variants for the same reason.
 */
#include <string.h>

#include "ratfw_link_api.h"

#include "rat_hil/mavlink.h"

/* ---- the core's enums must equal the dialect's (compile-time check) ----------------------- */
#define RATFW_SAME(name, a, b) typedef char ratfw_same_##name[((long)(a) == (long)(b)) ? 1 : -1]
RATFW_SAME(proto, RATFW_PROTOCOL_VERSION, RAT_PROTOCOL_VERSION);
RATFW_SAME(st_disarmed, RATFW_STATE_DISARMED, RAT_STATE_DISARMED);
RATFW_SAME(st_armed, RATFW_STATE_ARMED, RAT_STATE_ARMED);
RATFW_SAME(st_running, RATFW_STATE_RUNNING, RAT_STATE_RUNNING);
RATFW_SAME(st_fault, RATFW_STATE_FAULT, RAT_STATE_FAULT);
RATFW_SAME(obs_mean, RATFW_OBS_MEAN, RAT_OBS_MODE_MEAN);
RATFW_SAME(obs_last, RATFW_OBS_LAST, RAT_OBS_MODE_LAST);
RATFW_SAME(obs_est, RATFW_OBS_ESTIMATED, RAT_OBS_MODE_ESTIMATED);
RATFW_SAME(f_late, RATFW_FLAG_LATE, RAT_FLAG_LATE);
RATFW_SAME(f_wd, RATFW_FLAG_WATCHDOG, RAT_FLAG_WATCHDOG);
RATFW_SAME(f_fault, RATFW_FLAG_FAULT, RAT_FLAG_FAULT);
RATFW_SAME(f_rej, RATFW_FLAG_ACTION_REJECTED, RAT_FLAG_ACTION_REJECTED);
RATFW_SAME(f_clamp, RATFW_FLAG_ACTION_CLAMPED, RAT_FLAG_ACTION_CLAMPED);
RATFW_SAME(f_lim, RATFW_FLAG_SERVO_LIMITED, RAT_FLAG_SERVO_LIMITED);
RATFW_SAME(f_lock, RATFW_FLAG_LOCKSTEP, RAT_FLAG_LOCKSTEP);
RATFW_SAME(f_sens, RATFW_FLAG_SENSOR_INVALID, RAT_FLAG_SENSOR_INVALID);
RATFW_SAME(f_seq, RATFW_FLAG_SEQ_GAP, RAT_FLAG_SEQ_GAP);
RATFW_SAME(f_over, RATFW_FLAG_ACTION_OVERWRITTEN, RAT_FLAG_ACTION_OVERWRITTEN);
RATFW_SAME(f_tx, RATFW_FLAG_TX_OVERFLOW, RAT_FLAG_TX_OVERFLOW);
RATFW_SAME(f_hs, RATFW_FLAG_HANDSHAKE, RAT_FLAG_HANDSHAKE);
RATFW_SAME(f_auto, RATFW_FLAG_AUTONOMOUS, RAT_FLAG_AUTONOMOUS);
RATFW_SAME(f_rep, RATFW_FLAG_ACTION_REPEATED, RAT_FLAG_ACTION_REPEATED);
RATFW_SAME(cap_rxto, RATFW_CAP_RX_TIMEOUT, RAT_CAP_RX_TIMEOUT);
RATFW_SAME(cap_slew, RATFW_CAP_ARM_SLEW, RAT_CAP_ARM_SLEW);
RATFW_SAME(cap_est, RATFW_CAP_ESTIMATOR, RAT_CAP_ESTIMATOR);
RATFW_SAME(c_arm, RATFW_CMD_ARM, RAT_CMD_ARM);
RATFW_SAME(c_disarm, RATFW_CMD_DISARM, RAT_CMD_DISARM);
RATFW_SAME(c_clear, RATFW_CMD_CLEAR_FAULT, RAT_CMD_CLEAR_FAULT);
RATFW_SAME(c_fault, RATFW_CMD_FAULT, RAT_CMD_FAULT);
RATFW_SAME(c_getcfg, RATFW_CMD_GET_CONFIG, RAT_CMD_GET_CONFIG);
RATFW_SAME(c_getst, RATFW_CMD_GET_STATUS, RAT_CMD_GET_STATUS);
RATFW_SAME(c_reset, RATFW_CMD_RESET_COUNTERS, RAT_CMD_RESET_COUNTERS);
RATFW_SAME(c_sitl_reset, RATFW_CMD_SITL_RESET, RAT_CMD_SITL_RESET);
RATFW_SAME(c_auto_enter, RATFW_CMD_AUTO_ENTER, RAT_CMD_AUTO_ENTER);
RATFW_SAME(c_auto_leave, RATFW_CMD_AUTO_LEAVE, RAT_CMD_AUTO_LEAVE);
RATFW_SAME(r_ok, RATFW_RESULT_ACCEPTED, RAT_RESULT_ACCEPTED);
RATFW_SAME(r_denied, RATFW_RESULT_DENIED, RAT_RESULT_DENIED);
RATFW_SAME(r_invalid, RATFW_RESULT_INVALID, RAT_RESULT_INVALID);
RATFW_SAME(r_unsup, RATFW_RESULT_UNSUPPORTED, RAT_RESULT_UNSUPPORTED);
RATFW_SAME(r_nohs, RATFW_RESULT_NO_HANDSHAKE, RAT_RESULT_NO_HANDSHAKE);
RATFW_SAME(flt_none, RATFW_FAULT_NONE, RAT_FAULT_NONE);
RATFW_SAME(flt_sensor, RATFW_FAULT_SENSOR, RAT_FAULT_SENSOR);
RATFW_SAME(flt_config, RATFW_FAULT_CONFIG, RAT_FAULT_CONFIG);
RATFW_SAME(flt_host, RATFW_FAULT_HOST, RAT_FAULT_HOST);
RATFW_SAME(cap_lock, RATFW_CAP_LOCKSTEP, RAT_CAP_LOCKSTEP);
RATFW_SAME(cap_tel, RATFW_CAP_TELEMETRY, RAT_CAP_TELEMETRY);
RATFW_SAME(cap_hil, RATFW_CAP_HIL, RAT_CAP_HIL);
RATFW_SAME(cap_cal, RATFW_CAP_CALIBRATION, RAT_CAP_CALIBRATION);
RATFW_SAME(cap_imu_cal, RATFW_CAP_IMU_CALIBRATION, RAT_CAP_IMU_CALIBRATION);
RATFW_SAME(cap_foot_cal, RATFW_CAP_FOOT_CALIBRATION, RAT_CAP_FOOT_CALIBRATION);
RATFW_SAME(cap_est_legs, RATFW_CAP_EST_LEGS, RAT_CAP_EST_LEGS);
RATFW_SAME(cap_est_servo, RATFW_CAP_EST_SERVO, RAT_CAP_EST_SERVO);
RATFW_SAME(legs_terms, sizeof(((mavlink_rat_est_legs_set_t *)0)->coef) / sizeof(float),
           RATFW_EST_LEG_TERMS);
RATFW_SAME(cap_last, RATFW_CAP_OBS_LAST, RAT_CAP_OBS_LAST);
RATFW_SAME(cap_sitl, RATFW_CAP_SITL, RAT_CAP_SITL);
RATFW_SAME(cap_truth, RATFW_CAP_SITL_TRUTH, RAT_CAP_SITL_TRUTH);
RATFW_SAME(cap_policy, RATFW_CAP_POLICY, RAT_CAP_POLICY);
RATFW_SAME(sev_err, RATFW_SEV_ERROR, RAT_SEVERITY_ERROR);
RATFW_SAME(sev_info, RATFW_SEV_INFO, RAT_SEVERITY_INFO);
RATFW_SAME(frame_max, RATFW_LINK_FRAME_MAX, MAVLINK_MAX_PACKET_LEN);
RATFW_SAME(wd_min, RATFW_WATCHDOG_TICKS_MIN, RAT_WATCHDOG_TICKS_MIN);
RATFW_SAME(wd_max, RATFW_WATCHDOG_TICKS_MAX, RAT_WATCHDOG_TICKS_MAX);
RATFW_SAME(wd_default, RATFW_WATCHDOG_TICKS_DEFAULT, RAT_WATCHDOG_TICKS_DEFAULT);
RATFW_SAME(max_delta, RATFW_MAX_DELTA_PER_TICK_MILLI, RAT_MAX_DELTA_PER_TICK_MILLI);
RATFW_SAME(f_paired, RATFW_FLAG_PAIRED, RAT_FLAG_PAIRED);
RATFW_SAME(f_rate, RATFW_FLAG_RATE_LIMITED, RAT_FLAG_RATE_LIMITED);
RATFW_SAME(c_resend, RATFW_CMD_RESEND_STATE, RAT_CMD_RESEND_STATE);
RATFW_SAME(c_signing, RATFW_CMD_SETUP_SIGNING, RAT_CMD_SETUP_SIGNING);
RATFW_SAME(cap_resend, RATFW_CAP_RESEND_STATE, RAT_CAP_RESEND_STATE);
RATFW_SAME(cap_session, RATFW_CAP_SESSION, RAT_CAP_SESSION);
RATFW_SAME(cap_signing, RATFW_CAP_SIGNING, RAT_CAP_SIGNING);
RATFW_SAME(key_len, RATFW_KEY_LEN, MAVLINK_MSG_RAT_SETUP_SIGNING_FIELD_SECRET_KEY_LEN);
#ifdef RATFW_WITH_POLICY
RATFW_SAME(auto_trapped, RATFW_AUTO_TRAPPED, RAT_AUTO_TRAPPED);
RATFW_SAME(auto_fallen, RATFW_AUTO_FALLEN, RAT_AUTO_FALLEN);
RATFW_SAME(auto_nan, RATFW_AUTO_NAN_ACTION, RAT_AUTO_NAN_ACTION);
RATFW_SAME(auto_state, RATFW_AUTO_N_STATE, MAVLINK_MSG_RAT_AUTO_ACTION_FIELD_STATE_LEN);
#endif

RATFW_SAME(node_fw, RATFW_NODE_FIRMWARE, RAT_NODE_FIRMWARE);

/* ---- TX ------------------------------------------------------------------------------------ */

static void send_msg(ratfw_t *fw)
{
    ratfw_link_t *L = &fw->link.mavlink;
    uint16_t len = mavlink_msg_to_send_buffer(L->tx_frame, &L->tx_msg);
    (void)ratfw_core_tx_push(fw, L->tx_frame, (size_t)len);
}

#define RATFW_IDS(fw) (fw)->cfg.system_id, (fw)->cfg.component_id, &(fw)->link.mavlink.tx_status, \
                      &(fw)->link.mavlink.tx_msg

/* The standard HEARTBEAT (id 0, minimal.xml) beside our own, so that generic MAVLink tools
   (mavutil, QGroundControl, MAVProxy) see the robot: a MAV_TYPE_GENERIC vehicle with a
   generic autopilot; base_mode says whether the servos are armed, custom_mode is RAT_STATE.
   Their commands are not ours: refused like any other frame from outside the session. */
static void send_standard_heartbeat(ratfw_t *fw, uint8_t state)
{
    mavlink_heartbeat_t h;
    memset(&h, 0, sizeof h);
    h.type = (uint8_t)MAV_TYPE_GENERIC;
    h.autopilot = (uint8_t)MAV_AUTOPILOT_GENERIC; /* INVALID would make mavutil ignore it */
    h.custom_mode = state;
    if (state == (uint8_t)RATFW_STATE_ARMED || state == (uint8_t)RATFW_STATE_RUNNING) {
        h.base_mode = (uint8_t)(MAV_MODE_FLAG_SAFETY_ARMED | MAV_MODE_FLAG_CUSTOM_MODE_ENABLED);
        h.system_status = (uint8_t)MAV_STATE_ACTIVE;
    } else {
        h.base_mode = (uint8_t)MAV_MODE_FLAG_CUSTOM_MODE_ENABLED;
        h.system_status = state == (uint8_t)RATFW_STATE_FAULT ? (uint8_t)MAV_STATE_CRITICAL
                                                               : (uint8_t)MAV_STATE_STANDBY;
    }
    h.mavlink_version = 3u;
    (void)mavlink_msg_heartbeat_encode_status(RATFW_IDS(fw), &h);
    send_msg(fw);
}

static void mav_send_heartbeat(ratfw_t *fw, const ratfw_msg_heartbeat_t *hb)
{
    mavlink_rat_heartbeat_t m;
    memset(&m, 0, sizeof m);
    m.tick = hb->tick;
    m.flags = hb->flags;
    m.node = (uint8_t)RATFW_NODE_FIRMWARE;
    m.state = hb->state;
    (void)mavlink_msg_rat_heartbeat_encode_status(RATFW_IDS(fw), &m);
    send_msg(fw);
    send_standard_heartbeat(fw, hb->state);
}

static void mav_send_info(ratfw_t *fw, const ratfw_msg_info_t *i)
{
    mavlink_rat_info_t m;
    memset(&m, 0, sizeof m);
    m.nonce = i->nonce;
    m.firmware_version = i->firmware_version;
    m.robot_id = i->robot_id;
    m.capabilities = i->capabilities;
    m.calibration_hash = i->calibration_hash;
    m.tick_hz = i->tick_hz;
    m.protocol_version = i->protocol_version;
    m.watchdog_ticks = i->watchdog_ticks;
    m.servo_count = i->servo_count;
    m.n_step = i->n_step;
    m.obs_mode = i->obs_mode;
    m.state = i->state;
    m.flags = i->flags;
    m.session_nonce = i->session_nonce;
    m.challenge = i->challenge;
    memcpy(m.policy_id, i->policy_id, sizeof m.policy_id);
    (void)mavlink_msg_rat_info_encode_status(RATFW_IDS(fw), &m);
    send_msg(fw);
}

static void mav_send_ack(ratfw_t *fw, const ratfw_msg_ack_t *a)
{
    mavlink_rat_command_ack_t m;
    memset(&m, 0, sizeof m);
    m.tick = a->tick;
    m.flags = a->flags;
    m.command = a->command;
    m.result = a->result;
    m.state = a->state;
    (void)mavlink_msg_rat_command_ack_encode_status(RATFW_IDS(fw), &m);
    send_msg(fw);
}

static void mav_send_config(ratfw_t *fw, const ratfw_config_t *cfg)
{
    mavlink_rat_config_t m;
    memset(&m, 0, sizeof m);
    m.tick_hz = cfg->tick_hz;
    m.watchdog_ticks = cfg->watchdog_ticks;
    m.n_step = cfg->n_step;
    m.obs_mode = cfg->obs_mode;
    m.lockstep = cfg->lockstep;
    m.telemetry = cfg->telemetry;
    m.hil = cfg->hil;
    m.arm_slew_us = cfg->arm_slew_us;
    (void)mavlink_msg_rat_config_encode_status(RATFW_IDS(fw), &m);
    send_msg(fw);
}

static void mav_send_cluster_state(ratfw_t *fw, const ratfw_cluster_state_t *cs)
{
    mavlink_rat_cluster_state_t m;
    memset(&m, 0, sizeof m);
    m.cluster_id = cs->cluster_id;
    m.tick = cs->tick;
    memcpy(m.vel, cs->vel, sizeof m.vel);
    memcpy(m.gyro, cs->gyro, sizeof m.gyro);
    memcpy(m.quat, cs->quat, sizeof m.quat);
    m.flags = cs->flags;
    m.n_air = cs->n_air;
    m.contacts = cs->contacts;
    m.n_ticks = cs->n_ticks;
    (void)mavlink_msg_rat_cluster_state_encode_status(RATFW_IDS(fw), &m);
    send_msg(fw);
}

static void mav_send_tick_telemetry(ratfw_t *fw, const ratfw_sensor_sample_t *s,
                                    const ratfw_servo_out_t *out)
{
    mavlink_rat_tick_telemetry_t m;
    memset(&m, 0, sizeof m);
    m.tick = out->tick;
    m.cluster_id = out->cluster_id;
    memcpy(m.acc, s->acc, sizeof m.acc);
    memcpy(m.gyro, s->gyro, sizeof m.gyro);
    memcpy(m.vel, s->vel, sizeof m.vel);
    memcpy(m.quat, s->quat, sizeof m.quat);
    memcpy(m.foot_force, s->foot_force, sizeof m.foot_force);
    memcpy(m.servo_us, out->pulse_us, sizeof m.servo_us);
    m.flags = out->flags;
    m.contacts = s->contacts;
    m.tick_in_cluster = out->tick_in_cluster;
    m.state = out->state;
    (void)mavlink_msg_rat_tick_telemetry_encode_status(RATFW_IDS(fw), &m);
    send_msg(fw);
}

static void mav_send_hil_servo(ratfw_t *fw, const ratfw_servo_out_t *out, uint32_t hil_tick)
{
    mavlink_rat_hil_servo_t m;
    memset(&m, 0, sizeof m);
    m.tick = out->tick;
    m.hil_tick = hil_tick;
    m.cluster_id = out->cluster_id;
    memcpy(m.servo_us, out->pulse_us, sizeof m.servo_us);
    m.flags = out->flags;
    m.state = out->state;
    (void)mavlink_msg_rat_hil_servo_encode_status(RATFW_IDS(fw), &m);
    send_msg(fw);
}

static void mav_send_statustext(ratfw_t *fw, uint32_t tick, uint8_t severity, const char *text)
{
    mavlink_rat_statustext_t m;
    size_t i;
    memset(&m, 0, sizeof m);
    m.tick = tick;
    m.severity = severity;
    for (i = 0u; i < sizeof m.text && text[i] != '\0'; ++i) {
        m.text[i] = text[i];
    }
    (void)mavlink_msg_rat_statustext_encode_status(RATFW_IDS(fw), &m);
    send_msg(fw);
}

static void mav_send_status(ratfw_t *fw, const ratfw_msg_status_t *st)
{
    mavlink_rat_status_t m;
    const ratfw_counters_t *c = &st->cnt;
    memset(&m, 0, sizeof m);
    m.tick = st->tick;
    m.rx_frames = c->rx_frames;
    m.rx_errors = c->rx_errors;
    m.seq_skipped = c->seq_skipped;
    m.seq_repeated = c->seq_repeated;
    m.late_clusters = c->late_clusters;
    m.rejected_actions = c->rejected_actions;
    m.tx_dropped = c->tx_dropped;
    m.flags = st->flags;
    m.watchdog_trips = (uint16_t)(c->watchdog_trips > 0xFFFFu ? 0xFFFFu : c->watchdog_trips);
    m.state = st->state;
    m.fault = st->fault;
    m.rx_timeouts = c->rx_timeouts;
    m.repeated_actions = c->repeated_actions;
    m.rx_unsigned = c->rx_unsigned;
    m.rx_bad_signature = c->rx_bad_signature;
    m.rx_replayed = c->rx_replayed;
    m.rx_foreign = c->rx_foreign;
    m.no_session = c->no_session;
    m.rate_limited = c->rate_limited;
    m.sessions = c->sessions;
    m.unsigned_stops = c->unsigned_stops;
    m.rx_future = c->rx_future;
    (void)mavlink_msg_rat_status_encode_status(RATFW_IDS(fw), &m);
    send_msg(fw);
}

static void mav_send_calib(ratfw_t *fw, const ratfw_msg_calib_t *c)
{
    mavlink_rat_calib_t m;
    memset(&m, 0, sizeof m);
    m.calibration_hash = c->calibration_hash;
    m.centre_us = c->cal.centre_us;
    m.us_per_rad = c->cal.us_per_rad;
    m.min_rad = c->cal.min_rad;
    m.max_rad = c->cal.max_rad;
    m.min_us = c->cal.min_us;
    m.max_us = c->cal.max_us;
    m.direction = c->cal.direction;
    m.servo = c->servo;
    m.result = c->result;
    (void)mavlink_msg_rat_calib_encode_status(RATFW_IDS(fw), &m);
    send_msg(fw);
}

static void mav_send_calib_imu(ratfw_t *fw, const ratfw_msg_calib_imu_t *c)
{
    mavlink_rat_calib_imu_t m;
    memset(&m, 0, sizeof m);
    m.imu_calibration_hash = c->imu_calibration_hash;
    memcpy(m.gyro_bias, c->v.gyro_bias, sizeof m.gyro_bias);
    memcpy(m.acc_offset, c->v.acc_offset, sizeof m.acc_offset);
    memcpy(m.acc_scale, c->v.acc_scale, sizeof m.acc_scale);
    memcpy(m.mounting, c->v.mounting, sizeof m.mounting);
    m.result = c->result;
    (void)mavlink_msg_rat_calib_imu_encode_status(RATFW_IDS(fw), &m);
    send_msg(fw);
}

static void mav_send_calib_feet(ratfw_t *fw, const ratfw_msg_calib_feet_t *c)
{
    mavlink_rat_calib_feet_t m;
    memset(&m, 0, sizeof m);
    m.foot_calibration_hash = c->foot_calibration_hash;
    memcpy(m.threshold, c->threshold, sizeof m.threshold);
    m.result = c->result;
    (void)mavlink_msg_rat_calib_feet_encode_status(RATFW_IDS(fw), &m);
    send_msg(fw);
}

static void mav_send_est_legs(ratfw_t *fw, const ratfw_msg_est_legs_t *c)
{
    mavlink_rat_est_legs_t m;
    memset(&m, 0, sizeof m);
    m.leg_table_hash = c->leg_table_hash;
    memcpy(m.coef, c->coef, sizeof m.coef);
    m.row = c->row;
    m.result = c->result;
    (void)mavlink_msg_rat_est_legs_encode_status(RATFW_IDS(fw), &m);
    send_msg(fw);
}

static void mav_send_est_servo(ratfw_t *fw, const ratfw_msg_est_servo_t *c)
{
    mavlink_rat_est_servo_t m;
    memset(&m, 0, sizeof m);
    m.servo_model_hash = c->servo_model_hash;
    m.speed_rad_s = c->model.speed_rad_s;
    m.joint_tau_s = c->model.joint_tau_s;
    m.latency_ticks = c->model.latency_ticks;
    m.result = c->result;
    m.refused = c->refused;
    (void)mavlink_msg_rat_est_servo_encode_status(RATFW_IDS(fw), &m);
    send_msg(fw);
}

static void mav_send_auto_action(ratfw_t *fw, const ratfw_msg_auto_action_t *a)
{
    mavlink_rat_auto_action_t m;
    memset(&m, 0, sizeof m);
    m.cluster_id = a->cluster_id;
    m.tick = a->tick;
    m.steps = a->steps;
    memcpy(m.state, a->state, sizeof m.state);
    memcpy(m.action, a->action, sizeof m.action);
    m.flags = a->flags;
    (void)mavlink_msg_rat_auto_action_encode_status(RATFW_IDS(fw), &m);
    send_msg(fw);
}

/* ---- RX ------------------------------------------------------------------------------------ */

static void mav_init(ratfw_t *fw)
{
    ratfw_link_t *L = &fw->link.mavlink;
    memset(L, 0, sizeof *L);
    L->rx_status.parse_state = MAVLINK_PARSE_STATE_IDLE;
    L->tx_status.parse_state = MAVLINK_PARSE_STATE_IDLE;
}

/* Returns 1 if the frame repeats the previous host frame's sequence number. */
static int track_seq(ratfw_t *fw, uint8_t seq)
{
    ratfw_link_t *L = &fw->link.mavlink;
    int repeated = 0;
    if (L->have_seq) {
        uint8_t expected = (uint8_t)(L->last_seq + 1u);
        if (seq == L->last_seq) {
            ratfw_core_on_seq_event(fw, 0u, 1u);
            repeated = 1;
        } else if (seq != expected) {
            ratfw_core_on_seq_event(fw, (uint32_t)(uint8_t)(seq - expected), 0u);
        }
    }
    L->last_seq = seq;
    L->have_seq = 1u;
    return repeated;
}

/* The core set fw->key / fw->paired: the library's check verifies with a copy. */
static void mav_set_key(ratfw_t *fw, uint64_t timestamp)
{
    ratfw_link_t *L = &fw->link.mavlink;
    memcpy(L->signing.secret_key, fw->key, RATFW_KEY_LEN);
    L->signing.timestamp = timestamp;
    L->signing.flags = 0u; /* verify only: our own frames go out unsigned */
    L->signing.accept_unsigned_callback = NULL;
    memset(&L->streams, 0, sizeof L->streams);
}

static uint64_t mav_freshness(const ratfw_t *fw)
{
    return fw->link.mavlink.signing.timestamp;
}

/* A hello carrying the current challenge (decoded: the payload may sit unaligned). */
static int challenge_hello(const ratfw_t *fw, const mavlink_message_t *msg)
{
    mavlink_rat_hello_t h;
    if (msg->msgid != MAVLINK_MSG_ID_RAT_HELLO) {
        return 0;
    }
    mavlink_msg_rat_hello_decode(msg, &h);
    return h.nonce == ratfw_core_challenge(fw);
}

/* Is the frame authentic? Unpaired: every frame is. Paired: it must carry a signature made
   with our key (the MAVLink C library's SHA-256 check) and a timestamp newer than the last
   one of its stream (sysid, compid, link id). A stream the firmware has not seen since boot
   must also be newer than the newest timestamp seen at all (the library alone would accept
   one up to a minute old: a replay right after a reboot). A timestamp more than
   RATFW_SIGNING_FUTURE_WINDOW ahead of the newest is refused and not adopted (one frame from a
   host whose clock jumped would otherwise refuse every later frame of the owner as a replay),
   unless the frame is a hello with the current challenge: that is fresh by the challenge (a
   robot that was off for a week). The core counts the verdict only where a frame is refused:
   read-only requests and stops do not need to be authentic. */
static enum ratfw_auth authenticate(ratfw_t *fw, const mavlink_message_t *msg,
                                    ratfw_sender_t *from)
{
    ratfw_link_t *L = &fw->link.mavlink;
    from->sysid = msg->sysid;
    from->compid = msg->compid;
    from->is_signed = (uint8_t)((msg->incompat_flags & MAVLINK_IFLAG_SIGNED) != 0u);
    from->link_id = from->is_signed ? msg->signature[0] : 0u;
    from->authentic = 0u;
    if (!fw->paired) {
        from->authentic = 1u;
        return RATFW_AUTH_OK;
    }
    if (!from->is_signed) {
        return RATFW_AUTH_UNSIGNED;
    }
    {
        uint64_t ts = 0u;
        uint64_t newest = L->signing.timestamp; /* before the check moves it */
        uint8_t before[6] = {0u, 0u, 0u, 0u, 0u, 0u}; /* the known stream's last timestamp */
        uint16_t i, at = 0u;
        int known = 0;
        for (i = 0u; i < 6u; ++i) {
            ts |= (uint64_t)msg->signature[1u + i] << (8u * i);
        }
        for (i = 0u; i < L->streams.num_signing_streams && i < MAVLINK_MAX_SIGNING_STREAMS; ++i) {
            const struct __mavlink_signing_stream *st = &L->streams.stream[i];
            if (st->sysid == msg->sysid && st->compid == msg->compid &&
                st->link_id == from->link_id) {
                known = 1;
                at = i;
                memcpy(before, st->timestamp_bytes, sizeof before);
            }
        }
        if (!mavlink_signature_check(&L->signing, &L->streams, msg)) {
            return L->signing.last_status == MAVLINK_SIGNING_STATUS_BAD_SIGNATURE
                       ? RATFW_AUTH_BAD_SIGNATURE
                       : RATFW_AUTH_REPLAY;
        }
        if (!known && ts <= newest) {
            /* correctly signed but not newer than what this firmware already saw */
            L->streams.num_signing_streams--; /* forget the stream the check just added */
            return RATFW_AUTH_REPLAY;
        }
        if (ts > newest + (uint64_t)RATFW_SIGNING_FUTURE_WINDOW && !challenge_hello(fw, msg)) {
            /* undo what the check adopted: the newest, and the stream's timestamp */
            L->signing.timestamp = newest;
            if (known) {
                memcpy(L->streams.stream[at].timestamp_bytes, before, sizeof before);
            } else {
                L->streams.num_signing_streams--;
            }
            return RATFW_AUTH_FUTURE;
        }
    }
    from->authentic = 1u;
    return RATFW_AUTH_OK;
}

/* The core's name of a host message, and the argument its admission rules look at. */
static enum ratfw_msg msg_of(const mavlink_message_t *msg, uint8_t *arg)
{
    *arg = 0u;
    switch (msg->msgid) {
    case MAVLINK_MSG_ID_RAT_HEARTBEAT:
        return RATFW_MSG_HEARTBEAT;
    case MAVLINK_MSG_ID_RAT_HELLO:
        return RATFW_MSG_HELLO;
    case MAVLINK_MSG_ID_RAT_SETUP_SIGNING:
        return RATFW_MSG_SETUP_SIGNING;
    case MAVLINK_MSG_ID_RAT_COMMAND:
        *arg = mavlink_msg_rat_command_get_command(msg);
        return RATFW_MSG_COMMAND;
    case MAVLINK_MSG_ID_RAT_CONFIG_SET:
        return RATFW_MSG_CONFIG_SET;
    case MAVLINK_MSG_ID_RAT_ACTION:
        return RATFW_MSG_ACTION;
    case MAVLINK_MSG_ID_RAT_HIL_SENSOR:
        return RATFW_MSG_HIL_SENSOR;
    case MAVLINK_MSG_ID_RAT_CALIB_GET:
        return RATFW_MSG_CALIB_GET;
    case MAVLINK_MSG_ID_RAT_CALIB_SET:
        *arg = mavlink_msg_rat_calib_set_get_servo(msg);
        return RATFW_MSG_CALIB_SET;
    case MAVLINK_MSG_ID_RAT_CALIB_IMU_SET:
        return RATFW_MSG_CALIB_IMU_SET;
    case MAVLINK_MSG_ID_RAT_CALIB_FEET_SET:
        return RATFW_MSG_CALIB_FEET_SET;
    case MAVLINK_MSG_ID_RAT_EST_LEGS_SET:
        *arg = mavlink_msg_rat_est_legs_set_get_row(msg);
        return RATFW_MSG_EST_LEGS_SET;
    case MAVLINK_MSG_ID_RAT_EST_SERVO_SET:
        return RATFW_MSG_EST_SERVO_SET;
    default:
        return RATFW_MSG_OTHER;
    }
}

static void handle_frame(ratfw_t *fw, const mavlink_message_t *msg)
{
    int repeated = 0;
    int admit;
    uint8_t arg;
    ratfw_sender_t from;
    enum ratfw_msg which;
    enum ratfw_auth auth;
    if (msg->sysid == fw->cfg.system_id) { /* our own system id is an echo */
        fw->cnt.rx_ignored++;
        return;
    }
    fw->cnt.rx_frames++;
    if (msg->msgid == MAVLINK_MSG_ID_HEARTBEAT) { /* a generic MAVLink node: nothing to do */
        fw->cnt.rx_ignored++;
        return;
    }
    auth = authenticate(fw, msg, &from);
    which = msg_of(msg, &arg);
    if (which == RATFW_MSG_HELLO && (auth == RATFW_AUTH_REPLAY || auth == RATFW_AUTH_FUTURE)) {
        /* where the robot's clock is, in s since 2015 (a host whose clock jumped signs
           from there with its key) */
        ratfw_core_on_stale_hello(fw, auth, (uint32_t)(mav_freshness(fw) / 100000u), " s");
    }
    admit = ratfw_core_admit(fw, which, arg, auth, &from);
    if (admit == (int)RATFW_ADMIT_REFUSED) {
        return;
    }
    if (admit == (int)RATFW_ADMIT_HOST) {
        repeated = track_seq(fw, msg->seq);
    }

    switch (msg->msgid) {
    case MAVLINK_MSG_ID_RAT_HEARTBEAT:
        break;
    case MAVLINK_MSG_ID_RAT_HELLO: {
        mavlink_rat_hello_t m;
        mavlink_msg_rat_hello_decode(msg, &m);
        ratfw_core_on_hello(fw, m.protocol_version, m.nonce, &from);
        if (ratfw_core_from_host(fw, &from)) { /* a new session: its first sequence number */
            fw->link.mavlink.have_seq = 0u;
            (void)track_seq(fw, msg->seq);
        }
        break;
    }
    case MAVLINK_MSG_ID_RAT_SETUP_SIGNING: {
        mavlink_rat_setup_signing_t m;
        mavlink_msg_rat_setup_signing_decode(msg, &m);
        ratfw_core_on_setup_signing(fw, m.secret_key, m.initial_timestamp, &from);
        break;
    }
    case MAVLINK_MSG_ID_RAT_COMMAND: {
        mavlink_rat_command_t m;
        mavlink_msg_rat_command_decode(msg, &m);
        ratfw_core_on_command(fw, m.command, m.param);
        break;
    }
    case MAVLINK_MSG_ID_RAT_CONFIG_SET: {
        mavlink_rat_config_set_t m;
        ratfw_config_t c = fw->cfg;
        mavlink_msg_rat_config_set_decode(msg, &m);
        c.watchdog_ticks = m.watchdog_ticks;
        c.n_step = m.n_step;
        c.obs_mode = m.obs_mode;
        c.lockstep = m.lockstep;
        c.telemetry = m.telemetry;
        c.hil = m.hil;
        c.arm_slew_us = m.arm_slew_us;
        ratfw_core_on_config_set(fw, &c);
        break;
    }
    case MAVLINK_MSG_ID_RAT_ACTION: {
        mavlink_rat_action_t m;
        mavlink_msg_rat_action_decode(msg, &m);
        ratfw_core_on_action(fw, m.cluster_id, m.action, repeated);
        break;
    }
    case MAVLINK_MSG_ID_RAT_HIL_SENSOR: {
        mavlink_rat_hil_sensor_t m;
        ratfw_sensor_sample_t s;
        mavlink_msg_rat_hil_sensor_decode(msg, &m);
        memcpy(s.acc, m.acc, sizeof s.acc);
        memcpy(s.gyro, m.gyro, sizeof s.gyro);
        memcpy(s.vel, m.vel, sizeof s.vel);
        memcpy(s.quat, m.quat, sizeof s.quat);
        memcpy(s.foot_force, m.foot_force, sizeof s.foot_force);
        s.contacts = m.contacts;
        ratfw_core_on_hil_sensor(fw, &s, m.tick);
        break;
    }
    case MAVLINK_MSG_ID_RAT_CALIB_GET: {
        mavlink_rat_calib_get_t m;
        mavlink_msg_rat_calib_get_decode(msg, &m);
        ratfw_core_on_calib_get(fw, m.servo);
        break;
    }
    case MAVLINK_MSG_ID_RAT_CALIB_SET: {
        mavlink_rat_calib_set_t m;
        ratfw_servo_cal_t cal;
        mavlink_msg_rat_calib_set_decode(msg, &m);
        cal.centre_us = m.centre_us;
        cal.us_per_rad = m.us_per_rad;
        cal.min_rad = m.min_rad;
        cal.max_rad = m.max_rad;
        cal.min_us = m.min_us;
        cal.max_us = m.max_us;
        cal.direction = m.direction;
        ratfw_core_on_calib_set(fw, m.servo, &cal);
        break;
    }
    case MAVLINK_MSG_ID_RAT_CALIB_IMU_SET: {
        mavlink_rat_calib_imu_set_t m;
        ratfw_imu_cal_values_t v;
        mavlink_msg_rat_calib_imu_set_decode(msg, &m);
        memcpy(v.gyro_bias, m.gyro_bias, sizeof v.gyro_bias);
        memcpy(v.acc_offset, m.acc_offset, sizeof v.acc_offset);
        memcpy(v.acc_scale, m.acc_scale, sizeof v.acc_scale);
        memcpy(v.mounting, m.mounting, sizeof v.mounting);
        ratfw_core_on_calib_imu_set(fw, &v);
        break;
    }
    case MAVLINK_MSG_ID_RAT_CALIB_FEET_SET: {
        mavlink_rat_calib_feet_set_t m;
        float t[RATFW_N_FEET];
        mavlink_msg_rat_calib_feet_set_decode(msg, &m);
        memcpy(t, m.threshold, sizeof t);
        ratfw_core_on_calib_feet_set(fw, t);
        break;
    }
    case MAVLINK_MSG_ID_RAT_EST_LEGS_SET: {
        mavlink_rat_est_legs_set_t m;
        float c[RATFW_EST_LEG_TERMS];
        mavlink_msg_rat_est_legs_set_decode(msg, &m);
        memcpy(c, m.coef, sizeof c);
        ratfw_core_on_est_legs_set(fw, m.row, c);
        break;
    }
    case MAVLINK_MSG_ID_RAT_EST_SERVO_SET: {
        mavlink_rat_est_servo_set_t m;
        ratfw_est_servo_model_t model;
        mavlink_msg_rat_est_servo_set_decode(msg, &m);
        memset(&model, 0, sizeof model);
        model.speed_rad_s = m.speed_rad_s;
        model.joint_tau_s = m.joint_tau_s;
        model.latency_ticks = m.latency_ticks;
        ratfw_core_on_est_servo_set(fw, &model);
        break;
    }
    default:
        /* a firmware-to-host message sent to us: valid frame, nothing to do */
        break;
    }
}

static int is_start_byte(uint8_t c)
{
    return c == (uint8_t)MAVLINK_STX || c == (uint8_t)MAVLINK_STX_MAVLINK1;
}

/* The frame in cand[] failed: parse again everything after its start byte, before the
   bytes still waiting in requeue[]. */
static void requeue_candidate(ratfw_link_t *L)
{
    uint16_t j = 1u;
    uint16_t k, rest;
    while (j < L->cand_len && !is_start_byte(L->cand[j])) {
        ++j;
    }
    k = (uint16_t)(L->cand_len - j);
    rest = (uint16_t)(L->requeue_len - L->requeue_pos);
    if ((uint32_t)k + rest > (uint32_t)RATFW_LINK_FRAME_MAX) { /* cannot happen; stay bounded */
        k = (uint16_t)(RATFW_LINK_FRAME_MAX - rest);
    }
    memmove(&L->requeue[k], &L->requeue[L->requeue_pos], rest);
    memcpy(L->requeue, &L->cand[j], k);
    L->requeue_pos = 0u;
    L->requeue_len = (uint16_t)(k + rest);
}

static void parse_byte(ratfw_t *fw, uint8_t c, size_t *frames)
{
    ratfw_link_t *L = &fw->link.mavlink;
    uint8_t r;
    if (L->cand_len == 0u) {
        L->cand_age = 0u; /* a new candidate starts now */
    }
    if (L->cand_len < (uint16_t)RATFW_LINK_FRAME_MAX) {
        L->cand[L->cand_len++] = c;
    }
    r = mavlink_frame_char_buffer(&L->rx_work, &L->rx_status, c, &L->rx_msg, NULL);
    if (r == MAVLINK_FRAMING_OK) {
        L->cand_len = 0u;
        ++*frames;
        handle_frame(fw, &L->rx_msg);
        return;
    }
    if (r != MAVLINK_FRAMING_INCOMPLETE || L->rx_status.parse_state == MAVLINK_PARSE_STATE_IDLE ||
        L->rx_status.parse_state == MAVLINK_PARSE_STATE_UNINIT) {
        if (r != MAVLINK_FRAMING_INCOMPLETE || L->cand_len > 1u) {
            fw->cnt.rx_errors++;
            L->rx_status.parse_state = MAVLINK_PARSE_STATE_IDLE;
            requeue_candidate(L);
        }
        L->cand_len = 0u;
    }
}

static size_t mav_rx(ratfw_t *fw, const uint8_t *bytes, size_t n)
{
    ratfw_link_t *L = &fw->link.mavlink;
    size_t frames = 0u;
    size_t i = 0u;
    for (;;) {
        uint8_t c;
        if (L->requeue_pos < L->requeue_len) {
            c = L->requeue[L->requeue_pos++];
            if (L->requeue_pos == L->requeue_len) {
                L->requeue_pos = 0u;
                L->requeue_len = 0u;
            }
        } else if (i < n) {
            c = bytes[i++];
        } else {
            break;
        }
        parse_byte(fw, c, &frames);
    }
    return frames;
}

/* Offset of the first start byte after cand[0] at which a complete, valid frame lies inside
   the unfinished candidate, or 0. A real frame never contains a whole other valid frame (CRC
   with CRC_EXTRA over a known message id), so finding one proves the candidate is garbage (a
   fake start byte, perhaps one of a burst). The shadow parse uses the packing scratch as its
   buffer (nothing is being packed during a frame's receive bookkeeping). */
static uint16_t later_frame_start(ratfw_link_t *L)
{
    uint16_t j, k;
    for (j = 1u; j < L->cand_len; ++j) {
        mavlink_status_t st;
        if (!is_start_byte(L->cand[j])) {
            continue;
        }
        memset(&st, 0, sizeof st);
        st.parse_state = MAVLINK_PARSE_STATE_IDLE;
        for (k = j; k < L->cand_len; ++k) {
            uint8_t r = mavlink_frame_char_buffer(&L->tx_msg, &st, L->cand[k], NULL, NULL);
            if (r == MAVLINK_FRAMING_OK) {
                return j;
            }
            if (r != MAVLINK_FRAMING_INCOMPLETE || st.parse_state == MAVLINK_PARSE_STATE_IDLE) {
                break;
            }
        }
    }
    return 0u;
}

static size_t mav_on_frame(ratfw_t *fw)
{
    ratfw_link_t *L = &fw->link.mavlink;
    uint16_t j;
    if (L->cand_len == 0u) {
        return 0u; /* idle: nothing half-received */
    }
    j = later_frame_start(L);
    if (j > 0u) {
        /* drop the garbage before the good frame now, not one timeout per fake start byte */
        uint16_t rest = (uint16_t)(L->requeue_len - L->requeue_pos);
        uint16_t n = (uint16_t)(L->cand_len - j);
        if ((uint32_t)n + rest > (uint32_t)RATFW_LINK_FRAME_MAX) { /* cannot happen: stay bounded */
            n = (uint16_t)(RATFW_LINK_FRAME_MAX - rest);
        }
        fw->cnt.rx_errors++;
        L->rx_status.parse_state = MAVLINK_PARSE_STATE_IDLE;
        memmove(&L->requeue[n], &L->requeue[L->requeue_pos], rest);
        memcpy(L->requeue, &L->cand[j], n);
        L->requeue_pos = 0u;
        L->requeue_len = (uint16_t)(n + rest);
        L->cand_len = 0u;
        return mav_rx(fw, L->cand, 0u);
    }
    if (L->cand_age < 0xFFu) {
        L->cand_age++;
    }
    if (L->cand_age < (uint8_t)RATFW_RX_PARTIAL_FRAMES) {
        return 0u;
    }
    /* The frame has not completed within about one tick: a garbage start byte (perhaps with a
       large length byte) or a frame cut short. Drop it and parse its bytes again, so that a
       good frame it swallowed is recovered now instead of when enough bytes have arrived. */
    fw->cnt.rx_errors++;
    fw->cnt.rx_timeouts++;
    L->rx_status.parse_state = MAVLINK_PARSE_STATE_IDLE;
    requeue_candidate(L);
    L->cand_len = 0u;
    return mav_rx(fw, L->cand, 0u);
}

/* ---- the ops table ------------------------------------------------------------------------- */

const ratfw_link_ops_t ratfw_link_mavlink = {
    mav_init,           mav_set_key,          mav_freshness,
    mav_rx,             mav_on_frame,         mav_send_heartbeat,
    mav_send_info,      mav_send_ack,         mav_send_config,
    mav_send_cluster_state, mav_send_tick_telemetry, mav_send_hil_servo,
    mav_send_statustext, mav_send_status,     mav_send_calib,
    mav_send_calib_imu, mav_send_calib_feet, mav_send_auto_action,
    mav_send_est_legs, mav_send_est_servo,
};
