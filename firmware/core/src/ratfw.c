/*
 * ratfw.c - firmware core: state machine, cluster timing, watchdog, logical messages, TX ring.
 * Transport-independent: it fills the logical messages and decides which received ones act;
 * the transport in fw->link_ops (ratfw_link_api.h) makes and parses the frames.
 */
#include <math.h>
#include <string.h>

#include "ratfw_link_api.h"

#ifdef RATFW_WITH_POLICY
#include "policy.h"
#if RATFW_POLICY_OBS_MODE_MEAN
#define RATFW_AUTO_OBS_MODE ((uint8_t)RATFW_OBS_MEAN)
#elif defined(RATFW_POLICY_OBS_MODE_ESTIMATED) && RATFW_POLICY_OBS_MODE_ESTIMATED
#define RATFW_AUTO_OBS_MODE ((uint8_t)RATFW_OBS_ESTIMATED)
#else
#define RATFW_AUTO_OBS_MODE ((uint8_t)RATFW_OBS_LAST)
#endif
#endif

/* ---- small helpers ------------------------------------------------------------------------ */

static uint32_t heartbeat_period(const ratfw_t *fw)
{
    float p = floorf(fw->cfg.tick_hz + 0.5f);
    if (!(p >= 1.0f)) {
        return 1u;
    }
    if (p > 100000.0f) {
        return 100000u;
    }
    return (uint32_t)p;
}

static uint16_t watchdog_ticks_from_ms(uint32_t ms, float tick_hz)
{
    /* ceil(ms * tick_hz / 1000), with a little slack so that 250 ms at 60 Hz is 15, not 16 */
    float t = ceilf((float)ms * tick_hz / 1000.0f - 1e-3f);
    if (!(t >= 1.0f)) {
        return 1u;
    }
    if (t > 65535.0f) {
        return 65535u;
    }
    return (uint16_t)t;
}

static int runtime_config_valid(const ratfw_config_t *c)
{
    return c->n_step >= RATFW_N_STEP_MIN && c->n_step <= RATFW_N_STEP_MAX &&
           c->obs_mode <= (uint8_t)RATFW_OBS_ESTIMATED && c->lockstep <= 1u && c->telemetry <= 1u &&
           c->hil <= 1u;
}

/* A watchdog the link may set: the range, or 0 (off) in a debug build only. */
static int watchdog_settable(uint16_t ticks)
{
#ifdef RATFW_ALLOW_WATCHDOG_OFF
    if (ticks == 0u) {
        return 1;
    }
#endif
    return ticks >= RATFW_WATCHDOG_TICKS_MIN && ticks <= RATFW_WATCHDOG_TICKS_MAX;
}

static int config_valid(const ratfw_config_t *c)
{
    return isfinite(c->tick_hz) && c->tick_hz >= 1.0f && c->tick_hz <= 10000.0f &&
           runtime_config_valid(c);
}

static int sample_finite(const ratfw_sensor_sample_t *s)
{
    uint32_t i;
    for (i = 0u; i < 3u; ++i) {
        if (!isfinite(s->acc[i]) || !isfinite(s->gyro[i]) || !isfinite(s->vel[i])) {
            return 0;
        }
    }
    for (i = 0u; i < 4u; ++i) {
        if (!isfinite(s->quat[i]) || !isfinite(s->foot_force[i])) {
            return 0;
        }
    }
    return 1;
}

/* Append text / a decimal number to a bounded string buffer. */
static uint32_t str_put(char *buf, uint32_t pos, uint32_t cap, const char *s)
{
    while (*s != '\0' && pos + 1u < cap) {
        buf[pos++] = *s++;
    }
    buf[pos] = '\0';
    return pos;
}

static uint32_t str_put_u32(char *buf, uint32_t pos, uint32_t cap, uint32_t v)
{
    char tmp[11];
    uint32_t n = 0u;
    do {
        tmp[n++] = (char)('0' + (char)(v % 10u));
        v /= 10u;
    } while (v != 0u && n < sizeof tmp);
    while (n > 0u && pos + 1u < cap) {
        buf[pos++] = tmp[--n];
    }
    buf[pos] = '\0';
    return pos;
}

static int armed_or_running(const ratfw_t *fw)
{
    return fw->state == (uint8_t)RATFW_STATE_ARMED || fw->state == (uint8_t)RATFW_STATE_RUNNING;
}

/* ---- what the core sends: it fills the logical message, the transport frames it ---------- */

static void send_heartbeat(ratfw_t *fw)
{
    ratfw_msg_heartbeat_t m;
    memset(&m, 0, sizeof m);
    m.tick = fw->tick;
    m.flags = ratfw_flags(fw);
    m.state = fw->state;
    fw->link_ops->send_heartbeat(fw, &m);
}

static void send_info(ratfw_t *fw, uint32_t nonce)
{
    ratfw_msg_info_t m;
    const char *id = ratfw_policy_id();
    size_t i;
    memset(&m, 0, sizeof m);
    m.nonce = nonce;
    m.firmware_version = (uint32_t)RATFW_VERSION_U32;
    m.robot_id = fw->cfg.robot_id;
    m.capabilities = ratfw_capabilities(fw);
    m.calibration_hash = ratfw_calibration_hash(fw);
    m.tick_hz = fw->cfg.tick_hz;
    m.protocol_version = (uint16_t)RATFW_PROTOCOL_VERSION;
    m.watchdog_ticks = fw->cfg.watchdog_ticks;
    m.servo_count = (uint8_t)RATFW_N_SERVOS;
    m.n_step = fw->cfg.n_step;
    m.obs_mode = fw->cfg.obs_mode;
    m.state = fw->state;
    m.flags = ratfw_flags(fw);
    m.session_nonce = fw->session.open ? fw->session.nonce : 0u;
    m.challenge = fw->challenge;
    for (i = 0u; i < sizeof m.policy_id && id[i] != '\0'; ++i) {
        m.policy_id[i] = id[i];
    }
    fw->link_ops->send_info(fw, &m);
}

static void send_ack(ratfw_t *fw, uint8_t command, uint8_t result)
{
    ratfw_msg_ack_t m;
    memset(&m, 0, sizeof m);
    m.tick = fw->tick;
    m.flags = ratfw_flags(fw);
    m.command = command;
    m.result = result;
    m.state = fw->state;
    fw->link_ops->send_ack(fw, &m);
}

static void send_config(ratfw_t *fw)
{
    fw->link_ops->send_config(fw, &fw->cfg);
}

static void send_cluster_state(ratfw_t *fw, const ratfw_cluster_state_t *cs)
{
    fw->link_ops->send_cluster_state(fw, cs);
}

static void send_tick_telemetry(ratfw_t *fw, const ratfw_sensor_sample_t *s,
                                const ratfw_servo_out_t *out)
{
    fw->link_ops->send_tick_telemetry(fw, s, out);
}

static void send_hil_servo(ratfw_t *fw, const ratfw_servo_out_t *out, uint32_t hil_tick)
{
    fw->link_ops->send_hil_servo(fw, out, hil_tick);
}

static void send_statustext(ratfw_t *fw, uint8_t severity, const char *text)
{
    fw->link_ops->send_statustext(fw, fw->tick, severity, text);
}

static void send_status(ratfw_t *fw)
{
    ratfw_msg_status_t m;
    memset(&m, 0, sizeof m);
    m.tick = fw->tick;
    m.flags = ratfw_flags(fw);
    m.state = fw->state;
    m.fault = fw->fault;
    m.cnt = fw->cnt;
    fw->link_ops->send_status(fw, &m);
}

static void send_calib(ratfw_t *fw, uint8_t servo, uint8_t result)
{
    ratfw_msg_calib_t m;
    const ratfw_servo_cal_t *cal = ratfw_calibration(fw, servo);
    memset(&m, 0, sizeof m);
    m.calibration_hash = ratfw_calibration_hash(fw);
    if (cal != NULL) {
        m.cal = *cal;
    }
    m.servo = servo;
    m.result = result;
    fw->link_ops->send_calib(fw, &m);
}

static void send_calib_imu(ratfw_t *fw, uint8_t result)
{
    ratfw_msg_calib_imu_t m;
    memset(&m, 0, sizeof m);
    m.imu_calibration_hash = ratfw_imu_calibration_hash(fw);
    m.v = *ratfw_imu_calibration(fw);
    m.result = result;
    fw->link_ops->send_calib_imu(fw, &m);
}

