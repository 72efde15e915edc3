/*
 * ratfw_internal.h - private declarations shared by the core's files (ratfw*.c, one topic
 * each; docs/architecture.md "Firmware core files"). Not installed, and not for transports
 * or ports: a transport's interface is ratfw_link_api.h, a port's is ratfw/ratfw.h.
 *
 * Only what one topic needs of another is here; everything else stays static in its file
 * (so that the compiler inlines it as before the split). core_* names are internal.
 */
#ifndef RATFW_INTERNAL_H
#define RATFW_INTERNAL_H

#include "ratfw_link_api.h"

static inline int core_armed_or_running(const ratfw_t *fw)
{
    return fw->state == (uint8_t)RATFW_STATE_ARMED || fw->state == (uint8_t)RATFW_STATE_RUNNING;
}

/* ---- status and counters (ratfw_status.c) --------------------------------------------------- */
/* Append text / a decimal number to a bounded string buffer; returns the new length. */
uint32_t core_str_put(char *buf, uint32_t pos, uint32_t cap, const char *s);
uint32_t core_str_put_u32(char *buf, uint32_t pos, uint32_t cap, uint32_t v);
void core_send_heartbeat(ratfw_t *fw);
/* RAT_INFO answering the hello with this nonce. */
void core_send_info(ratfw_t *fw, uint32_t nonce);
void core_send_ack(ratfw_t *fw, uint8_t command, uint8_t result);
void core_send_statustext(ratfw_t *fw, uint8_t severity, const char *text);
void core_send_status(ratfw_t *fw);

/* The senders that only hand on a message the core already holds. */
static inline void core_send_config(ratfw_t *fw)
{
    fw->link_ops->send_config(fw, &fw->cfg);
}

static inline void core_send_cluster_state(ratfw_t *fw, const ratfw_cluster_state_t *cs)
{
    fw->link_ops->send_cluster_state(fw, cs);
}

static inline void core_send_tick_telemetry(ratfw_t *fw, const ratfw_sensor_sample_t *s,
                                            const ratfw_servo_out_t *out)
{
    fw->link_ops->send_tick_telemetry(fw, s, out);
}

static inline void core_send_hil_servo(ratfw_t *fw, const ratfw_servo_out_t *out,
                                       uint32_t hil_tick)
{
    fw->link_ops->send_hil_servo(fw, out, hil_tick);
}

/* ---- configuration (ratfw_config.c) --------------------------------------------------------- */
int core_config_valid(const ratfw_config_t *c);
void core_take_runtime_config(ratfw_t *fw, const ratfw_config_t *src);

/* ---- session and signing (ratfw_session.c) -------------------------------------------------- */
void core_end_session(ratfw_t *fw);
void core_draw_challenge(ratfw_t *fw);

/* ---- calibration (ratfw_calib.c) ------------------------------------------------------------ */
void core_calib_default(ratfw_t *fw);
uint8_t core_foot_contacts(const ratfw_foot_cal_t *c, const ratfw_sensor_sample_t *s);
void core_send_calib(ratfw_t *fw, uint8_t servo, uint8_t result);
void core_send_calib_imu(ratfw_t *fw, uint8_t result);
void core_send_calib_feet(ratfw_t *fw, uint8_t result);
void core_send_est_legs(ratfw_t *fw, uint8_t row, uint8_t result);
void core_send_est_servo(ratfw_t *fw, uint8_t result, uint8_t refused);

/* ---- servo outputs (ratfw_outputs.c) -------------------------------------------------------- */
void core_outputs_follow(ratfw_t *fw);
void core_outputs_off(ratfw_t *fw);
void core_outputs_arm(ratfw_t *fw);
void core_slew_step(ratfw_t *fw);
void core_fill_out(ratfw_t *fw, uint8_t tick_in_cluster);

/* ---- state machine (ratfw_state.c) ---------------------------------------------------------- */
void core_do_disarm(ratfw_t *fw);
void core_do_fault(ratfw_t *fw, uint8_t code, const char *why);

/* ---- stepping (ratfw_tick.c) ---------------------------------------------------------------- */
#ifdef RATFW_WITH_POLICY
int core_auto_enter(ratfw_t *fw);
#endif

#endif /* RATFW_INTERNAL_H */
