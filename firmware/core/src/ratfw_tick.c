/*
 * ratfw_tick.c - stepping: the tick (ratfw_tick_begin/_end, ratfw_step, ratfw_step_hil), the
 * watchdog, the actions a host sends and the firmware's limits on them, taking an action at
 * a cluster boundary, feeding the estimator and the cluster filter, the HIL sample, and the
 * autonomous mode (the on-board policy chooses the actions).
 */
#include <math.h>
#include <string.h>

#include "ratfw_internal.h"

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

static void watchdog_trip(ratfw_t *fw)
{
    char text[50];
    uint32_t p;
    fw->cnt.watchdog_trips++;
    fw->latched_flags = (uint16_t)(fw->latched_flags | RATFW_FLAG_WATCHDOG);
    core_end_session(fw); /* disarms: the host is gone, a new one must say hello */
    p = core_str_put(text, 0u, sizeof text, "watchdog: no host frame for ");
    p = core_str_put_u32(text, p, sizeof text, fw->since_rx);
    (void)core_str_put(text, p, sizeof text, " ticks, disarmed");
    core_send_statustext(fw, (uint8_t)RATFW_SEV_ERROR, text);
    core_send_status(fw);
    core_send_heartbeat(fw);
}

/* ---- actions ---------------------------------------------------------------------------- */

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
        /* the episode's first cluster (the neutral reset cluster, robot standing): yaw 0 is
           the heading now. A robot's estimator has run since power-up: its attitude and
           biases are kept, its velocity and leg odometry restart. A simulator (RAT_CAP_SITL:
           the SITL, the HITL board, the Linux port with --sim) puts the trunk at a drawn
           start pose at every arm, a jump no IMU sees: there the estimator starts over, its
           attitude from these ticks' gravity, as SimRobot's does at its reset. */
        if (fw->cfg.port_caps & (uint32_t)RATFW_CAP_SITL) {
            ratfw_est_reset(&fw->est);
        } else {
            ratfw_est_rearm(&fw->est);
        }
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
    core_outputs_follow(fw);
}

/* No action at a free-running boundary: re-execute the current one and flag it. */
static void hold_action(ratfw_t *fw)
{
    fw->action_flags = (uint16_t)(RATFW_FLAG_LATE |
                                  (fw->action_flags & (RATFW_FLAG_ACTION_CLAMPED |
                                                       RATFW_FLAG_SERVO_LIMITED)));
    fw->cnt.late_clusters++;
}