static void send_calib_feet(ratfw_t *fw, uint8_t result)
{
    ratfw_msg_calib_feet_t m;
    memset(&m, 0, sizeof m);
    m.foot_calibration_hash = ratfw_foot_calibration_hash(fw);
    memcpy(m.threshold, fw->foot_cal.threshold, sizeof m.threshold);
    m.result = result;
    fw->link_ops->send_calib_feet(fw, &m);
}

/* ---- the foot calibration ------------------------------------------------------------- */
int ratfw_foot_cal_valid(const float threshold[RATFW_N_FEET])
{
    uint32_t k;
    if (threshold == NULL) {
        return 0;
    }
    for (k = 0u; k < RATFW_N_FEET; ++k) {
        float t = threshold[k];
        if (!isnan(t) && !(fabsf(t) <= RATFW_FOOT_THRESHOLD_MAX)) { /* also refuses inf */
            return 0;
        }
    }
    return 1;
}

uint32_t ratfw_foot_cal_hash(const float threshold[RATFW_N_FEET])
{
    uint8_t b[RATFW_N_FEET * 4u];
    uint32_t k;
    for (k = 0u; k < RATFW_N_FEET; ++k) {
        uint32_t u = 0x7FC00000u; /* one NaN, whatever its payload */
        if (!isnan(threshold[k])) {
            memcpy(&u, &threshold[k], sizeof u);
        }
        b[4u * k] = (uint8_t)(u & 0xFFu);
        b[4u * k + 1u] = (uint8_t)((u >> 8) & 0xFFu);
        b[4u * k + 2u] = (uint8_t)((u >> 16) & 0xFFu);
        b[4u * k + 3u] = (uint8_t)((u >> 24) & 0xFFu);
    }
    return ratfw_fnv1a(RATFW_FNV1A_BASIS, b, (uint32_t)sizeof b);
}

static void foot_cal_default(ratfw_foot_cal_t *c)
{
    uint32_t k;
    for (k = 0u; k < RATFW_N_FEET; ++k) {
        c->threshold[k] = NAN;
    }
    c->mask = 0u;
}

/* The contact bits of a valid sample: the port's, each calibrated foot's from its reading. */
static uint8_t foot_contacts(const ratfw_foot_cal_t *c, const ratfw_sensor_sample_t *s)
{
    uint8_t bits = (uint8_t)(s->contacts & RATFW_FEET_MASK);
    uint32_t k;
    if (c->mask == 0u) {
        return bits; /* uncalibrated: bitwise the port's */
    }
    for (k = 0u; k < RATFW_N_FEET; ++k) {
        uint8_t bit = (uint8_t)(1u << k);
        if (c->mask & bit) {
            bits = (uint8_t)(s->foot_force[k] > c->threshold[k] ? (bits | bit)
                                                                 : (bits & ~bit));
        }
    }
    return bits;
}

#ifdef RATFW_WITH_POLICY
static void send_auto_action(ratfw_t *fw, const ratfw_cluster_state_t *cs,
                             const float state[23], const float action[RATFW_N_SERVOS],
                             uint8_t flags, uint32_t steps)
{
    ratfw_msg_auto_action_t m;
    memset(&m, 0, sizeof m);
    m.cluster_id = cs->cluster_id;
    m.tick = cs->tick;
    m.steps = steps;
    m.state = state;
    m.action = action;
    m.flags = flags;
    fw->link_ops->send_auto_action(fw, &m);
}
#endif

/* ---- outputs ------------------------------------------------------------------------------ */

/* The outputs follow the targets at once, unless they are slewing after an arm. */
static void outputs_follow(ratfw_t *fw)
{
    if (!fw->slewing) {
        memcpy(fw->cur_pulse, fw->tgt_pulse, sizeof fw->cur_pulse);
        memcpy(fw->cur_angle, fw->tgt_angle, sizeof fw->cur_angle);
    }
}

/* Off is never slewed. The pulses of the outputs when they were last on are kept: an arm
   with a slew starts from them (the servos were last commanded there). */
static void outputs_off(ratfw_t *fw)
{
    uint32_t i;
    for (i = 0u; i < RATFW_N_SERVOS; ++i) {
        if (fw->cur_pulse[i] != 0u) {
            fw->last_on_pulse[i] = fw->cur_pulse[i];
        }
        fw->tgt_pulse[i] = 0u;
        fw->tgt_angle[i] = 0.0f;
    }
    fw->slewing = 0u;
    outputs_follow(fw);
}

static void outputs_neutral(ratfw_t *fw)
{
    uint32_t i;
    for (i = 0u; i < RATFW_N_SERVOS; ++i) {
        fw->tgt_pulse[i] = ratfw_servo_neutral_us(&fw->cal[i]);
        fw->tgt_angle[i] = 0.0f;
    }
    outputs_follow(fw);
}

/* Arm slew: start from the last commanded pulses (within the servo's limits) instead of
   jumping to neutral. */
static void slew_start(ratfw_t *fw)
{
    uint32_t i;
    if (fw->cfg.arm_slew_us == 0u) {
        return;
    }
    for (i = 0u; i < RATFW_N_SERVOS; ++i) {
        const ratfw_servo_cal_t *c = &fw->cal[i];
        uint16_t us = fw->last_on_pulse[i];
        if (us == 0u) { /* never on since boot: nothing better known than neutral */
            us = fw->tgt_pulse[i];
        }
        us = us < c->min_us ? c->min_us : us > c->max_us ? c->max_us : us;
        fw->cur_pulse[i] = us;
        fw->cur_angle[i] = ratfw_servo_us_to_angle(c, (float)us);
        if (us != fw->tgt_pulse[i]) {
            fw->slewing = 1u;
        }
    }
}

/* One consumed tick of the slew: every output moves towards its target by at most
   arm_slew_us; the slew ends when all have arrived. */
static void slew_step(ratfw_t *fw)
{
    uint32_t i;
    int32_t step = (int32_t)fw->cfg.arm_slew_us;
    uint8_t moving = 0u;
    if (!fw->slewing) {
        return;
    }
    for (i = 0u; i < RATFW_N_SERVOS; ++i) {
        int32_t d = (int32_t)fw->tgt_pulse[i] - (int32_t)fw->cur_pulse[i];
        d = d > step ? step : d < -step ? -step : d;
        fw->cur_pulse[i] = (uint16_t)((int32_t)fw->cur_pulse[i] + d);
        if (fw->cur_pulse[i] == fw->tgt_pulse[i]) {
            fw->cur_angle[i] = fw->tgt_angle[i];
        } else {
            fw->cur_angle[i] = ratfw_servo_us_to_angle(&fw->cal[i], (float)fw->cur_pulse[i]);
            moving = 1u;
        }
    }
    fw->slewing = moving;
}

static void fill_out(ratfw_t *fw, uint8_t tick_in_cluster)
{
    ratfw_servo_out_t *o = &fw->out;
    memcpy(o->pulse_us, fw->cur_pulse, sizeof o->pulse_us);
    memcpy(o->angle_rad, fw->cur_angle, sizeof o->angle_rad);
    o->tick = fw->tick + 1u;
    o->cluster_id = fw->action_id;
    o->flags = (uint16_t)(ratfw_flags(fw) | fw->action_flags | fw->event_flags);
    o->state = fw->state;
    o->enabled = (uint8_t)(armed_or_running(fw) ? 1u : 0u);
    o->tick_in_cluster = tick_in_cluster;
}

/* ---- state changes ------------------------------------------------------------------------ */

static void drop_run(ratfw_t *fw)
{
    fw->auto_mode = 0u;
    fw->pend_auto = 0u;
    fw->cur_auto = 0u;
    fw->pend = 0u;
    fw->pend_rejected = 0u;
    fw->have_action = 0u;
    fw->action_flags = 0u;
    fw->tick_clustered = 0u;
    ratfw_cluster_begin(&fw->cluster);
}

static void do_disarm(ratfw_t *fw)
{
    fw->state = (uint8_t)RATFW_STATE_DISARMED;
    outputs_off(fw);
    drop_run(fw);
}

/* The part of the configuration a host may change (RAT_CONFIG_SET) taken from src: a new
   host configuration, or the port's boot configuration when a session ends. */
