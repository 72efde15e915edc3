/*
 * ratfw_outputs.c - the servo outputs: off, neutral, following the executed action, the arm
 * slew from the last commanded pulses, and the tick's output record (ratfw_servo_out_t).
 */
#include <string.h>

#include "ratfw_internal.h"

/* The outputs follow the targets at once, unless they are slewing after an arm. */
void core_outputs_follow(ratfw_t *fw)
{
    if (!fw->slewing) {
        memcpy(fw->cur_pulse, fw->tgt_pulse, sizeof fw->cur_pulse);
        memcpy(fw->cur_angle, fw->tgt_angle, sizeof fw->cur_angle);
    }
}

/* Off is never slewed. The pulses of the outputs when they were last on are kept: an arm
   with a slew starts from them (the servos were last commanded there). */
void core_outputs_off(ratfw_t *fw)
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
    core_outputs_follow(fw);
}

static void outputs_neutral(ratfw_t *fw)
{
    uint32_t i;
    for (i = 0u; i < RATFW_N_SERVOS; ++i) {
        fw->tgt_pulse[i] = ratfw_servo_neutral_us(&fw->cal[i]);
        fw->tgt_angle[i] = 0.0f;
    }
    core_outputs_follow(fw);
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

/* At an arm: neutral, slewing there from the last commanded pulses if arm_slew_us is set. */
void core_outputs_arm(ratfw_t *fw)
{
    fw->slewing = 0u;
    outputs_neutral(fw);
    slew_start(fw);
}

/* One consumed tick of the slew: every output moves towards its target by at most
   arm_slew_us; the slew ends when all have arrived. */
void core_slew_step(ratfw_t *fw)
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

void core_fill_out(ratfw_t *fw, uint8_t tick_in_cluster)
{
    ratfw_servo_out_t *o = &fw->out;
    memcpy(o->pulse_us, fw->cur_pulse, sizeof o->pulse_us);
    memcpy(o->angle_rad, fw->cur_angle, sizeof o->angle_rad);
    o->tick = fw->tick + 1u;
    o->cluster_id = fw->action_id;
    o->flags = (uint16_t)(ratfw_flags(fw) | fw->action_flags | fw->event_flags);
    o->state = fw->state;
    o->enabled = (uint8_t)(core_armed_or_running(fw) ? 1u : 0u);
    o->tick_in_cluster = tick_in_cluster;
}