int ratfw_set_action(ratfw_t *fw, uint32_t cluster_id, const float action[RATFW_N_SERVOS])
{
    uint32_t i;
    uint8_t rejected = 0u;
    if (fw == NULL || action == NULL) {
        return (int)RATFW_RESULT_INVALID;
    }
    if (!core_armed_or_running(fw) || fw->auto_mode) { /* autonomous: the policy chooses */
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

void ratfw_core_on_action(ratfw_t *fw, uint32_t cluster_id, const float action[RATFW_N_SERVOS],
                          int repeated)
{
    if (repeated && core_armed_or_running(fw) && !fw->auto_mode) { /* a duplicated frame */
        fw->cnt.repeated_actions++;
        fw->event_flags = (uint16_t)(fw->event_flags | RATFW_FLAG_ACTION_REPEATED);
        return;
    }
    (void)ratfw_set_action(fw, cluster_id, action);
}

/* ---- autonomous mode (on-board policy) ------------------------------------------------------ */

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

/* Make an action the pending one on the policy's behalf. */
static void pend_onboard(ratfw_t *fw, uint32_t cluster_id, const float action[RATFW_N_SERVOS])
{
    memcpy(fw->pend_action, action, sizeof fw->pend_action);
    fw->pend_id = cluster_id;
    fw->pend_rejected = 0u;
    fw->pend_auto = 1u;
    fw->pend = 1u;
}

int core_auto_enter(ratfw_t *fw)
{
    static const float zero[RATFW_N_SERVOS] = {0.0f, 0.0f, 0.0f, 0.0f, 0.0f, 0.0f, 0.0f, 0.0f};
    char text[50];
    uint32_t p;
    const char *why = NULL;
    uint32_t have = 0u, want = 0u;
    if (!core_armed_or_running(fw)) {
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
        p = core_str_put(text, 0u, sizeof text, why);
        if (have != want) { /* "n_step 3, policy 5" */
            p = core_str_put_u32(text, p, sizeof text, have);
            p = core_str_put(text, p, sizeof text, ", policy ");
            (void)core_str_put_u32(text, p, sizeof text, want);
        }
        core_send_statustext(fw, (uint8_t)RATFW_SEV_ERROR, text);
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
    p = core_str_put(text, 0u, sizeof text, "auto: on-board policy ");
    (void)core_str_put(text, p, sizeof text, RATFW_POLICY_ID);
    core_send_statustext(fw, (uint8_t)RATFW_SEV_INFO, text);
    return (int)RATFW_RESULT_ACCEPTED;
}

/* A cluster executed by the on-board policy closed: the policy's next step. */
static void auto_after_cluster(ratfw_t *fw)
{
    float next[RATFW_N_SERVOS];
    const ratfw_cluster_state_t *cs = &fw->last_cluster;
    unsigned f = ratfw_auto_step(&fw->autonomous, cs, next);
    fw->cnt.auto_steps++;
    send_auto_action(fw, cs, fw->autonomous.state, next, (uint8_t)f, fw->autonomous.steps);
    if (f & (RATFW_AUTO_FALLEN | RATFW_AUTO_TRAPPED)) {
        core_end_session(fw); /* disarms */
        core_send_statustext(fw, (uint8_t)RATFW_SEV_WARNING,
                             (f & RATFW_AUTO_FALLEN) ? "auto: fallen, disarmed"
                                                     : "auto: trapped, disarmed");
        core_send_status(fw);
        return;
    }
    if (f & RATFW_AUTO_NAN_ACTION) {
        fw->cnt.auto_nan++;
        fw->event_flags = (uint16_t)(fw->event_flags | RATFW_FLAG_ACTION_REJECTED);
    }
    pend_onboard(fw, cs->cluster_id + 1u, next);
}

#endif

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
    if (fw->cfg.watchdog_ticks != 0u && core_armed_or_running(fw) &&
        fw->since_rx >= (uint32_t)fw->cfg.watchdog_ticks) {
        watchdog_trip(fw);
    } else if (fw->session.open && fw->since_rx >= RATFW_SESSION_IDLE_FRAMES &&
               !core_armed_or_running(fw)) {
        core_end_session(fw); /* link loss while disarmed */
    }
    if (fw->hb_countdown <= 1u) {
        fw->hb_countdown = heartbeat_period(fw);
        core_send_heartbeat(fw);
        core_send_status(fw);
    } else {
        fw->hb_countdown--;
    }

    fw->tick_clustered = 0u;
    if (fw->state == (uint8_t)RATFW_STATE_ARMED) {
        if (fw->pend) {
            fw->state = (uint8_t)RATFW_STATE_RUNNING;
        } else if (fw->cfg.lockstep) {
            core_fill_out(fw, 0u);
            *out = fw->out;
            return (int)RATFW_STEP_WAITING;
        }
    }
    if (fw->state == (uint8_t)RATFW_STATE_RUNNING) {
        if (fw->cluster.k == 0u) {
            if (fw->pend) {
                take_action(fw);
            } else if (fw->cfg.lockstep) {
                core_fill_out(fw, 0u);
                *out = fw->out;
                return (int)RATFW_STEP_WAITING;
            } else {
                hold_action(fw);
            }
        }
        fw->tick_clustered = 1u;
        tic = (uint8_t)(fw->cluster.k + 1u);
    }
    core_slew_step(fw);
    core_fill_out(fw, tic);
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
        fw->last_sample.contacts = core_foot_contacts(&fw->foot_cal, in);
        fw->invalid_run = 0u;
    } else {
        fw->cnt.invalid_samples++;
        fw->event_flags = (uint16_t)(fw->event_flags | RATFW_FLAG_SENSOR_INVALID);
        if (fw->invalid_run < 0xFFu) {
            fw->invalid_run++;
        }
        if (fw->invalid_run >= RATFW_SENSOR_FAULT_TICKS && core_armed_or_running(fw)) {
            core_do_fault(fw, (uint8_t)RATFW_FAULT_SENSOR, "invalid sensor samples");
        }
    }
    fw->tick++;
    {
        /* the estimator runs on every tick from power-up, whatever the state (disarmed: the
           outputs' angles are 0, the neutral pose), so that its attitude and gyro bias have
           converged when the robot is armed. The IMU calibration corrects what it sees (the
           telemetry keeps the raw reading, which rat-hil calibrate measures); the other
           observation modes keep the sample's own acc/gyro/vel/quat (the SITL's exact twin
           values) */
        const ratfw_sensor_sample_t *s = &fw->last_sample;
        float acc[3], gyro[3];
        ratfw_imu_cal_apply(&fw->imu_cal, s->acc, s->gyro, acc, gyro);
        ratfw_est_step(&fw->est, acc, gyro, s->contacts, fw->out.angle_rad, &fw->est_out);
    }
    if (fw->tick_clustered && fw->state == (uint8_t)RATFW_STATE_RUNNING) {
        const ratfw_sensor_sample_t *s = &fw->last_sample;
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
            core_send_cluster_state(fw, &fw->last_cluster);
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
        core_send_tick_telemetry(fw, &fw->last_sample, &fw->out);
    }
    if (fw->cfg.hil) {
        core_send_hil_servo(fw, &fw->out, fw->hil_used_tick);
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

void ratfw_hil_sample(ratfw_t *fw, const ratfw_sensor_sample_t *s, uint32_t host_tick)
{
    if (fw == NULL || s == NULL) {
        return;
    }
    fw->hil_sample = *s;
    fw->hil_tick = host_tick;
    fw->hil_pending = 1u;
}

void ratfw_core_on_hil_sensor(ratfw_t *fw, const ratfw_sensor_sample_t *s, uint32_t host_tick)
{
    ratfw_hil_sample(fw, s, host_tick);
}