static void take_runtime_config(ratfw_t *fw, const ratfw_config_t *src)
{
    fw->cfg.n_step = src->n_step;
    fw->cfg.obs_mode = src->obs_mode;
    fw->cfg.lockstep = src->lockstep;
    fw->cfg.telemetry = src->telemetry;
    fw->cfg.hil = src->hil;
    fw->cfg.watchdog_ticks = src->watchdog_ticks;
    fw->cfg.arm_slew_us = src->arm_slew_us;
    ratfw_cluster_init(&fw->cluster, fw->cfg.obs_mode);
}

/* Close the session: nothing of it survives into the next one (the runtime configuration
   returns to the port's, a pending SITL reset and the last cluster state are dropped). The
   robot is disarmed unless it is in FAULT (which stays until cleared in a new session). */
static void end_session(ratfw_t *fw)
{
    if (armed_or_running(fw)) {
        do_disarm(fw);
    }
    memset(&fw->session, 0, sizeof fw->session);
    take_runtime_config(fw, &fw->boot_cfg);
    fw->sitl_reset = 0u;
    fw->hil_pending = 0u;
    memset(&fw->last_cluster, 0, sizeof fw->last_cluster);
}

static void open_session(ratfw_t *fw, uint32_t nonce, uint8_t sysid, uint8_t compid,
                         uint8_t link_id)
{
    end_session(fw);
    fw->session.open = 1u;
    fw->session.nonce = nonce;
    fw->session.sysid = sysid;
    fw->session.compid = compid;
    fw->session.link_id = link_id;
    fw->since_rx = 0u;
    fw->cnt.sessions++;
}

/* The session challenge: splitmix64 over the port's entropy (ratfw_set_entropy). It need not
   be secret (only the key holder can sign a hello with it), only never repeat: a new value
   per session, and per boot from fresh entropy. 0 is never drawn (it means "none"). */
static void draw_challenge(ratfw_t *fw)
{
    do {
        uint64_t z = (fw->rng += 0x9E3779B97F4A7C15ull);
        z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
        z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
        z ^= z >> 31;
        fw->challenge = (uint32_t)(z >> 32) ^ (uint32_t)z;
    } while (fw->challenge == 0u);
}

static void do_fault(ratfw_t *fw, uint8_t code, const char *why)
{
    char text[50];
    uint32_t p;
    end_session(fw);
    fw->state = (uint8_t)RATFW_STATE_FAULT;
    fw->fault = code;
    outputs_off(fw);
    drop_run(fw);
    p = str_put(text, 0u, sizeof text, "fault: ");
    (void)str_put(text, p, sizeof text, why);
    send_statustext(fw, (uint8_t)RATFW_SEV_ERROR, text);
    send_status(fw);
}

static void do_arm(ratfw_t *fw)
{
    uint32_t i;
    fw->state = (uint8_t)RATFW_STATE_ARMED;
    fw->fault = (uint8_t)RATFW_FAULT_NONE;
    fw->latched_flags = 0u;
    fw->event_flags = 0u;
    fw->since_rx = 0u;
    fw->invalid_run = 0u;
    fw->action_id = 0u;
    for (i = 0u; i < RATFW_N_SERVOS; ++i) {
        fw->action[i] = 0.0f;
    }
    memset(&fw->last_cluster, 0, sizeof fw->last_cluster);
    drop_run(fw);
    ratfw_cluster_reset(&fw->cluster);
    fw->slewing = 0u;
    outputs_neutral(fw);
    slew_start(fw);
}

static void watchdog_trip(ratfw_t *fw)
{
    char text[50];
    uint32_t p;
    fw->cnt.watchdog_trips++;
    fw->latched_flags = (uint16_t)(fw->latched_flags | RATFW_FLAG_WATCHDOG);
    end_session(fw); /* disarms: the host is gone, a new one must say hello */
    p = str_put(text, 0u, sizeof text, "watchdog: no host frame for ");
    p = str_put_u32(text, p, sizeof text, fw->since_rx);
    (void)str_put(text, p, sizeof text, " ticks, disarmed");
    send_statustext(fw, (uint8_t)RATFW_SEV_ERROR, text);
    send_status(fw);
    send_heartbeat(fw);
}

/* The firmware's own limits on a host action, whatever the host checked: each value clamped
   to [-1, 1], then to within RATFW_MAX_DELTA_PER_TICK_MILLI / 1000 * n_step of the action
   executed before (neutral after an arm). The calibration's angle and pulse limits follow in
   ratfw_servo_map. The on-board policy is firmware code and is not limited here. */
static uint16_t limit_host_action(ratfw_t *fw, float action[RATFW_N_SERVOS])
{
    const float d = (float)RATFW_MAX_DELTA_PER_TICK_MILLI / 1000.0f * (float)fw->cfg.n_step;
    uint16_t flags = 0u;
    uint32_t i;
    for (i = 0u; i < RATFW_N_SERVOS; ++i) {
        float prev = fw->action[i]; /* executed before: neutral (0) after an arm */
        float a = action[i];
        float lo = prev - d, hi = prev + d;
        if (a < -1.0f || a > 1.0f) {
            a = a < -1.0f ? -1.0f : 1.0f;
            flags = (uint16_t)(flags | RATFW_FLAG_ACTION_CLAMPED);
        }
        if (a < lo || a > hi) {
            a = a < lo ? lo : hi;
            flags = (uint16_t)(flags | RATFW_FLAG_RATE_LIMITED);
        }
        action[i] = a;
    }
    if (flags & RATFW_FLAG_RATE_LIMITED) {
        fw->cnt.rate_limited++;
    }
    return flags;
}

/* Take the pending action at a cluster boundary. */
static void take_action(ratfw_t *fw)
{
    uint16_t flags = 0u;
    uint32_t i;
    if (fw->pend_rejected) {
        flags = (uint16_t)(flags | RATFW_FLAG_ACTION_REJECTED);
    } else {
        if (!fw->pend_auto) {
            flags = (uint16_t)(flags | limit_host_action(fw, fw->pend_action));
        }
        memcpy(fw->action, fw->pend_action, sizeof fw->action);
    }
    if (!fw->have_action) {
        /* the episode's first cluster (the neutral reset cluster, robot standing): the
           estimator calibrates on its ticks; yaw 0 is the heading now */
        ratfw_est_reset(&fw->est);
    }
    fw->action_id = fw->pend_id;
    fw->cur_auto = fw->pend_auto;
#ifdef RATFW_WITH_POLICY
    if (fw->cur_auto && fw->autonomous.first) {
        fw->cluster.n_air = 0u; /* the reset cluster starts an episode, as RatEnv.reset */
    }
#endif
    fw->pend = 0u;
    fw->pend_auto = 0u;
    fw->pend_rejected = 0u;
    for (i = 0u; i < RATFW_N_SERVOS; ++i) {
        uint32_t bits =
            ratfw_servo_map(&fw->cal[i], fw->action[i], &fw->tgt_angle[i], &fw->tgt_pulse[i]);
        if (bits & RATFW_MAP_ACTION_CLAMPED) {
            flags = (uint16_t)(flags | RATFW_FLAG_ACTION_CLAMPED);
        }
        if (bits & RATFW_MAP_LIMITED) {
            flags = (uint16_t)(flags | RATFW_FLAG_SERVO_LIMITED);
        }
    }
    fw->action_flags = flags;
    fw->have_action = 1u;
    outputs_follow(fw);
}

/* No action at a free-running boundary: re-execute the current one and flag it. */
static void hold_action(ratfw_t *fw)
{
    fw->action_flags = (uint16_t)(RATFW_FLAG_LATE |
                                  (fw->action_flags & (RATFW_FLAG_ACTION_CLAMPED |
                                                       RATFW_FLAG_SERVO_LIMITED)));
    fw->cnt.late_clusters++;
}

/* ---- autonomous mode (on-board policy) ------------------------------------------------------ */

#ifdef RATFW_WITH_POLICY
/* Make an action the pending one on the policy's behalf. */
static void pend_onboard(ratfw_t *fw, uint32_t cluster_id, const float action[RATFW_N_SERVOS])
{
    memcpy(fw->pend_action, action, sizeof fw->pend_action);
    fw->pend_id = cluster_id;
    fw->pend_rejected = 0u;
    fw->pend_auto = 1u;
    fw->pend = 1u;
}

