/*
 * ratfw_status.c - what the robot reports of itself: state, fault, flags, counters, tick,
 * capabilities and policy id, and the status messages (RAT_HEARTBEAT, RAT_INFO, RAT_STATUS,
 * RAT_ACK, STATUSTEXT with its bounded text builders).
 */
#include <string.h>

#include "ratfw_internal.h"

#ifdef RATFW_WITH_POLICY
#include "policy.h"
#endif

/* Append text / a decimal number to a bounded string buffer. */
uint32_t core_str_put(char *buf, uint32_t pos, uint32_t cap, const char *s)
{
    while (*s != '\0' && pos + 1u < cap) {
        buf[pos++] = *s++;
    }
    buf[pos] = '\0';
    return pos;
}

uint32_t core_str_put_u32(char *buf, uint32_t pos, uint32_t cap, uint32_t v)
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

void core_send_heartbeat(ratfw_t *fw)
{
    ratfw_msg_heartbeat_t m;
    memset(&m, 0, sizeof m);
    m.tick = fw->tick;
    m.flags = ratfw_flags(fw);
    m.state = fw->state;
    fw->link_ops->send_heartbeat(fw, &m);
}

/* RAT_INFO, the answer to a hello: who the robot is and what it runs. */
void core_send_info(ratfw_t *fw, uint32_t nonce)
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

void core_send_ack(ratfw_t *fw, uint8_t command, uint8_t result)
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

void core_send_statustext(ratfw_t *fw, uint8_t severity, const char *text)
{
    fw->link_ops->send_statustext(fw, fw->tick, severity, text);
}

void core_send_status(ratfw_t *fw)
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

const ratfw_counters_t *ratfw_counters(const ratfw_t *fw)
{
    return &fw->cnt;
}

const ratfw_cluster_state_t *ratfw_last_cluster(const ratfw_t *fw)
{
    return &fw->last_cluster;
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
