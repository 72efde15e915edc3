/*
 * ratfw_state.c - the state machine: arm, disarm, fault and clear, and the commands
 * (RAT_COMMAND) that drive it, including a FAULT from outside the session and the SITL
 * reset request.
 */
#include <string.h>

#include "ratfw_internal.h"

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

void core_do_disarm(ratfw_t *fw)
{
    fw->state = (uint8_t)RATFW_STATE_DISARMED;
    core_outputs_off(fw);
    drop_run(fw);
}

void core_do_fault(ratfw_t *fw, uint8_t code, const char *why)
{
    char text[50];
    uint32_t p;
    core_end_session(fw);
    fw->state = (uint8_t)RATFW_STATE_FAULT;
    fw->fault = code;
    core_outputs_off(fw);
    drop_run(fw);
    p = core_str_put(text, 0u, sizeof text, "fault: ");
    (void)core_str_put(text, p, sizeof text, why);
    core_send_statustext(fw, (uint8_t)RATFW_SEV_ERROR, text);
    core_send_status(fw);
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
    core_outputs_arm(fw);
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
            core_send_statustext(fw, (uint8_t)RATFW_SEV_INFO, "armed");
        }
        return (int)RATFW_RESULT_ACCEPTED;
    case RATFW_CMD_DISARM:
        if (fw->state == (uint8_t)RATFW_STATE_FAULT) {
            return (int)RATFW_RESULT_DENIED;
        }
        if (fw->state != (uint8_t)RATFW_STATE_DISARMED) {
            core_do_disarm(fw);
            core_send_statustext(fw, (uint8_t)RATFW_SEV_INFO, "disarmed");
        }
        core_end_session(fw); /* a disarm ends the session */
        return (int)RATFW_RESULT_ACCEPTED;
    case RATFW_CMD_CLEAR_FAULT:
        if (fw->state == (uint8_t)RATFW_STATE_FAULT) {
            fw->state = (uint8_t)RATFW_STATE_DISARMED;
            fw->fault = (uint8_t)RATFW_FAULT_NONE;
            core_outputs_off(fw);
            core_send_statustext(fw, (uint8_t)RATFW_SEV_INFO, "fault cleared");
        }
        return (int)RATFW_RESULT_ACCEPTED;
    case RATFW_CMD_FAULT:
        core_do_fault(fw, (uint8_t)RATFW_FAULT_HOST, "requested by host");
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
        return core_auto_enter(fw);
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
            core_send_statustext(fw, (uint8_t)RATFW_SEV_INFO, "auto: left, host actions");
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
            core_do_disarm(fw);
        }
        core_end_session(fw);
        core_send_statustext(fw, (uint8_t)RATFW_SEV_WARNING,
                             "stop: fault from outside the session, disarmed");
    }
    return (int)RATFW_RESULT_ACCEPTED;
}

void ratfw_core_on_command(ratfw_t *fw, uint8_t command, uint32_t param)
{
    int r = (command == (uint8_t)RATFW_CMD_FAULT && !fw->rx_from_host)
                ? outside_fault(fw)
                : ratfw_command_param(fw, command, param);
    core_send_ack(fw, command, (uint8_t)r);
    if (r == (int)RATFW_RESULT_ACCEPTED) {
        if (command == (uint8_t)RATFW_CMD_GET_CONFIG) {
            core_send_config(fw);
        } else if (command == (uint8_t)RATFW_CMD_GET_STATUS) {
            core_send_status(fw);
        } else if (command == (uint8_t)RATFW_CMD_RESEND_STATE) {
            core_send_cluster_state(fw, &fw->last_cluster);
        }
    }
}