static int auto_enter(ratfw_t *fw)
{
    static const float zero[RATFW_N_SERVOS] = {0.0f, 0.0f, 0.0f, 0.0f, 0.0f, 0.0f, 0.0f, 0.0f};
    char text[50];
    uint32_t p;
    const char *why = NULL;
    uint32_t have = 0u, want = 0u;
    if (!armed_or_running(fw)) {
        return (int)RATFW_RESULT_DENIED;
    }
    if (fw->cfg.lockstep) {
        why = "auto: refused, needs free running (lockstep 1)";
    } else if (fw->cfg.n_step != (uint8_t)RATFW_POLICY_N_STEP) {
        why = "auto: refused, n_step ";
        have = fw->cfg.n_step;
        want = (uint32_t)RATFW_POLICY_N_STEP;
    } else if (fw->cfg.obs_mode != RATFW_AUTO_OBS_MODE) {
        why = "auto: refused, obs_mode ";
        have = fw->cfg.obs_mode;
        want = RATFW_AUTO_OBS_MODE;
    } else if (fabsf(fw->cfg.tick_hz - RATFW_POLICY_TICK_HZ) > 1e-4f * RATFW_POLICY_TICK_HZ) {
        why = "auto: refused, tick_hz ";
        have = (uint32_t)(fw->cfg.tick_hz + 0.5f);
        want = (uint32_t)(RATFW_POLICY_TICK_HZ + 0.5f);
    }
    if (why != NULL) {
        p = str_put(text, 0u, sizeof text, why);
        if (have != want) { /* "n_step 3, policy 5" */
            p = str_put_u32(text, p, sizeof text, have);
            p = str_put(text, p, sizeof text, ", policy ");
            (void)str_put_u32(text, p, sizeof text, want);
        }
        send_statustext(fw, (uint8_t)RATFW_SEV_ERROR, text);
        return (int)RATFW_RESULT_INVALID;
    }
    if (fw->auto_mode) {
        return (int)RATFW_RESULT_ACCEPTED;
    }
    fw->auto_mode = 1u;
    ratfw_auto_reset(&fw->autonomous);
    if (fw->pend) { /* a host action waiting for the boundary gives way to the reset cluster */
        fw->cnt.overwritten_actions++;
    }
    /* the episode's neutral reset cluster (s_0 has a = 0 and r = 0), then the policy */
    pend_onboard(fw, fw->have_action ? fw->action_id + 1u : 0u, zero);
    p = str_put(text, 0u, sizeof text, "auto: on-board policy ");
    (void)str_put(text, p, sizeof text, RATFW_POLICY_ID);
    send_statustext(fw, (uint8_t)RATFW_SEV_INFO, text);
    return (int)RATFW_RESULT_ACCEPTED;
}

/* A cluster executed by the on-board policy closed: the policy's next step. */
static void auto_after_cluster(ratfw_t *fw)
{
    float next[RATFW_N_SERVOS];
    const ratfw_cluster_state_t *cs = &fw->last_cluster;
    unsigned f = ratfw_auto_step(&fw->autonomous, cs, next);
    fw->cnt.auto_steps++;
    send_auto_action(fw, cs, fw->autonomous.state, next, (uint8_t)f,
                                fw->autonomous.steps);
    if (f & (RATFW_AUTO_FALLEN | RATFW_AUTO_TRAPPED)) {
        end_session(fw); /* disarms */
        send_statustext(fw, (uint8_t)RATFW_SEV_WARNING,
                                   (f & RATFW_AUTO_FALLEN) ? "auto: fallen, disarmed"
                                                           : "auto: trapped, disarmed");
        send_status(fw);
        return;
    }
    if (f & RATFW_AUTO_NAN_ACTION) {
        fw->cnt.auto_nan++;
        fw->event_flags = (uint16_t)(fw->event_flags | RATFW_FLAG_ACTION_REJECTED);
    }
    pend_onboard(fw, cs->cluster_id + 1u, next);
}
#endif

/* ---- lifecycle ---------------------------------------------------------------------------- */

void ratfw_config_default(ratfw_config_t *cfg)
{
    memset(cfg, 0, sizeof *cfg);
    cfg->tick_hz = RATFW_TICK_HZ_DEFAULT;
    cfg->robot_id = 0u;
    cfg->n_step = (uint8_t)RATFW_N_STEP_DEFAULT;
    cfg->obs_mode = (uint8_t)RATFW_OBS_MEAN;
    cfg->lockstep = 0u;
    cfg->telemetry = 0u;
    cfg->hil = 0u;
    cfg->system_id = (uint8_t)RATFW_SYSTEM_ID_DEFAULT;
    cfg->component_id = (uint8_t)RATFW_COMPONENT_ID_DEFAULT;
    cfg->watchdog_ticks = watchdog_ticks_from_ms(RATFW_WATCHDOG_MS_DEFAULT, cfg->tick_hz);
}

int ratfw_init_link(ratfw_t *fw, const ratfw_config_t *cfg, const ratfw_link_ops_t *link)
{
    ratfw_config_t c;
    uint32_t i;
    int result = (int)RATFW_RESULT_ACCEPTED;
    if (fw == NULL || link == NULL) {
        return (int)RATFW_RESULT_INVALID;
    }
    if (cfg != NULL) {
        c = *cfg;
    } else {
        ratfw_config_default(&c);
    }
    if (!config_valid(&c)) {
        ratfw_config_default(&c);
        result = (int)RATFW_RESULT_INVALID;
    }
    memset(fw, 0, sizeof *fw);
    c.port_caps &= (uint32_t)RATFW_PORT_CAPS_MASK;
    fw->cfg = c;
    fw->boot_cfg = c;
    for (i = 0u; i < RATFW_N_SERVOS; ++i) {
        ratfw_servo_cal_default(&fw->cal[i]);
    }
    ratfw_imu_cal_default(&fw->imu_cal);
    foot_cal_default(&fw->foot_cal);
    ratfw_cluster_init(&fw->cluster, c.obs_mode);
    ratfw_est_init(&fw->est, c.tick_hz);
    fw->last_sample.quat[0] = 1.0f;
    fw->state = (uint8_t)RATFW_STATE_DISARMED;
    fw->hb_countdown = 1u; /* first heartbeat with the first frame */
    outputs_off(fw);
    fill_out(fw, 0u);
    fw->link_ops = link;
    fw->link_ops->init(fw);
    draw_challenge(fw); /* the same after every boot until the port gives entropy */
    return result;
}

int ratfw_set_link(ratfw_t *fw, const ratfw_link_ops_t *link)
{
    uint64_t freshness;
    if (fw == NULL || link == NULL) {
        return (int)RATFW_RESULT_INVALID;
    }
    if (armed_or_running(fw)) {
        return (int)RATFW_RESULT_DENIED;
    }
    end_session(fw);
    freshness = fw->link_ops->freshness(fw);
    fw->link_ops = link;
    link->init(fw);
    link->set_key(fw, freshness);
    return (int)RATFW_RESULT_ACCEPTED;
}

size_t ratfw_sizeof(void)
{
    return sizeof(ratfw_t);
}

/* ---- the tick ----------------------------------------------------------------------------- */

int ratfw_tick_begin(ratfw_t *fw, ratfw_servo_out_t *out)
{
    uint8_t tic = 0u;
    if (fw == NULL || out == NULL || fw->tick_open) {
        return (int)RATFW_STEP_ERROR;
    }
    fw->calls++;
    /* Wall-time frames: all but the lockstep ticks inside a cluster, which run as fast as the
       SITL's physics (the host waits for the cluster state and is not silent then). Only they
       age a partial frame and count towards the watchdog. */
    if (!(fw->cfg.lockstep && fw->state == (uint8_t)RATFW_STATE_RUNNING && fw->cluster.k > 0u)) {
        (void)fw->link_ops->on_frame(fw); /* a stale partial frame: drop it, re-parse its bytes */
        if (fw->since_rx < 0xFFFFFFFFu) {
            fw->since_rx++;
        }
    }
    if (fw->cfg.watchdog_ticks != 0u && armed_or_running(fw) &&
        fw->since_rx >= (uint32_t)fw->cfg.watchdog_ticks) {
        watchdog_trip(fw);
    } else if (fw->session.open && fw->since_rx >= RATFW_SESSION_IDLE_FRAMES &&
               !armed_or_running(fw)) {
        end_session(fw); /* link loss while disarmed */
    }
    if (fw->hb_countdown <= 1u) {
        fw->hb_countdown = heartbeat_period(fw);
        send_heartbeat(fw);
        send_status(fw);
    } else {
        fw->hb_countdown--;
    }

    fw->tick_clustered = 0u;
    if (fw->state == (uint8_t)RATFW_STATE_ARMED) {
        if (fw->pend) {
            fw->state = (uint8_t)RATFW_STATE_RUNNING;
        } else if (fw->cfg.lockstep) {
            fill_out(fw, 0u);
            *out = fw->out;
            return (int)RATFW_STEP_WAITING;
        }
    }
    if (fw->state == (uint8_t)RATFW_STATE_RUNNING) {
        if (fw->cluster.k == 0u) {
            if (fw->pend) {
                take_action(fw);
            } else if (fw->cfg.lockstep) {
                fill_out(fw, 0u);
                *out = fw->out;
                return (int)RATFW_STEP_WAITING;
            } else {
                hold_action(fw);
            }
        }
        fw->tick_clustered = 1u;
        tic = (uint8_t)(fw->cluster.k + 1u);
    }
    slew_step(fw);
    fill_out(fw, tic);
    *out = fw->out;
    fw->tick_open = 1u;
    return (int)RATFW_STEP_OPEN;
}

int ratfw_tick_end(ratfw_t *fw, const ratfw_sensor_sample_t *in)
{
    int result = (int)RATFW_STEP_IDLE;
    if (fw == NULL || !fw->tick_open) {
        return (int)RATFW_STEP_ERROR;
    }
    fw->tick_open = 0u;
    if (in != NULL && sample_finite(in)) {
        fw->last_sample = *in;
        fw->last_sample.contacts = foot_contacts(&fw->foot_cal, in);
        fw->invalid_run = 0u;
    } else {
        fw->cnt.invalid_samples++;
        fw->event_flags = (uint16_t)(fw->event_flags | RATFW_FLAG_SENSOR_INVALID);
        if (fw->invalid_run < 0xFFu) {
            fw->invalid_run++;
        }
        if (fw->invalid_run >= RATFW_SENSOR_FAULT_TICKS && armed_or_running(fw)) {
            do_fault(fw, (uint8_t)RATFW_FAULT_SENSOR, "invalid sensor samples");
        }
    }
    fw->tick++;
    if (fw->tick_clustered && fw->state == (uint8_t)RATFW_STATE_RUNNING) {
        const ratfw_sensor_sample_t *s = &fw->last_sample;
        float acc[3], gyro[3];
        /* the IMU calibration corrects what the estimator sees (the telemetry keeps the raw
           reading, which rat-hil calibrate measures); the other observation modes keep the
           sample's own acc/gyro/vel/quat (the SITL's exact twin values) */
        ratfw_imu_cal_apply(&fw->imu_cal, s->acc, s->gyro, acc, gyro);
        ratfw_est_step(&fw->est, acc, gyro, s->contacts, fw->out.angle_rad, &fw->est_out);
        if (fw->cfg.obs_mode == (uint8_t)RATFW_OBS_ESTIMATED) {
            const ratfw_est_out_t *o = &fw->est_out;
            ratfw_cluster_add(&fw->cluster, o->vel, o->gyro, o->quat, s->contacts);
        } else {
            ratfw_cluster_add(&fw->cluster, s->vel, s->gyro, s->quat, s->contacts);
        }
        if (fw->cluster.k >= (uint32_t)fw->cfg.n_step) {
            /* what happened in this cluster; status-only bits (lockstep, handshake) are not
               repeated here, they are in RAT_STATUS / RAT_HEARTBEAT */
            uint16_t flags = (uint16_t)((ratfw_flags(fw) & (RATFW_FLAG_WATCHDOG | RATFW_FLAG_FAULT)) |
                                        fw->action_flags | fw->event_flags);
            (void)ratfw_cluster_close(&fw->cluster, fw->action_id, flags, &fw->last_cluster);
            fw->last_cluster.tick = fw->tick;
            fw->event_flags = 0u;
            fw->cnt.clusters++;
            send_cluster_state(fw, &fw->last_cluster);
#ifdef RATFW_WITH_POLICY
            if (fw->auto_mode && fw->cur_auto) {
                auto_after_cluster(fw);
            }
#endif
            result = (int)RATFW_STEP_CLUSTER_DONE;
        } else {
            result = (int)RATFW_STEP_TICK;
        }
    }
    fw->tick_clustered = 0u;
    if (fw->cfg.telemetry) {
        send_tick_telemetry(fw, &fw->last_sample, &fw->out);
    }
    if (fw->cfg.hil) {
        send_hil_servo(fw, &fw->out, fw->hil_used_tick);
    }
    return result;
}

int ratfw_step(ratfw_t *fw, const ratfw_sensor_sample_t *in, ratfw_servo_out_t *out)
{
    int r = ratfw_tick_begin(fw, out);
    if (r != (int)RATFW_STEP_OPEN) {
        return r;
    }
    fw->hil_used_tick = 0u;
    return ratfw_tick_end(fw, in);
}

int ratfw_step_hil(ratfw_t *fw, ratfw_servo_out_t *out)
{
    ratfw_sensor_sample_t s;
    int r;
    if (fw == NULL || out == NULL) {
        return (int)RATFW_STEP_ERROR;
    }
    if (!fw->hil_pending) {
        return (int)RATFW_STEP_NO_SAMPLE;
    }
    r = ratfw_tick_begin(fw, out);
    if (r != (int)RATFW_STEP_OPEN) {
        return r;
    }
    s = fw->hil_sample;
    fw->hil_used_tick = fw->hil_tick;
    fw->hil_pending = 0u;
    return ratfw_tick_end(fw, &s);
}

/* ---- link --------------------------------------------------------------------------------- */

size_t ratfw_rx(ratfw_t *fw, const uint8_t *bytes, size_t n)
{
    if (fw == NULL || bytes == NULL) {
        return 0u;
    }
    return fw->link_ops->rx(fw, bytes, n);
}

size_t ratfw_tx_pending(const ratfw_t *fw)
{
    return fw == NULL ? 0u : (size_t)(fw->tx_head - fw->tx_tail);
}

int ratfw_core_tx_push(ratfw_t *fw, const uint8_t *frame, size_t len)
{
    size_t free_bytes = (size_t)RATFW_TX_RING_SIZE - ratfw_tx_pending(fw);
    size_t i;
    if (len > free_bytes) {
        fw->cnt.tx_dropped++;
        fw->event_flags = (uint16_t)(fw->event_flags | RATFW_FLAG_TX_OVERFLOW);
        return -1;
    }
    for (i = 0u; i < len; ++i) {
        fw->tx_ring[(fw->tx_head + (uint32_t)i) & (RATFW_TX_RING_SIZE - 1u)] = frame[i];
    }
    fw->tx_head += (uint32_t)len;
    fw->cnt.tx_frames++;
    return 0;
}

size_t ratfw_tx_pop(ratfw_t *fw, uint8_t *buf, size_t cap)
{
    size_t n, i;
    if (fw == NULL || buf == NULL) {
        return 0u;
    }
    n = ratfw_tx_pending(fw);
    if (n > cap) {
        n = cap;
    }
    for (i = 0u; i < n; ++i) {
        buf[i] = fw->tx_ring[(fw->tx_tail + (uint32_t)i) & (RATFW_TX_RING_SIZE - 1u)];
    }
    fw->tx_tail += (uint32_t)n;
    return n;
}

/* ---- logical messages --------------------------------------------------------------------- */

int ratfw_hello(ratfw_t *fw, uint16_t protocol_version)
{
    if (protocol_version == (uint16_t)RATFW_PROTOCOL_VERSION) {
        open_session(fw, 0u, 0u, 0u, 0u);
        return (int)RATFW_RESULT_ACCEPTED;
    }
    end_session(fw);
    return (int)RATFW_RESULT_INVALID;
}

void ratfw_session_end(ratfw_t *fw)
{
    if (fw != NULL) {
        end_session(fw);
    }
}

int ratfw_session_open(const ratfw_t *fw)
{
    return fw != NULL && fw->session.open;
}

int ratfw_command(ratfw_t *fw, uint8_t cmd)
{
    return ratfw_command_param(fw, cmd, 0u);
}

int ratfw_command_param(ratfw_t *fw, uint8_t cmd, uint32_t param)
{
    switch (cmd) {
    case RATFW_CMD_ARM:
        if (fw->state == (uint8_t)RATFW_STATE_FAULT || fw->state == (uint8_t)RATFW_STATE_RUNNING) {
            return (int)RATFW_RESULT_DENIED;
        }
        if (!fw->session.open) {
            return (int)RATFW_RESULT_NO_HANDSHAKE;
        }
        if (fw->state == (uint8_t)RATFW_STATE_DISARMED) {
            do_arm(fw);
            send_statustext(fw, (uint8_t)RATFW_SEV_INFO, "armed");
        }
        return (int)RATFW_RESULT_ACCEPTED;
    case RATFW_CMD_DISARM:
        if (fw->state == (uint8_t)RATFW_STATE_FAULT) {
            return (int)RATFW_RESULT_DENIED;
        }
        if (fw->state != (uint8_t)RATFW_STATE_DISARMED) {
            do_disarm(fw);
            send_statustext(fw, (uint8_t)RATFW_SEV_INFO, "disarmed");
        }
        end_session(fw); /* a disarm ends the session */
        return (int)RATFW_RESULT_ACCEPTED;
    case RATFW_CMD_CLEAR_FAULT:
        if (fw->state == (uint8_t)RATFW_STATE_FAULT) {
            fw->state = (uint8_t)RATFW_STATE_DISARMED;
            fw->fault = (uint8_t)RATFW_FAULT_NONE;
            outputs_off(fw);
            send_statustext(fw, (uint8_t)RATFW_SEV_INFO, "fault cleared");
        }
        return (int)RATFW_RESULT_ACCEPTED;
    case RATFW_CMD_FAULT:
        do_fault(fw, (uint8_t)RATFW_FAULT_HOST, "requested by host");
        return (int)RATFW_RESULT_ACCEPTED;
    case RATFW_CMD_GET_CONFIG:
    case RATFW_CMD_GET_STATUS:
        return (int)RATFW_RESULT_ACCEPTED;
    case RATFW_CMD_RESEND_STATE:
        return fw->last_cluster.n_ticks > 0u ? (int)RATFW_RESULT_ACCEPTED
                                             : (int)RATFW_RESULT_DENIED;
    case RATFW_CMD_RESET_COUNTERS:
        memset(&fw->cnt, 0, sizeof fw->cnt);
        return (int)RATFW_RESULT_ACCEPTED;
    case RATFW_CMD_AUTO_ENTER:
#ifdef RATFW_WITH_POLICY
        return auto_enter(fw);
#else
        return (int)RATFW_RESULT_UNSUPPORTED;
#endif
    case RATFW_CMD_AUTO_LEAVE:
        if (fw->auto_mode) {
            fw->auto_mode = 0u;
            if (fw->pend && fw->pend_auto) {
                fw->pend = 0u;
                fw->pend_auto = 0u;
            }
            send_statustext(fw, (uint8_t)RATFW_SEV_INFO, "auto: left, host actions");
        }
        return (int)RATFW_RESULT_ACCEPTED;
    case RATFW_CMD_SITL_RESET:
        if ((fw->cfg.port_caps & RATFW_CAP_SITL) == 0u) {
            return (int)RATFW_RESULT_UNSUPPORTED;
        }
        if (fw->state != (uint8_t)RATFW_STATE_DISARMED) {
            return (int)RATFW_RESULT_DENIED;
        }
        fw->sitl_reset = 1u;
        fw->sitl_seed = param;
        return (int)RATFW_RESULT_ACCEPTED;
    default:
        return (int)RATFW_RESULT_UNSUPPORTED;
    }
}

int ratfw_set_config(ratfw_t *fw, const ratfw_config_t *cfg)
{
    if (fw == NULL || cfg == NULL) {
        return (int)RATFW_RESULT_INVALID;
    }
    if (fw->state != (uint8_t)RATFW_STATE_DISARMED) {
        return (int)RATFW_RESULT_DENIED;
    }
    if (!runtime_config_valid(cfg) || !watchdog_settable(cfg->watchdog_ticks)) {
        return (int)RATFW_RESULT_INVALID;
    }
    take_runtime_config(fw, cfg);
    return (int)RATFW_RESULT_ACCEPTED;
}

int ratfw_set_action(ratfw_t *fw, uint32_t cluster_id, const float action[RATFW_N_SERVOS])
{
    uint32_t i;
    uint8_t rejected = 0u;
    if (fw == NULL || action == NULL) {
        return (int)RATFW_RESULT_INVALID;
    }
    if (!armed_or_running(fw) || fw->auto_mode) { /* autonomous: the policy chooses */
        fw->cnt.actions_denied++;
        return (int)RATFW_RESULT_DENIED;
    }
    if ((fw->have_action && cluster_id == fw->action_id) || (fw->pend && cluster_id == fw->pend_id)) {
        /* the same action again (a replayed or duplicated frame): it must not run a cluster */
        fw->cnt.repeated_actions++;
        fw->event_flags = (uint16_t)(fw->event_flags | RATFW_FLAG_ACTION_REPEATED);
        return (int)RATFW_RESULT_DENIED;
    }
    for (i = 0u; i < RATFW_N_SERVOS; ++i) {
        if (!isfinite(action[i])) {
            rejected = 1u;
        }
    }
    if (fw->pend) {
        fw->cnt.overwritten_actions++;
        fw->event_flags = (uint16_t)(fw->event_flags | RATFW_FLAG_ACTION_OVERWRITTEN);
    }
    fw->pend_id = cluster_id;
    fw->pend_rejected = rejected;
    if (!rejected) {
        memcpy(fw->pend_action, action, sizeof fw->pend_action);
    } else {
        fw->cnt.rejected_actions++;
    }
    fw->pend = 1u;
    fw->cnt.actions++;
    return rejected ? (int)RATFW_RESULT_INVALID : (int)RATFW_RESULT_ACCEPTED;
}

int ratfw_set_calibration(ratfw_t *fw, uint8_t servo, const ratfw_servo_cal_t *cal)
{
    if (fw == NULL || cal == NULL || servo >= RATFW_N_SERVOS) {
        return (int)RATFW_RESULT_INVALID;
    }
    if (fw->state != (uint8_t)RATFW_STATE_DISARMED) {
        return (int)RATFW_RESULT_DENIED;
    }
    if (!ratfw_servo_cal_valid(cal)) {
        return (int)RATFW_RESULT_INVALID;
    }
    fw->cal[servo] = *cal;
    return (int)RATFW_RESULT_ACCEPTED;
}

int ratfw_set_imu_calibration(ratfw_t *fw, const ratfw_imu_cal_values_t *v)
{
    if (fw == NULL || v == NULL) {
        return (int)RATFW_RESULT_INVALID;
    }
    if (fw->state != (uint8_t)RATFW_STATE_DISARMED) {
        return (int)RATFW_RESULT_DENIED;
    }
    return ratfw_imu_cal_set(&fw->imu_cal, v) ? (int)RATFW_RESULT_ACCEPTED
                                              : (int)RATFW_RESULT_INVALID;
}

int ratfw_set_foot_calibration(ratfw_t *fw, const float threshold[RATFW_N_FEET])
{
    uint32_t k;
    if (fw == NULL || threshold == NULL) {
        return (int)RATFW_RESULT_INVALID;
    }
    if (fw->state != (uint8_t)RATFW_STATE_DISARMED) {
        return (int)RATFW_RESULT_DENIED;
    }
    if (!ratfw_foot_cal_valid(threshold)) {
        return (int)RATFW_RESULT_INVALID;
    }
    fw->foot_cal.mask = 0u;
    for (k = 0u; k < RATFW_N_FEET; ++k) {
        if (isnan(threshold[k])) {
            fw->foot_cal.threshold[k] = NAN;
        } else {
            fw->foot_cal.threshold[k] = threshold[k];
            fw->foot_cal.mask = (uint8_t)(fw->foot_cal.mask | (1u << k));
        }
    }
    return (int)RATFW_RESULT_ACCEPTED;
}

int ratfw_set_est_servo_model(ratfw_t *fw, const ratfw_est_servo_model_t *model)
{
    if (fw == NULL || model == NULL) {
        return (int)RATFW_RESULT_INVALID;
    }
    if (fw->state != (uint8_t)RATFW_STATE_DISARMED) {
        return (int)RATFW_RESULT_DENIED;
    }
    return ratfw_est_set_servo_model(&fw->est, model) == 0 ? (int)RATFW_RESULT_ACCEPTED
                                                           : (int)RATFW_RESULT_INVALID;
}

void ratfw_hil_sample(ratfw_t *fw, const ratfw_sensor_sample_t *s, uint32_t host_tick)
{
    if (fw == NULL || s == NULL) {
        return;
    }
    fw->hil_sample = *s;
    fw->hil_tick = host_tick;
    fw->hil_pending = 1u;
}

/* ---- called by the transport -------------------------------------------------------------- */

static void count_refusal(ratfw_t *fw, enum ratfw_auth why)
{
    if (why == RATFW_AUTH_UNSIGNED) {
        fw->cnt.rx_unsigned++;
    } else if (why == RATFW_AUTH_BAD_SIGNATURE) {
        fw->cnt.rx_bad_signature++;
    } else if (why == RATFW_AUTH_REPLAY) {
        fw->cnt.rx_replayed++;
    } else if (why == RATFW_AUTH_FUTURE) {
        fw->cnt.rx_future++;
    }
}

enum msg_kind { KIND_READ, KIND_STOP, KIND_HELLO, KIND_PAIR, KIND_SESSION };

/* What a message may do: read-only requests and stops are obeyed from anyone (a stop fails
   safe); a hello opens a session; pairing has its own rule; everything else could move the
   robot or change its configuration and is accepted from the session's host only. */
static enum msg_kind msg_kind(enum ratfw_msg msg, uint8_t arg)
{
    switch (msg) {
    case RATFW_MSG_HELLO:
        return KIND_HELLO;
    case RATFW_MSG_SETUP_SIGNING:
        return KIND_PAIR;
    case RATFW_MSG_CALIB_GET:
        return KIND_READ;
    case RATFW_MSG_COMMAND:
        if (arg == (uint8_t)RATFW_CMD_GET_CONFIG || arg == (uint8_t)RATFW_CMD_GET_STATUS ||
            arg == (uint8_t)RATFW_CMD_RESEND_STATE) {
            return KIND_READ;
        }
        if (arg == (uint8_t)RATFW_CMD_DISARM || arg == (uint8_t)RATFW_CMD_FAULT) {
            return KIND_STOP;
        }
        return KIND_SESSION;
    default:
        return KIND_SESSION; /* heartbeat (feeds the watchdog), actions, config, calibration */
    }
}

/* A session-only request without a session: say so, so that a host knows to say hello. */
static void refuse_no_session(ratfw_t *fw, enum ratfw_msg msg, uint8_t arg)
{
    fw->cnt.no_session++;
    switch (msg) {
    case RATFW_MSG_COMMAND:
        send_ack(fw, arg, (uint8_t)RATFW_RESULT_NO_HANDSHAKE);
        break;
    case RATFW_MSG_CONFIG_SET:
        send_ack(fw, 0u, (uint8_t)RATFW_RESULT_NO_HANDSHAKE);
        break;
    case RATFW_MSG_CALIB_SET:
        send_calib(fw, arg, (uint8_t)RATFW_RESULT_NO_HANDSHAKE);
        break;
    case RATFW_MSG_CALIB_IMU_SET:
        send_calib_imu(fw, (uint8_t)RATFW_RESULT_NO_HANDSHAKE);
        break;
    case RATFW_MSG_CALIB_FEET_SET:
        send_calib_feet(fw, (uint8_t)RATFW_RESULT_NO_HANDSHAKE);
        break;
    default:
        break;
    }
}

int ratfw_core_admit(ratfw_t *fw, enum ratfw_msg msg, uint8_t arg, enum ratfw_auth auth,
                     const ratfw_sender_t *from)
{
    enum msg_kind kind = msg_kind(msg, arg);
    int host = ratfw_core_from_host(fw, from);
    fw->rx_from_host = (uint8_t)(host ? 1u : 0u); /* what acts next: the host's or not */
    if (kind == KIND_HELLO || kind == KIND_PAIR) {
        count_refusal(fw, auth); /* a hello that opens no session, a pairing needing the key */
    }
    if (kind == KIND_SESSION) {
        if (auth != RATFW_AUTH_OK) {
            count_refusal(fw, auth);
            return (int)RATFW_ADMIT_REFUSED;
        }
        if (!fw->session.open) {
            refuse_no_session(fw, msg, arg);
            return (int)RATFW_ADMIT_REFUSED;
        }
        if (!host) {
            fw->cnt.rx_foreign++;
            return (int)RATFW_ADMIT_REFUSED;
        }
    }
    if (host && msg != RATFW_MSG_HELLO) { /* the session host feeds the watchdog */
        fw->since_rx = 0u;
        return (int)RATFW_ADMIT_HOST;
    }
    if (kind == KIND_STOP) {
        fw->cnt.unsigned_stops++;
    }
    return (int)RATFW_ADMIT_OTHER;
}

void ratfw_core_on_seq_event(ratfw_t *fw, uint32_t skipped, uint32_t repeated)
{
    fw->cnt.seq_skipped += skipped;
    fw->cnt.seq_repeated += repeated;
    fw->event_flags = (uint16_t)(fw->event_flags | RATFW_FLAG_SEQ_GAP);
}

void ratfw_core_on_hello(ratfw_t *fw, uint16_t protocol_version, uint32_t nonce,
                         const ratfw_sender_t *from)
{
    if (!from->authentic) {
        /* paired and not correctly signed: identify ourselves (RAT_INFO, flag PAIRED), but
           open no session and leave the current one alone */
    } else if (fw->paired && nonce != fw->challenge) {
        /* correctly signed but not for this challenge: a hello recorded before (this boot or
           an earlier one), or a host that did not read RAT_INFO.challenge */
        fw->cnt.rx_replayed++;
        send_statustext(fw, (uint8_t)RATFW_SEV_WARNING, "hello: stale challenge, no session");
    } else if (protocol_version == (uint16_t)RATFW_PROTOCOL_VERSION) {
        open_session(fw, nonce, from->sysid, from->compid, from->link_id);
        draw_challenge(fw); /* used up: the next session needs a new one */
    } else {
        end_session(fw);
        send_statustext(fw, (uint8_t)RATFW_SEV_ERROR, "hello: protocol mismatch");
    }
    send_info(fw, nonce);
}

uint32_t ratfw_core_challenge(const ratfw_t *fw)
{
    return fw->challenge;
}

void ratfw_core_on_stale_hello(ratfw_t *fw, enum ratfw_auth auth, uint32_t newest,
                               const char *unit)
{
    char text[50];
    uint32_t p;
    p = str_put(text, 0u, sizeof text,
                auth == RATFW_AUTH_FUTURE ? "signing: hello too new, robot at "
                                          : "signing: hello too old, robot at ");
    p = str_put_u32(text, p, sizeof text, newest);
    (void)str_put(text, p, sizeof text, unit);
    send_statustext(fw, (uint8_t)RATFW_SEV_WARNING, text);
}

int ratfw_core_from_host(const ratfw_t *fw, const ratfw_sender_t *from)
{
    const ratfw_session_t *s = &fw->session;
    return from->authentic && s->open && from->sysid == s->sysid &&
           from->compid == s->compid && from->link_id == s->link_id;
}

void ratfw_core_on_setup_signing(ratfw_t *fw, const uint8_t key[RATFW_KEY_LEN],
                                 uint64_t timestamp, const ratfw_sender_t *from)
{
    uint8_t result = (uint8_t)RATFW_RESULT_ACCEPTED;
    if (fw->state != (uint8_t)RATFW_STATE_DISARMED) {
        result = (uint8_t)RATFW_RESULT_DENIED;
    } else if (fw->paired && !(from->authentic && from->is_signed)) {
        result = (uint8_t)RATFW_RESULT_DENIED; /* re-keying needs the current key */
    } else {
        uint64_t ts = ratfw_signing_timestamp(fw);
        ratfw_set_signing_key(fw, key, timestamp > ts ? timestamp : ts);
        fw->key_changed = 1u;
        end_session(fw);
        send_statustext(fw, (uint8_t)RATFW_SEV_INFO,
                                   fw->paired ? "signing: paired" : "signing: unpaired");
    }
    send_ack(fw, (uint8_t)RATFW_CMD_SETUP_SIGNING, result);
}

void ratfw_set_signing_key(ratfw_t *fw, const uint8_t key[RATFW_KEY_LEN], uint64_t timestamp)
{
    uint32_t i;
    uint8_t any = 0u;
    if (fw == NULL || key == NULL) {
        return;
    }
    for (i = 0u; i < RATFW_KEY_LEN; ++i) {
        any = (uint8_t)(any | key[i]);
    }
    memcpy(fw->key, key, RATFW_KEY_LEN);
    fw->paired = any ? 1u : 0u;
    fw->link_ops->set_key(fw, timestamp);
}

int ratfw_take_signing_key(ratfw_t *fw, uint8_t key[RATFW_KEY_LEN], uint64_t *timestamp)
{
    if (fw == NULL || !fw->key_changed) {
        return 0;
    }
    fw->key_changed = 0u;
    if (key != NULL) {
        memcpy(key, fw->key, RATFW_KEY_LEN);
    }
    if (timestamp != NULL) {
        *timestamp = fw->link_ops->freshness(fw);
    }
    return 1;
}

uint64_t ratfw_signing_timestamp(const ratfw_t *fw)
{
    return fw == NULL ? 0u : fw->link_ops->freshness(fw);
}

void ratfw_set_entropy(ratfw_t *fw, uint64_t seed)
{
    if (fw == NULL) {
        return;
    }
    fw->rng ^= seed;
    draw_challenge(fw);
}

uint32_t ratfw_challenge(const ratfw_t *fw)
{
    return fw == NULL ? 0u : fw->challenge;
}

int ratfw_paired(const ratfw_t *fw)
{
    return fw != NULL && fw->paired;
}

int ratfw_sitl_take_reset(ratfw_t *fw, uint32_t *seed)
{
    if (fw == NULL || !fw->sitl_reset) {
        return 0;
    }
    fw->sitl_reset = 0u;
    if (seed != NULL) {
        *seed = fw->sitl_seed;
    }
    return 1;
}

/* A FAULT from outside the session (anyone on the port, unsigned): make the robot safe, but
   latch nothing that only a restart or the key could clear. The session's host latches. */
static int outside_fault(ratfw_t *fw)
{
    if (fw->state != (uint8_t)RATFW_STATE_FAULT) {
        if (fw->state != (uint8_t)RATFW_STATE_DISARMED) {
            do_disarm(fw);
        }
        end_session(fw);
        send_statustext(fw, (uint8_t)RATFW_SEV_WARNING,
                        "stop: fault from outside the session, disarmed");
    }
    return (int)RATFW_RESULT_ACCEPTED;
}

void ratfw_core_on_command(ratfw_t *fw, uint8_t command, uint32_t param)
{
    int r = (command == (uint8_t)RATFW_CMD_FAULT && !fw->rx_from_host)
                ? outside_fault(fw)
                : ratfw_command_param(fw, command, param);
    send_ack(fw, command, (uint8_t)r);
    if (r == (int)RATFW_RESULT_ACCEPTED) {
        if (command == (uint8_t)RATFW_CMD_GET_CONFIG) {
            send_config(fw);
        } else if (command == (uint8_t)RATFW_CMD_GET_STATUS) {
            send_status(fw);
        } else if (command == (uint8_t)RATFW_CMD_RESEND_STATE) {
            send_cluster_state(fw, &fw->last_cluster);
        }
    }
}

void ratfw_core_on_config_set(ratfw_t *fw, const ratfw_config_t *cfg)
{
    int r = ratfw_set_config(fw, cfg);
    send_ack(fw, 0u, (uint8_t)r);
    if (r == (int)RATFW_RESULT_ACCEPTED) {
        send_config(fw);
    }
}

void ratfw_core_on_action(ratfw_t *fw, uint32_t cluster_id, const float action[RATFW_N_SERVOS],
                          int repeated)
{
    if (repeated && armed_or_running(fw) && !fw->auto_mode) { /* a duplicated frame */
        fw->cnt.repeated_actions++;
        fw->event_flags = (uint16_t)(fw->event_flags | RATFW_FLAG_ACTION_REPEATED);
        return;
    }
    (void)ratfw_set_action(fw, cluster_id, action);
}

void ratfw_core_on_hil_sensor(ratfw_t *fw, const ratfw_sensor_sample_t *s, uint32_t host_tick)
{
    ratfw_hil_sample(fw, s, host_tick);
}

void ratfw_core_on_calib_get(ratfw_t *fw, uint8_t servo)
{
    uint8_t i;
    if (servo == RATFW_CALIB_GET_IMU) {
        send_calib_imu(fw, (uint8_t)RATFW_RESULT_ACCEPTED);
    } else if (servo == RATFW_CALIB_GET_FEET) {
        send_calib_feet(fw, (uint8_t)RATFW_RESULT_ACCEPTED);
    } else if (servo == 255u) {
        for (i = 0u; i < (uint8_t)RATFW_N_SERVOS; ++i) {
            send_calib(fw, i, (uint8_t)RATFW_RESULT_ACCEPTED);
        }
    } else {
        send_calib(fw, servo,
                              (uint8_t)(servo < RATFW_N_SERVOS ? RATFW_RESULT_ACCEPTED
                                                               : RATFW_RESULT_INVALID));
    }
}

void ratfw_core_on_calib_set(ratfw_t *fw, uint8_t servo, const ratfw_servo_cal_t *cal)
{
    int r = ratfw_set_calibration(fw, servo, cal);
    send_calib(fw, servo, (uint8_t)r);
}

void ratfw_core_on_calib_imu_set(ratfw_t *fw, const ratfw_imu_cal_values_t *v)
{
    int r = ratfw_set_imu_calibration(fw, v);
    send_calib_imu(fw, (uint8_t)r);
}

void ratfw_core_on_calib_feet_set(ratfw_t *fw, const float threshold[RATFW_N_FEET])
{
    int r = ratfw_set_foot_calibration(fw, threshold);
    send_calib_feet(fw, (uint8_t)r);
}

/* ---- inspection --------------------------------------------------------------------------- */

uint8_t ratfw_state(const ratfw_t *fw)
{
    return fw->state;
}

uint8_t ratfw_fault(const ratfw_t *fw)
{
    return fw->fault;
}

uint16_t ratfw_flags(const ratfw_t *fw)
{
    uint16_t f = fw->latched_flags;
    if (fw->state == (uint8_t)RATFW_STATE_FAULT) {
        f = (uint16_t)(f | RATFW_FLAG_FAULT);
    }
    if (fw->cfg.lockstep) {
        f = (uint16_t)(f | RATFW_FLAG_LOCKSTEP);
    }
    if (fw->session.open) {
        f = (uint16_t)(f | RATFW_FLAG_HANDSHAKE);
    }
    if (fw->paired) {
        f = (uint16_t)(f | RATFW_FLAG_PAIRED);
    }
    if (fw->auto_mode) {
        f = (uint16_t)(f | RATFW_FLAG_AUTONOMOUS);
    }
    return f;
}

const ratfw_config_t *ratfw_config(const ratfw_t *fw)
{
    return &fw->cfg;
}

const ratfw_counters_t *ratfw_counters(const ratfw_t *fw)
{
    return &fw->cnt;
}

const ratfw_cluster_state_t *ratfw_last_cluster(const ratfw_t *fw)
{
    return &fw->last_cluster;
}

const ratfw_servo_cal_t *ratfw_calibration(const ratfw_t *fw, uint8_t servo)
{
    return servo < RATFW_N_SERVOS ? &fw->cal[servo] : NULL;
}

uint32_t ratfw_calibration_hash(const ratfw_t *fw)
{
    return ratfw_servo_cal_hash(fw->cal, RATFW_N_SERVOS);
}

const ratfw_imu_cal_values_t *ratfw_imu_calibration(const ratfw_t *fw)
{
    return &fw->imu_cal.v;
}

uint32_t ratfw_imu_calibration_hash(const ratfw_t *fw)
{
    return ratfw_imu_cal_hash(&fw->imu_cal.v);
}

uint32_t ratfw_tick_count(const ratfw_t *fw)
{
    return fw->tick;
}

uint32_t ratfw_frames_since_host(const ratfw_t *fw)
{
    return fw->since_rx;
}

uint32_t ratfw_capabilities(const ratfw_t *fw)
{
    uint32_t caps = (uint32_t)RATFW_CAPABILITIES;
#ifdef RATFW_WITH_POLICY
    caps |= (uint32_t)RATFW_CAP_POLICY;
#endif
    return caps | (fw->cfg.port_caps & (uint32_t)RATFW_PORT_CAPS_MASK);
}

const char *ratfw_policy_id(void)
{
#ifdef RATFW_WITH_POLICY
    return RATFW_POLICY_ID;
#else
    return "";
#endif
}

const float *ratfw_foot_calibration(const ratfw_t *fw)
{
    return fw->foot_cal.threshold;
}

uint32_t ratfw_foot_calibration_hash(const ratfw_t *fw)
{
    return ratfw_foot_cal_hash(fw->foot_cal.threshold);
}
